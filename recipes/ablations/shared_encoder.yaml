# Ablation: one ViT encoder shared by all priors (stems summed, encoded once) instead of one per
# prior (the paper: "not shared between modalities").
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/shared_encoder.yaml
model:
  init_args:
    guidance:
      shared_encoder: true
trainer:
  default_root_dir: runs/shared_encoder
