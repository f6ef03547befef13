# Ablation (fusion placement, streams): at every tap the guidance also reaches the recurrent state:
# the mean of G_t over the tokens through its own zero-initialised 1x1 conv, broadcast over the
# state tokens before each state-decoder block (gcut3r/guidance/placement.py). The paper fuses into
# the image tokens only, which the state reads through cross-attention; this adds a direct route
# into the memory that later views read.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/streams_state.yaml
model:
  init_args:
    guidance:
      streams: [image, state]
trainer:
  default_root_dir: runs/streams_state
