# The embedded demo, in the paper's setting: G-CUT3R initialised from a pretrained CUT3R (here the
# shipped tiny base, workflows/demo/assets/cut3r_tiny_base.pth, trained by recipes/demo_base.yaml),
# image encoder frozen, zero-initialised guidance, random prior subsets, a short fine-tune on
# procedural synthetic shards (CPU).
#   gcut3r demo                                   # renders the shards, runs this recipe, evaluates
#   gcut3r fit --config recipes/demo.yaml         # the training alone (needs the shards below:
#       gcut3r shards synthetic --out runs/demo/shards/train --clips 256 --workers 2
#       gcut3r shards synthetic --out runs/demo/shards/test --clips 32 --split test)
# Every key is explained by `gcut3r fit --help` and the docstrings of the classes named here.
# On a 2-core CPU run it with OMP_NUM_THREADS=1 (the demo does): for this model one thread is
# ~2.5x faster than two, and the loader worker takes the other core.
# recipes/ablations/demo_from_scratch.yaml: the same without the base (random init, everything trains).
seed_everything: 0
model:
  class_path: gcut3r.train.module.GCUT3RModule
  init_args:
    preset: cut3r_tiny_dpt         # used only without init_checkpoint
    init_checkpoint: workflows/demo/assets/cut3r_tiny_base.pth   # the pretrained tiny CUT3R (2.5 MB)
    freeze: encoder                # as the official fine-tuning: the image encoder stays
    guidance:
      modalities: [intrinsics, pose, depth]
      num_heads: 2                 # tiny decoder width 16
      encoder_depth: 3             # ViT blocks per prior encoder
      taps: [0, 1, 2, 3]           # the tiny decoder has 3 blocks: positions 0..3
      fusion: zeroconv             # recipes/ablations/demo_fusion_conv.yaml: plain conv
      modality_args:               # the paper's encodings (recipes/guidance/paper.yaml)
        intrinsics: {ray_mode: paper}
        pose: {rotation: none}
        depth: {scale: log, max_depth: 100.0}
    priors:
      probabilities: null          # all 8 combinations of {K, P, D} equally likely
      per_view: false
      simulate: true               # noisy / sparse priors in training (each modality's simulate)
    optim:
      lr: 3.0e-4                   # the backbone's fine-tuning rate (benchmarks/demo_lr_sweep.py; README)
      min_lr: 1.0e-5
      warmup: 10
      weight_decay: 0.05
      guidance_lr_scale: 10.0      # guidance at 3e-3: zero-init taps grow within 200 steps (at 1x priors stay unused)
      implementation: for-loop     # the kernel the documented demo numbers were trained with (auto: fused, faster)
    val_prior_sets: [none, K, P, D, KP, KD, PD, KPD]
    log_images_every_n_steps: 100
data:
  class_path: datamodules.MixDataModule
  init_args:
    datasets:
      - {name: synthetic, urls: runs/demo/shards/train}
    val_datasets:                  # held-out scenes (other seeds than the training clips)
      - {name: synthetic_heldout, urls: runs/demo/shards/test}
    test_datasets:
      - {name: synthetic_heldout, urls: runs/demo/shards/test}
    num_views: 4
    resolutions: [[96, 64]]        # (W, H) = the rendered size
    aug_crop: 8
    color_jitter: true
    batch_size: 4
    num_workers: 1
    shuffle_buffer: 32
trainer:
  accelerator: cpu
  devices: 1
  precision: 32-true
  max_steps: 200                   # a short fine-tune of the pretrained base
  val_check_interval: 200          # steps (the training stream is endless)
  check_val_every_n_epoch: null
  limit_val_batches: 2
  gradient_clip_val: 1.0
  log_every_n_steps: 10
  default_root_dir: runs/demo
  logger:
    - class_path: gcut3r.train.loggers.CSVLogger   # <default_root_dir>/csv/version_N/metrics.csv
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # <default_root_dir>/checkpoints
      init_args: {monitor: val/L2, mode: min, save_last: true, save_top_k: 1}
