# Ablation (unified vs single-modality model; the paper's §3 claims parity "with sufficient
# training"): a model trained with the depth prior only.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/only_depth.yaml
model:
  init_args:
    guidance:
      modalities: [depth]
    val_prior_sets: [none, D]
trainer:
  default_root_dir: runs/only_depth
