# Fusion placement on the demo, fine-tuned from the same base for the same steps, 3 seeds: where the
# guidance enters (first tap only vs all four positions of the tiny decoder), which stream receives
# it (image tokens vs also the pose token / the state), and early fusion into the encoder output.
#   OMP_NUM_THREADS=1 gcut3r ablate --spec recipes/ablate/demo_placement.yaml   # -> runs/ablate/demo_placement/
name: demo_placement
base: [recipes/demo.yaml]
axes:
  placement:
    all_taps: base
    first_tap: [recipes/ablations/demo_taps_first.yaml]
    pose_token: [recipes/ablations/demo_streams_pose_token.yaml]
    state: [recipes/ablations/demo_streams_state.yaml]
    encoder: [recipes/ablations/demo_encoder_fusion.yaml]
seeds: [0, 1, 2]
reference: {placement: all_taps}
seed_args: ["--seed_everything={seed}", "--model.init_args.seed={seed}", "--data.init_args.seed={seed}"]
fit_args: [--trainer.enable_progress_bar=false]
measure: demo
metrics: [L2, ATE, L2_scale_free]
