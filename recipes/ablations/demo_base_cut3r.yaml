# Demo ablation, stage 1: a plain tiny CUT3R (no guidance) trained on the demo shards, the stand-in
# for the official checkpoint that G-CUT3R starts from. Run `gcut3r demo` first (it renders the shards).
#   gcut3r fit --config recipes/demo.yaml --config recipes/ablations/demo_base_cut3r.yaml
#   -> runs/demo_base/checkpoints/last.ckpt, used by demo_finetune.yaml
model:
  init_args:
    guidance: null
    val_prior_sets: [none]
trainer:
  default_root_dir: runs/demo_base
  logger:
    - class_path: lightning.pytorch.loggers.CSVLogger
      init_args: {save_dir: runs/demo_base, name: csv}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args: {dirpath: runs/demo_base/checkpoints, save_last: true, save_top_k: 0}
