# The paper's Table 3 (tab:ablation_pow3r) in miniature: from the same pretrained tiny CUT3R and for
# the same steps, G-CUT3R with ZeroConv (recipes/demo.yaml), with default-initialised convs
# ("w/o ZeroConv"), the Pow3R-style adaptation, and the fair baseline fine-tuned without guidance;
# 3 seeds each, measured like `gcut3r demo` (L2 per view index, ATE, scale-free L2 per prior
# combination on the held-out shards), paired differences against ZeroConv.
#   make demo                                              # once: renders runs/demo/shards/{train,test}
#   OMP_NUM_THREADS=1 gcut3r ablate --spec recipes/ablate/demo_table3.yaml   # -> runs/ablate/demo_table3/
# 12 cells of the demo's fine-tune; `--jobs 2` on a machine with 4+ cores.
name: demo_table3
base: [recipes/demo.yaml]
axes:
  fusion:
    zeroconv: base
    conv: [recipes/ablations/demo_fusion_conv.yaml]
    pow3r: [recipes/ablations/demo_fusion_pow3r.yaml]
    baseline: [recipes/ablations/demo_baseline.yaml]
seeds: [0, 1, 2]
reference: {fusion: zeroconv}
seed_args: ["--seed_everything={seed}", "--model.init_args.seed={seed}", "--data.init_args.seed={seed}"]
fit_args: [--trainer.enable_progress_bar=false]
measure: demo
metrics: [L2, ATE, L2_scale_free]
