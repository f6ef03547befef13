# Ablation (fusion placement, streams): at every tap the guidance also reaches CUT3R's pose token
# (the token prepended to the image tokens): the mean of G_t over the tokens through its own
# zero-initialised 1x1 conv, added to the pose token (gcut3r/guidance/placement.py). The paper
# fuses into the image tokens only; this asks whether a direct route to the camera head helps.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/streams_pose_token.yaml
model:
  init_args:
    guidance:
      streams: [image, pose_token]
trainer:
  default_root_dir: runs/streams_pose_token
