# Ablation: scale-free depth prior (each frame divided by its maximum valid depth; the metric scale
# is lost, so the prior also counts as scale-free for non-metric datasets).
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/depth_frame_max.yaml
model:
  init_args:
    guidance:
      modality_args:   # restated whole: a later config replaces this dict instead of merging it
        intrinsics: {ray_mode: paper}
        pose: {rotation: none}
        depth: {scale: frame_max, max_depth: 100.0}
trainer:
  default_root_dir: runs/depth_frame_max
