# The pretrained tiny CUT3R of the demo: the stand-in for the official checkpoint that the demo's
# G-CUT3R fine-tunes (the paper's setting in miniature). A plain tiny CUT3R (no guidance), trained
# from scratch on 2048 procedural training clips; the held-out clips of the demo are other scenes.
# The demo ships the result (workflows/demo/assets/), so it never needs to run this; to retrain it
# (about 1.5 h on 2 CPU cores). It validates on clips of other seeds than the demo's 32 held-out
# test scenes, so that no setting is chosen on the scenes the demo reports (the shipped base's
# log, cut3r_tiny_base.metrics.csv, was validated on the test scenes; nothing was chosen from it).
# benchmarks/demo_base_diagnosis.py runs short variants of this recipe on the same clips.
#   gcut3r shards synthetic --out runs/demo_base/shards/train --clips 2048 --workers 2
#   gcut3r shards synthetic --out runs/demo_base/shards/val --clips 32 --split val --seed 1
#   OMP_NUM_THREADS=1 gcut3r fit --config recipes/demo.yaml --config recipes/demo_base.yaml
#   gcut3r export runs/demo_base/checkpoints/last.ckpt workflows/demo/assets/cut3r_tiny_base.pth
model:
  init_args:
    init_checkpoint: null          # from random weights (preset cut3r_tiny_dpt)
    freeze: none
    guidance: null                 # plain CUT3R
    val_prior_sets: [none]
    optim:
      lr: 3.0e-3                   # from scratch, as the demo recipe
      min_lr: 1.0e-5
      warmup: 100
      weight_decay: 0.05
      guidance_lr_scale: 1.0
      implementation: for-loop     # the kernel the shipped base was trained with
data:
  init_args:
    datasets:
      - {name: synthetic, urls: runs/demo_base/shards/train}
    val_datasets:                  # other seeds than the test scenes (split val, seed 1)
      - {name: synthetic_val, urls: runs/demo_base/shards/val}
trainer:
  max_steps: 5000
  val_check_interval: 500
  limit_val_batches: 8             # the 32 validation clips, 4 per batch
  default_root_dir: runs/demo_base
  logger:
    - class_path: gcut3r.train.loggers.CSVLogger   # null: <default_root_dir>/csv/version_N/metrics.csv
      init_args: {save_dir: null}
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # <default_root_dir>/checkpoints
      init_args: {dirpath: null, monitor: null, save_last: true, save_top_k: -1, every_n_train_steps: 500}
