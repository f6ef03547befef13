# G-CUT3R guidance as the paper writes it (gcut3r.guidance.GuidanceConfig). Each key says whether
# the paper states it ("paper") or is silent and this is our documented choice ("choice"); the
# whole table is in recipes/README.md, the alternatives are overlays in recipes/overlays/.
modalities: [intrinsics, pose, depth]  # paper: K, P, D
encoder_depth: 4             # paper: 4 transformer blocks per modality encoder
embed_dim: null              # paper: 768 (null = the decoder width, 768 for the released models)
num_heads: null              # paper: 12 (null = the decoder's heads)
mlp_ratio: 4.0               # choice: ViT-B's ratio (the paper names ViT blocks, not their MLP width)
taps: [0, 1, 2, 3, 4]        # paper: before the first decoder block and after each of the next four
fusion: zeroconv             # paper: zero-initialised 1x1 convolution on G = F^D + F^K + F^P
zero_conv: per_tap           # choice: one ZeroConv per fusion (paper: "a ZeroConv layer"; overlays/shared_zero_conv.yaml)
shared_encoder: false        # paper: "not shared between modalities"
stem_pre_conv: 0             # choice: the stem is one 16x16 patch conv (overlays/stem_pre_conv.yaml: full-resolution conv first)
streams: [image]             # paper: eq. 5 adds the guidance to the image tokens F^I (ablations/streams_*.yaml: pose token, state)
encoder_fusion: false        # paper: fusion in the decoder only (ablations/encoder_fusion*.yaml: into the encoder output)
tap_levels: null             # choice: each tap reads the prior-ViT level of its position (ablations/tap_levels_last.yaml)
modality_args:
  intrinsics:
    ray_mode: paper          # paper eq. 1/2: normalise(P [K^-1 (m, n, 1); 1]) with a pose, K^-1 (m, n, 1) without
  pose:
    rotation: none           # paper: X^P = t (3 channels; overlays/pose_canonical_rays.yaml adds rotation rays)
  depth:
    scale: log               # choice: the paper says "normalized in [0,1]"; log(1 + d) / log(1 + max_depth)
    max_depth: 100.0         # choice: metres mapped to 1
