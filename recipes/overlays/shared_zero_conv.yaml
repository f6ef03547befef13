# Overlay (the other reading of "a ZeroConv layer"): one zero-initialised 1x1 conv applied at all
# five fusion points instead of one per fusion point (the paper's recipe default, as ControlNet).
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/overlays/shared_zero_conv.yaml
model:
  init_args:
    guidance:
      zero_conv: shared
trainer:
  default_root_dir: runs/shared_zero_conv
