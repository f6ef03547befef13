# Ablation (fusion placement): fuse before every one of the 12 decoder blocks of the released models.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/taps_all12.yaml
model:
  init_args:
    guidance:
      taps: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
trainer:
  default_root_dir: runs/taps_all12
