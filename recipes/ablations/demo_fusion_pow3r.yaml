# Ablation on the demo (Table 3 "Pow3R-dagger" in miniature): Pow3R-style injection - per-prior
# patch MLPs instead of the prior ViTs, one per-tap MLP inside the first image-decoder block,
# default init (no zero-init) - fine-tuned from the same base for the same steps.
#   gcut3r demo --config recipes/demo.yaml --config recipes/ablations/demo_fusion_pow3r.yaml --out runs/demo_pow3r
model:
  init_args:
    guidance:
      fusion: pow3r
      taps: [0]
trainer:
  default_root_dir: runs/demo_pow3r
