# The demo's fair baseline (the paper's §4.3 in miniature): the base CUT3R fine-tuned without
# guidance, same data, steps, learning rate and freeze policy as the guided demo. What the
# fine-tune alone does to the no-prior numbers, without any fusion layer.
#   gcut3r fit --config recipes/demo.yaml --config recipes/ablations/demo_baseline.yaml
model:
  init_args:
    guidance: null
    val_prior_sets: [none]
trainer:
  default_root_dir: runs/demo_baseline
