# The demo-size fusion ablation: zero-conv (recipes/demo.yaml) vs plain 1x1 conv fusion
# (recipes/ablations/demo_fusion_conv.yaml), 3 seeds each, measured like `gcut3r demo` (L2 per view
# index, ATE and scale-free L2 per prior combination on the held-out shards).
#   make demo                                             # once: renders runs/demo/shards/{train,test}
#   OMP_NUM_THREADS=1 gcut3r ablate --spec recipes/ablate/demo_fusion.yaml   # -> runs/ablate/demo_fusion/
# 6 cells of 400 steps; add `--jobs 2` on a machine with 4+ cores. docs/ablations.md explains the
# keys, the outputs and how to read the intervals.
name: demo_fusion
base: [recipes/demo.yaml]
axes:
  fusion:
    zeroconv: base
    conv: [recipes/ablations/demo_fusion_conv.yaml]
seeds: [0, 1, 2]
reference: {fusion: zeroconv}
# the seed of the weights, the prior draws and the data order (the shards stay those of `make demo`)
seed_args: ["--seed_everything={seed}", "--model.init_args.seed={seed}", "--data.init_args.seed={seed}"]
fit_args: [--trainer.enable_progress_bar=false]
measure: demo
metrics: [L2, ATE, L2_scale_free]
