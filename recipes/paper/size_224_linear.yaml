# The paper's 224 rows: G-CUT3R initialised from the official 224 model with linear heads
# (cut3r_224_linear_4.pth), trained and evaluated at 224x224 like that model (the official 224
# fine-tuning config: 224x224 only, aug_crop 16). The paper says both "linear layers serve as output
# heads" and "initialized using pre-trained CUT3R weights for images of size 512" (which have DPT
# heads); one model per size, each from its own release, is the reading consistent with every table
# having 224 and 512 rows (docs/reproducing.md). Everything else as the 512 recipe.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/paper/size_224_linear.yaml
model:
  init_args:
    init_checkpoint: checkpoints/cut3r_224_linear_4.pth   # the official 224 release (bring your own)
data:
  init_args:
    resolutions: [[224, 224]]
    val_resolution: [224, 224]
trainer:
  default_root_dir: runs/gcut3r_224
