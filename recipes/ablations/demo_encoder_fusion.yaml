# Demo ablation (fusion placement, early fusion): the four decoder taps plus a zero-initialised
# fusion into the image encoder's output, as ablations/encoder_fusion.yaml at demo size.
#   gcut3r demo --config recipes/demo.yaml --config recipes/ablations/demo_encoder_fusion.yaml --out runs/demo_encoder_fusion
model:
  init_args:
    guidance:
      encoder_fusion: true
