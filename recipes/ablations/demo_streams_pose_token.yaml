# Demo ablation (fusion placement, streams): the guidance also reaches the pose token (pooled G_t
# through its own zero-initialised 1x1 conv), as ablations/streams_pose_token.yaml at demo size.
#   gcut3r demo --config recipes/demo.yaml --config recipes/ablations/demo_streams_pose_token.yaml --out runs/demo_streams_pose_token
model:
  init_args:
    guidance:
      streams: [image, pose_token]
