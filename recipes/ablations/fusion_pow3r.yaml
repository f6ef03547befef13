# Ablation (paper Table 3, "Pow3R-dagger"): Pow3R-style injection instead of the prior ViTs and
# ZeroConvs - per-prior patch MLPs, a per-tap MLP added inside the image-decoder block after
# cross-attention (gcut3r/guidance/fusion.py). Pow3R injects at one layer: one tap.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/fusion_pow3r.yaml
model:
  init_args:
    guidance:
      fusion: pow3r
      taps: [0]
trainer:
  default_root_dir: runs/fusion_pow3r
