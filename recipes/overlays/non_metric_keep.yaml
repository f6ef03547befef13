# Overlay: give the pose and depth priors to the non-metric datasets too (MegaDepth, DL3DV, Co3D,
# BlendedMVS), in each dataset's own units. The recipe default drops them there, as CUT3R feeds
# its pose inputs only to metric data; the paper does not say.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/overlays/non_metric_keep.yaml
model:
  init_args:
    priors:
      non_metric: keep
trainer:
  default_root_dir: runs/non_metric_keep
