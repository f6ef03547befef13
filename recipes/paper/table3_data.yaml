# The paper's ablation setting (Table 3, tab:ablation_pow3r): training on Waymo + ScanNet++ only,
# evaluation on held-out Waymo and ScanNet++ scenes with four *consecutive* views, L2/1..4 per
# dataset. Compose it with a fusion overlay for each row group (docs/reproducing.md has every line):
#   gcut3r fit  --config recipes/gcut3r_512_all_priors.yaml --config recipes/paper/table3_data.yaml
#   gcut3r fit  ... --config recipes/ablations/fusion_conv.yaml  --trainer.default_root_dir runs/table3_conv
#   gcut3r fit  ... --config recipes/ablations/fusion_pow3r.yaml --trainer.default_root_dir runs/table3_pow3r
#   gcut3r test --config recipes/gcut3r_512_all_priors.yaml --config recipes/paper/table3_data.yaml \
#       --ckpt_path runs/table3_zeroconv/checkpoints/last.ckpt
# The test run logs test/<dataset>/<KPD>/L2/i (normalised, the training-time metric) and
# test/<dataset>/<KPD>/L2m/i (metres: the table's units are not stated; its Waymo values look metric).
#
# Held-out scenes come from the official splits (the converters' --split; lists under each root's
# splits/ folder, see datamodules/FORMAT.md):
#   gcut3r shards convert --dataset waymo     --root data/processed_waymo     --split train --out shards/waymo
#   gcut3r shards convert --dataset waymo     --root data/processed_waymo     --split val   --out shards_val/waymo
#   gcut3r shards convert --dataset scannetpp --root data/processed_scannetpp --split train --out shards/scannetpp
#   gcut3r shards convert --dataset scannetpp --root data/processed_scannetpp --split val   --out shards_val/scannetpp
data:
  init_args:
    datasets:                      # paper: "the same dataset subset, comprising Waymo and ScanNet++"
      - {name: waymo, urls: shards/waymo, samples_per_epoch: 10000}
      - {name: scannetpp, urls: shards/scannetpp, samples_per_epoch: 10000}
    val_datasets:                  # held out; views s, s+1, s+2, s+3 of each clip
      - {name: waymo, urls: shards_val/waymo, consecutive: true}
      - {name: scannetpp, urls: shards_val/scannetpp, consecutive: true}
    test_datasets:
      - {name: waymo, urls: shards_val/waymo, consecutive: true}
      - {name: scannetpp, urls: shards_val/scannetpp, consecutive: true}
trainer:
  default_root_dir: runs/table3_zeroconv
  max_steps: 25000                 # choice: 20 epochs of 2 x 10k samples at 16 per step; the paper: "an equal number of epochs"
  val_check_interval: 2500
