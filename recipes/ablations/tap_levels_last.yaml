# Ablation (fusion placement, which prior level feeds which tap): every one of the five taps reads
# the last level of the prior ViTs (after block 4) instead of levels 0 (stem), 1, 2, 3, 4. Asks
# whether the shallow prior features of the early taps matter. One level per tap: composing with
# another taps overlay needs a matching list.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/tap_levels_last.yaml
model:
  init_args:
    guidance:
      tap_levels: [4, 4, 4, 4, 4]
trainer:
  default_root_dir: runs/tap_levels_last
