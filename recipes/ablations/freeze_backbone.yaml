# Ablation (freeze policy): train only the guidance; CUT3R stays exactly the released model.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/freeze_backbone.yaml
model:
  init_args:
    freeze: backbone
trainer:
  default_root_dir: runs/freeze_backbone
