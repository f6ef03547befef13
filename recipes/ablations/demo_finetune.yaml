# Demo ablation, stage 2 (the paper's setting in miniature): G-CUT3R initialised from the trained
# tiny CUT3R of demo_base_cut3r.yaml, encoder frozen as in the official fine-tuning, 200 steps.
#   gcut3r demo --config recipes/demo.yaml --config recipes/ablations/demo_finetune.yaml --out runs/demo_ft_zeroconv
#   gcut3r demo --config recipes/demo.yaml --config recipes/ablations/demo_finetune.yaml \
#       --config recipes/ablations/demo_fusion_conv.yaml --out runs/demo_ft_conv
# `--max-steps 0` evaluates the initialisation itself (zero-conv: exactly the base CUT3R).
model:
  init_args:
    init_checkpoint: runs/demo_base/checkpoints/last.ckpt   # from demo_base_cut3r.yaml
    freeze: encoder
    optim:
      lr: 1.0e-3
      min_lr: 1.0e-4
      warmup: 10
      weight_decay: 0.05
trainer:
  max_steps: 200
  val_check_interval: 200
