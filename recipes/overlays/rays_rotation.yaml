# Overlay (our choice, not the paper): the intrinsics prior as true ray directions R K^-1 (m, n, 1)
# in the first camera's frame. The paper's eq. 1 normalises P [K^-1 (m, n, 1); 1], which adds the
# camera centre to every ray (the map then depends on the translation's magnitude).
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/overlays/rays_rotation.yaml
model:
  init_args:
    guidance:
      modality_args:   # restated whole: a later config replaces this dict instead of merging it
        intrinsics: {ray_mode: rotation}
        pose: {rotation: none}
        depth: {scale: log, max_depth: 100.0}
trainer:
  default_root_dir: runs/rays_rotation
