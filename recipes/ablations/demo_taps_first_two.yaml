# Placement ablation on the demo: guidance enters before the first two decoder blocks only (taps
# 0 and 1 of the demo decoder's four positions 0-3) — the demo's analogue of the paper's 5 of 13.
#   gcut3r demo --config recipes/demo.yaml --config recipes/ablations/demo_taps_first_two.yaml --out runs/demo_taps_first_two
model:
  init_args:
    guidance:
      taps: [0, 1]
trainer:
  default_root_dir: runs/demo_taps_first_two
