# Overlay (our choice, not the paper): the pose prior also carries the rotation, as the rays of a
# canonical pinhole (focal = max(H, W), centred) rotated into the first camera's frame: 6 channels
# (t and R d_c) instead of the paper's X^P = t. With the paper's encoding the rotation reaches the
# model only through the intrinsics rays when K is given, so its "R,t without K" rows carry no
# rotation at all; with this overlay they do. It changes the pose stem's input channels (3 -> 6):
# checkpoints of the two encodings do not load into each other.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/overlays/pose_canonical_rays.yaml
model:
  init_args:
    guidance:
      modality_args:   # restated whole: a later config replaces this dict instead of merging it
        intrinsics: {ray_mode: paper}
        pose: {rotation: canonical_rays}
        depth: {scale: log, max_depth: 100.0}
trainer:
  default_root_dir: runs/pose_canonical_rays
