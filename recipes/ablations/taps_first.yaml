# Ablation (fusion placement): fuse once, before the first decoder block (the tap reads the full
# prior ViT) instead of five times.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/taps_first.yaml
model:
  init_args:
    guidance:
      taps: [0]
trainer:
  default_root_dir: runs/taps_first
