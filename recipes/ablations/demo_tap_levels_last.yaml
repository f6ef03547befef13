# Demo ablation (fusion placement, prior levels): the demo's four taps all read the last level of
# its 3-block prior ViTs instead of levels 0, 1, 2, 3, as ablations/tap_levels_last.yaml at demo size.
#   gcut3r demo --config recipes/demo.yaml --config recipes/ablations/demo_tap_levels_last.yaml --out runs/demo_tap_levels_last
model:
  init_args:
    guidance:
      tap_levels: [3, 3, 3, 3]
