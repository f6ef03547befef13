# Demo ablation (fusion placement, streams): the guidance also reaches the recurrent state (pooled
# G_t through its own zero-initialised 1x1 conv, broadcast over the state tokens), as
# ablations/streams_state.yaml at demo size.
#   gcut3r demo --config recipes/demo.yaml --config recipes/ablations/demo_streams_state.yaml --out runs/demo_streams_state
model:
  init_args:
    guidance:
      streams: [image, state]
