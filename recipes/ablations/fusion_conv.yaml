# Ablation (paper Table 3, "Ours (w/o ZeroConv)"): the fusion 1x1 convs with PyTorch's default
# initialisation instead of zeros; everything else as the paper recipe.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/fusion_conv.yaml
model:
  init_args:
    guidance:
      fusion: conv
trainer:
  default_root_dir: runs/fusion_conv
