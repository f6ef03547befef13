# Overlay (the official CUT3R criterion): add its RGB term (mean squared error of the predicted
# colour, weight 1) to the paper's L_point + L_pose. The paper writes two "primary components"; the
# official code that it follows trains the RGB head too, which keeps the released model's colour
# predictions (used for ray-map queries) from drifting while the decoder fine-tunes.
#   gcut3r fit --config recipes/gcut3r_512_all_priors.yaml --config recipes/overlays/official_rgb_loss.yaml
model:
  init_args:
    loss:
      rgb_weight: 1.0
trainer:
  default_root_dir: runs/official_rgb_loss
