# Ablation (unified vs single-modality model; the paper's §3 claims parity "with sufficient
# training"): a model trained with the intrinsics prior only.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/only_intrinsics.yaml
model:
  init_args:
    guidance:
      modalities: [intrinsics]
    val_prior_sets: [none, K]
trainer:
  default_root_dir: runs/only_intrinsics
