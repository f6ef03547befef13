# Ablation (fusion placement, early fusion): besides the five decoder taps, the full prior ViT's
# features go through a zero-initialised 1x1 conv to the encoder width and are added to the image
# encoder's output f_i, so the pose-memory query, both decoders (hence the state update) and the
# heads' first input read the guided f_i (gcut3r/guidance/placement.py).
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/encoder_fusion.yaml
model:
  init_args:
    guidance:
      encoder_fusion: true
trainer:
  default_root_dir: runs/encoder_fusion
