# Overlay (the other reading of the paper's stems): each prior map first goes through a
# full-resolution 3x3 conv + GELU with 64 channels, then the 16x16 patch conv. The paper's stems
# output F in R^{C x H x W} ("a dedicated convolutional layer" before the ViT), which may mean a
# full-resolution layer; C = 768 at full resolution (600 MB per 512x384 map in float32) is
# implausible, so 64 channels here: at 512x384 about 0.7 GFLOP and a 50 MB float32 activation per
# prior, view and sample.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/overlays/stem_pre_conv.yaml
model:
  init_args:
    guidance:
      stem_pre_conv: 64
trainer:
  default_root_dir: runs/stem_pre_conv
