# The demo without the pretrained base: the tiny G-CUT3R trained from random weights (the demo
# before it fine-tuned a pretrained CUT3R). Zero-conv exists to protect a pretrained model; from
# scratch there is none, so this is the control for "what does the base bring".
#   gcut3r demo --config recipes/demo.yaml --config recipes/ablations/demo_from_scratch.yaml --out runs/demo_scratch
model:
  init_args:
    init_checkpoint: null          # random tiny backbone (preset cut3r_tiny_dpt)
    freeze: none                   # an untrained encoder must train
    optim:
      lr: 3.0e-3                   # from scratch (1e-3: pose priors barely used after 400 steps)
      min_lr: 1.0e-4
      warmup: 20
      weight_decay: 0.05
      guidance_lr_scale: 1.0
trainer:
  max_steps: 400
  val_check_interval: 200
  default_root_dir: runs/demo_scratch
