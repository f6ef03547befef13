# Ablation (fusion placement, early vs late): early fusion instead of the decoder taps - the full
# prior ViT's features, through one zero-initialised 1x1 conv, are added to the image encoder's
# output f_i only (no decoder tap; gcut3r/guidance/placement.py). Compare with taps_first.yaml
# (one late fusion reading the same level).
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/encoder_fusion_only.yaml
model:
  init_args:
    guidance:
      encoder_fusion: true
      taps: []
trainer:
  default_root_dir: runs/encoder_fusion_only
