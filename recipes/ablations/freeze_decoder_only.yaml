# Ablation (freeze policy, regex groups): official encoder freeze, plus keep the heads frozen;
# decoders, pose memory and guidance train.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/freeze_decoder_only.yaml
model:
  init_args:
    freeze: encoder
    freeze_regex: ['^downstream_head\.']
trainer:
  default_root_dir: runs/freeze_decoder_only
