# Ablation (freeze policy): train everything, encoders included.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/freeze_none.yaml
model:
  init_args:
    freeze: none
trainer:
  default_root_dir: runs/freeze_none
