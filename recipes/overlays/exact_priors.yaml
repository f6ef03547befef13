# Overlay: train on exact ground-truth priors instead of simulated (noisy, sparse) ones. The paper
# gives no training noise levels; the modalities' defaults (pose 1 deg / 2 cm, depth 2 % and
# sparsity, see each modality's docstring) are our assumption, and this removes it.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/overlays/exact_priors.yaml
model:
  init_args:
    priors:
      simulate: false
trainer:
  default_root_dir: runs/exact_priors
