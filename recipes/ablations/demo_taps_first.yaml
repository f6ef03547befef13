# Placement ablation on the demo: guidance enters before the first decoder block only (the demo's
# default: before each of the 3 blocks and after the last, taps 0-3).
#   gcut3r demo --config recipes/demo.yaml --config recipes/ablations/demo_taps_first.yaml --out runs/demo_taps_first
model:
  init_args:
    guidance:
      taps: [0]
trainer:
  default_root_dir: runs/demo_taps_first
