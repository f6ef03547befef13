# Overlay: give the pose and depth priors to the non-metric datasets, rescaled so that each
# sample's scene has a mean point distance of 1 from the first camera (the loss's normalisation),
# instead of dropping them (recipe default) or keeping the dataset's arbitrary units.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/overlays/non_metric_normalise.yaml
model:
  init_args:
    priors:
      non_metric: normalise
trainer:
  default_root_dir: runs/non_metric_normalise
