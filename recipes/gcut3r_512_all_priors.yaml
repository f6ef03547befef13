# G-CUT3R as the paper writes it: one model trained on random subsets of {intrinsics, pose, depth},
# initialised from the official 512 DPT checkpoint, 4-view sequences of the 12-dataset mix (10k
# samples each), AdamW lr 1e-5 with linear warm-up + cosine decay, 4 GPUs. Where the paper is
# silent the value is our documented choice: recipes/README.md has the table of decisions,
# recipes/overlays/ the alternatives we believe may be better, docs/reproducing.md the command lines
# of every table. Every key: `gcut3r fit --help` / the class docstrings.
#
# Launch
#   one node, 4 GPUs:   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml
#   several nodes:      Lightning reads torchrun / SLURM environments; set the node count:
#     torchrun --nnodes 2 --nproc-per-node 4 --rdzv-backend c10d --rdzv-endpoint HOST:29500 \
#       $(which gcut3r) fit --config recipes/gcut3r_512_all_priors.yaml --trainer.num_nodes 2
#     # or inside an sbatch script with --ntasks-per-node=4 --gpus-per-node=4:
#     srun gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --trainer.num_nodes 2
#   resume:             add --ckpt_path runs/gcut3r_512/checkpoints/last.ckpt (same max_steps: the
#                       learning-rate schedule is defined by it)
#   ablations:          add a second --config recipes/ablations/<axis>.yaml
#   will it fit?        gcut3r plan --config recipes/gcut3r_512_all_priors.yaml --preset cut3r_512_dpt --device a100-80gb
#
# Data: the 12 datasets of the paper, 10k samples each per epoch, as gcut3r shards. Build them
# once from the official preprocessing's output, e.g.
#   gcut3r shards convert --dataset scannet --root data/processed_scannet --out shards/scannet --workers 8
# (one per dataset; `gcut3r shards convert --help`). Shards may also live on object storage:
#   urls: "pipe:aws s3 cp s3://my-bucket/shards/scannet/scannet-train-{000000..000511}.tar -"
#   urls: "pipe:gsutil cat gs://my-bucket/shards/scannet/scannet-train-{000000..000511}.tar"
seed_everything: 0
model:
  class_path: gcut3r.train.module.GCUT3RModule
  init_args:
    init_checkpoint: checkpoints/cut3r_512_dpt_4_64.pth   # the official release (bring your own)
    guidance: guidance/paper.yaml                            # K, P, D; 4-block ViTs; zero-conv x 5 taps
    freeze: encoder                                          # choice: as the official fine-tuning (paper silent)
    priors:
      probabilities: null          # paper: random subsets; choice: the 8 combinations of {K, P, D} equally likely
      per_view: false              # choice: one combination per sample (true: per view)
      simulate: true               # choice: noisy priors from GT (levels: modality docs; overlays/exact_priors.yaml)
      non_metric: drop             # choice: no pose / depth prior on non-metric datasets, as CUT3R's pose inputs
    loss:
      rgb_weight: 0.0              # paper: L_point + L_pose; the official criterion's RGB term: overlays/official_rgb_loss.yaml
    optim:
      lr: 1.0e-5                   # paper: AdamW, 1e-5, linear warm-up + cosine decay
      min_lr: 1.0e-6               # choice: lr / 10, as the official fine-tuning configs
      betas: [0.9, 0.95]           # choice: the official training's AdamW betas
      weight_decay: 0.05           # choice: official
      warmup: 0.05                 # choice: fraction of max_steps (official: 0.5 of 10 epochs)
      implementation: auto         # speed only: fused AdamW where available (the same step)
    gradient_checkpointing: true   # speed/memory only: the same numbers
    compile: false                 # speed only: torch.compile of the repeated blocks (docs/training.md)
    mode: batched                  # the official training forward
    val_prior_sets: [none, K, P, D, KP, KD, PD, KPD]
    log_images_every_n_steps: 500
data:
  class_path: datamodules.mix.MixDataModule
  init_args:
    datasets:                      # paper: these 12, 10,000 samples each per epoch
      - {name: scannet, urls: shards/scannet, samples_per_epoch: 10000}
      - {name: scannetpp, urls: shards/scannetpp, samples_per_epoch: 10000}
      - {name: arkitscenes, urls: shards/arkitscenes, samples_per_epoch: 10000}
      - {name: waymo, urls: shards/waymo, samples_per_epoch: 10000}
      - {name: megadepth, urls: shards/megadepth, samples_per_epoch: 10000}
      - {name: dl3dv, urls: shards/dl3dv, samples_per_epoch: 10000}
      - {name: co3d, urls: shards/co3d, samples_per_epoch: 10000}
      - {name: wildrgbd, urls: shards/wildrgbd, samples_per_epoch: 10000}
      - {name: mapfree, urls: shards/mapfree, samples_per_epoch: 10000}
      - {name: tartanair, urls: shards/tartanair, samples_per_epoch: 10000}
      - {name: blendedmvs, urls: shards/blendedmvs, samples_per_epoch: 10000}
      - {name: hypersim, urls: shards/hypersim, samples_per_epoch: 10000}
    val_datasets:                  # choice: the paper defines no validation during training
      - {name: scannet, urls: shards_val/scannet}
      - {name: waymo, urls: shards_val/waymo}
    num_views: 4                   # paper: sequences of four images
    resolutions: [[512, 384], [512, 336], [512, 288], [512, 256], [512, 208], [512, 144], [384, 512], [336, 512], [288, 512], [256, 512]]
    val_resolution: [512, 384]
    aug_crop: 16                   # official
    color_jitter: true             # official
    batch_size: 4                  # choice: per GPU (official fine-tuning: 4, with 4 accumulation steps)
    num_workers: 8
    shuffle_buffer: 64
trainer:
  accelerator: gpu
  devices: 4                     # paper: four A100s
  strategy: ddp_find_unused_parameters_true   # priors absent from a batch and the ray-map encoder get no gradient (official: find_unused_parameters=True)
  precision: bf16-mixed          # choice (official: amp)
  max_steps: 300000               # choice: the paper gives "ten days on four A100s", not steps (docs/reproducing.md)
  accumulate_grad_batches: 1
  gradient_clip_val: 1.0
  val_check_interval: 5000
  check_val_every_n_epoch: null
  limit_val_batches: 64
  log_every_n_steps: 50
  default_root_dir: runs/gcut3r_512  # every output of the run: an overlay that sets only this moves them all
  logger:
    - class_path: gcut3r.train.loggers.WandbLogger   # online with a W&B key, offline otherwise
      init_args: {project: gcut3r}                   # name, save_dir: from default_root_dir
    - class_path: gcut3r.train.loggers.CSVLogger     # <default_root_dir>/csv/version_N/metrics.csv
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint   # <default_root_dir>/checkpoints
      init_args: {monitor: val/L2, mode: min, save_top_k: 2, save_last: true, every_n_train_steps: 5000}
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args: {logging_interval: step}
