# The paper's fair baseline (§4.3: "a G-CUT3R variant without guidance trained on the same
# subset"): plain CUT3R fine-tuned with the same data, schedule, freeze policy and criterion as the
# guided run it is composed with; only the guidance is removed. Compose it after the data overlay,
# e.g. the Table-3 baseline:
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/paper/table3_data.yaml \
#       --config recipes/paper/baseline_no_guidance.yaml
model:
  init_args:
    guidance: null
    val_prior_sets: [none]
trainer:
  default_root_dir: runs/baseline_no_guidance
