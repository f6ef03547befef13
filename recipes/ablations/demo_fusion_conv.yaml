# Ablation on the demo: plain (default-initialised) 1x1 conv fusion instead of zero-conv, same steps.
#   gcut3r demo --config recipes/demo.yaml --config recipes/ablations/demo_fusion_conv.yaml --out runs/demo_conv
model:
  init_args:
    guidance:
      fusion: conv
