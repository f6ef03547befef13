# Where the guidance enters, on the demo, fine-tuned from the same base for the same steps, 3 seeds:
# at which decoder positions (before the first block only; before the first two, the analogue of
# the paper's first 5 of 13 positions; all four positions of the tiny decoder, the demo's default:
# before each of its 3 blocks and after the last), which stream receives it besides the image
# tokens (the pose token; the state tokens), and early fusion into the image encoder's output.
#   OMP_NUM_THREADS=1 gcut3r ablate --spec recipes/ablate/demo_placement.yaml --jobs 2 \
#       --reuse runs/ablate/demo_table3       # all_taps = table3's ZeroConv cells: copied, not retrained
#   -> runs/ablate/demo_placement/ (18 cells; 15 to train after the reuse)
name: demo_placement
base: [recipes/demo.yaml]
axes:
  placement:
    all_taps: base
    first_tap: [recipes/ablations/demo_taps_first.yaml]
    first_two: [recipes/ablations/demo_taps_first_two.yaml]
    pose_token: [recipes/ablations/demo_streams_pose_token.yaml]
    state: [recipes/ablations/demo_streams_state.yaml]
    encoder: [recipes/ablations/demo_encoder_fusion.yaml]
seeds: [0, 1, 2]
reference: {placement: all_taps}
seed_args: ["--seed_everything={seed}", "--model.init_args.seed={seed}", "--data.init_args.seed={seed}"]
fit_args: [--trainer.enable_progress_bar=false]
measure: demo
metrics: [L2, ATE, L2_scale_free]
