# Long sequences: 16-view clips trained with truncated back-propagation through the recurrent
# state in chunks of 4 views (the official long-context training idea). Manual optimisation:
# the trainer's gradient clipping is off and tbptt_grad_clip applies instead.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/ablations/long_context_tbptt.yaml
model:
  init_args:
    tbptt_chunk: 4
    tbptt_grad_clip: 1.0
data:
  init_args:
    num_views: 16
    batch_size: 1
trainer:
  default_root_dir: runs/long_context_tbptt
  gradient_clip_val: null
