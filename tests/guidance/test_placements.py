"""Fusion placements (streams, early fusion into the encoder output, which level feeds which tap):
zero-init exactness for every prior combination, each variant wired (it changes the outputs once
its layers leave zero, and gradients reach them), the decoder-side semantics, and the configs."""

from __future__ import annotations

import itertools
from dataclasses import replace

import pytest
import torch
from prior_helpers import H, W, intrinsics, tiny_guidance, translation, views_with_priors

from gcut3r.backbone.model import DecoderGuidance
from gcut3r.errors import ConfigError
from gcut3r.guidance import GuidanceConfig
from gcut3r.layers.patch_embed import grid_positions
from gcut3r.synthetic_views import synthetic_views
from modalities import PAPER

#: The non-default placements (tiny decoder: taps 0..3; tiny prior encoders: 4 blocks).
PLACEMENTS = {
    "streams-pose-token": dict(streams=("image", "pose_token")),
    "streams-state": dict(streams=("image", "state")),
    "streams-pose-token-only": dict(streams=("pose_token",)),
    "streams-all-one-zeroconv": dict(streams=("image", "pose_token", "state"), zero_conv="shared"),
    "encoder-fusion": dict(encoder_fusion=True),
    "encoder-fusion-only": dict(encoder_fusion=True, taps=()),
    "tap-levels-last": dict(tap_levels=(4, 4, 4, 4)),
    "tap-levels-reversed": dict(tap_levels=(4, 3, 1, 0)),
    "shared-encoder-all": dict(
        shared_encoder=True, streams=("image", "pose_token", "state"), encoder_fusion=True, tap_levels=(2, 2, 4, 4)
    ),
}
#: The layers each placement adds (what the perturbation test moves off zero).
NEW_LAYERS = {
    "streams-pose-token": ("pose_token_convs",),
    "streams-state": ("state_convs",),
    "streams-pose-token-only": ("pose_token_convs",),
    "streams-all-one-zeroconv": ("pose_token_convs", "state_convs"),
    "encoder-fusion": ("encoder_conv",),
    "encoder-fusion-only": ("encoder_conv",),
    "tap-levels-last": ("zero_convs",),
    "tap-levels-reversed": ("zero_convs",),
    "shared-encoder-all": ("pose_token_convs", "state_convs", "encoder_conv"),
}


def _run(model, views, mode="batched"):
    with torch.no_grad():
        return model.forward_sequence(views, mode=mode)


def _max_diff(a, b):
    return max(float((x[k] - y[k]).abs().max()) for x, y in zip(a, b, strict=True) for k in x)


def views_every_combination(n: int = 3, seed: int = 0) -> list[dict]:
    """Views of a batch of 8 samples: sample b carries the priors of bit pattern b (sample 0 none,
    sample 7 all three), the same on every view (so the first-view rule of the pose holds)."""
    gen = torch.Generator().manual_seed(seed)
    combos = list(itertools.product([False, True], repeat=len(PAPER)))  # 8 patterns
    masks = {name: torch.tensor([c[j] for c in combos]) for j, name in enumerate(PAPER)}
    views = synthetic_views(n, H, W, batch=8, seed=seed)
    for i, v in enumerate(views):
        v["priors"] = {
            "intrinsics": {"camera_intrinsics": intrinsics(8), "mask": masks["intrinsics"]},
            "pose": {"camera_pose": translation(8, 0.1 * i), "mask": masks["pose"]},
            "depth": {"depthmap": 1 + 2 * torch.rand(8, H, W, generator=gen), "mask": masks["depth"]},
        }
    return views


def _perturb(guided, layers, scale=0.05):
    gen = torch.Generator().manual_seed(3)
    with torch.no_grad():
        for name in layers:
            for p in getattr(guided.guidance, name).parameters():
                p.add_(scale * torch.randn(p.shape, generator=gen))


# ------------------------------------------------------------------ zero-init exactness
@pytest.mark.parametrize("mode", ["batched", "recurrent"])
@pytest.mark.parametrize("name", list(PLACEMENTS))
def test_zero_init_placement_gives_exactly_cut3r_for_every_combination(tiny_model, make_guided, name, mode):
    guided = make_guided(**PLACEMENTS[name])
    views = views_every_combination()
    assert _max_diff(_run(tiny_model, views, mode), _run(guided, views, mode)) == 0.0


def test_zero_init_placements_stream_exactly_like_cut3r(tiny_model, make_guided):
    """Streaming (model.step: the state carries the guided memory) equals CUT3R's streaming."""
    guided = make_guided(streams=("image", "pose_token", "state"), encoder_fusion=True, tap_levels=(4, 4, 4, 4))
    plain_state = guided_state = None
    with torch.no_grad():
        for v in views_every_combination():
            plain, plain_state = tiny_model.step(v, plain_state)
            out, guided_state = guided.step(v, guided_state)
            assert all(torch.equal(out[k], plain[k]) for k in plain)
    assert torch.equal(guided_state.state_feat, plain_state.state_feat)
    assert torch.equal(guided_state.mem, plain_state.mem)


# ------------------------------------------------------------------ each variant is wired
@pytest.mark.parametrize("name", list(PLACEMENTS))
def test_perturbed_placement_changes_outputs_with_priors_only(tiny_model, make_guided, name):
    guided = make_guided(**PLACEMENTS[name])
    _perturb(guided, NEW_LAYERS[name])
    with_priors, without = views_with_priors(3), synthetic_views(3, H, W)
    assert _max_diff(_run(tiny_model, with_priors), _run(guided, with_priors)) > 1e-4
    assert _max_diff(_run(tiny_model, without), _run(guided, without)) == 0.0


@pytest.mark.parametrize("tap_levels", [(4, 4, 4, 4), (4, 3, 1, 0)], ids=["last", "reversed"])
def test_tap_levels_choose_what_the_taps_read(make_guided, tap_levels):
    """Same weights, other level mapping: other outputs (the default mapping is 0, 1, 3, 4)."""
    default, mapped = make_guided(), make_guided(tap_levels=tap_levels)
    assert set(default.state_dict()) == set(mapped.state_dict())
    _perturb(default, ("zero_convs",))
    mapped.load_state_dict(default.state_dict())
    assert default.guidance.levels() == [0, 1, 3, 4] and mapped.guidance.levels() == list(tap_levels)
    views = views_with_priors(2)
    assert _max_diff(_run(default, views), _run(mapped, views)) > 1e-4
    same = make_guided(tap_levels=(0, 1, 3, 4))  # the default mapping, spelt out
    same.load_state_dict(default.state_dict())
    assert _max_diff(_run(default, views), _run(same, views)) == 0.0


@pytest.mark.parametrize("name", list(PLACEMENTS))
def test_gradients_reach_the_placement_layers(make_guided, name):
    guided = make_guided(**PLACEMENTS[name]).train()
    out = guided.forward_sequence(views_with_priors(3))
    loss = sum(o["pts3d_in_other_view"].square().mean() + o["camera_pose"].square().sum() for o in out)
    loss.backward()
    for layer in NEW_LAYERS[name]:
        weights = [p for n, p in getattr(guided.guidance, layer).named_parameters() if n.endswith("weight")]
        assert weights and all(p.grad is not None and float(p.grad.abs().max()) > 0 for p in weights), layer


# ------------------------------------------------------------------ what each stream touches
def _decoder_inputs(model, batch=2):
    """A state (B, S, D), encoder features (B, N, E), their grid positions and a pose token (B, 1, D)."""
    torch.manual_seed(4)
    feat = torch.randn(batch, (H // 16) * (W // 16), model.config.enc_embed_dim)
    pos = grid_positions(batch, H // 16, W // 16, feat.device)
    return model.init_state(batch), feat, pos, torch.randn(batch, 1, model.config.dec_embed_dim)


def test_pose_token_residual_before_block_0_is_a_shifted_pose_token(tiny_model):
    state, feat, pos, pose = _decoder_inputs(tiny_model)
    r = torch.randn_like(pose)
    with torch.no_grad():
        s_ref, ref = tiny_model.decode(state, feat, pos, pose + r)
        s_got, got = tiny_model.decode(state, feat, pos, pose, guidance=DecoderGuidance(pose_token={0: r}))
        r_state = torch.randn(2, 1, tiny_model.config.dec_embed_dim)
        shifted = replace(state, state_feat=state.state_feat + r_state)
        s_ref2, ref2 = tiny_model.decode(shifted, feat, pos, pose)
        s_got2, got2 = tiny_model.decode(state, feat, pos, pose, guidance=DecoderGuidance(state={0: r_state}))
    assert torch.equal(s_ref, s_got) and all(torch.equal(a, b) for a, b in zip(ref, got, strict=True))
    assert torch.equal(s_ref2, s_got2) and all(torch.equal(a, b) for a, b in zip(ref2, got2, strict=True))


def test_residuals_after_the_last_block(tiny_model):
    """Position dec_depth: the pose-token residual reaches only the pose token, the state residual
    only the new state (and only when the new state is computed)."""
    depth = tiny_model.config.dec_depth
    state, feat, pos, pose = _decoder_inputs(tiny_model)
    r = torch.randn_like(pose)
    with torch.no_grad():
        s0, base = tiny_model.decode(state, feat, pos, pose)
        s1, out = tiny_model.decode(state, feat, pos, pose, guidance=DecoderGuidance(pose_token={depth: r}))
        s2, out2 = tiny_model.decode(state, feat, pos, pose, guidance=DecoderGuidance(state={depth: r}))
        s3, _ = tiny_model.decode(state, feat, pos, pose, need_state=False, guidance=DecoderGuidance(state={depth: r}))
    assert torch.equal(s0, s1) and torch.equal(out[-1][:, 1:], base[-1][:, 1:])
    assert not torch.equal(out[-1][:, :1], base[-1][:, :1])
    assert all(torch.equal(a, b) for a, b in zip(out2, base, strict=True)) and not torch.equal(s2, s0)
    assert s3 is None


def test_encoder_fusion_feeds_the_pose_memory_and_the_heads(make_guided, monkeypatch):
    """The early residual is added to f_i before the pose-memory query is taken: the query read
    and written is the mean of the guided f_i, and the heads' first input is the guided f_i."""
    guided = make_guided(encoder_fusion=True, taps=())
    _perturb(guided, ("encoder_conv",))
    seen: dict[str, list] = {"f": [], "r": [], "q": [], "head0": []}
    guided.enc_norm.register_forward_hook(lambda m, i, o: seen["f"].append(o))
    guided.guidance.encoder_conv.register_forward_hook(lambda m, i, o: seen["r"].append(o))
    original = guided.pose_retriever.update_mem
    monkeypatch.setattr(
        guided.pose_retriever, "update_mem", lambda mem, q, p: seen["q"].append(q) or original(mem, q, p)
    )
    head = guided.downstream_head.forward
    monkeypatch.setattr(guided.downstream_head, "forward", lambda x, *a: seen["head0"].append(x[0]) or head(x, *a))
    _run(guided, views_with_priors(2), mode="recurrent")
    for f, r, q, h0 in zip(seen["f"], seen["r"], seen["q"], seen["head0"], strict=False):
        torch.testing.assert_close(q, (f + r).mean(dim=1, keepdim=True), rtol=0, atol=0)
        assert torch.equal(h0, f + r)
    assert len(seen["q"]) == 1 and len(seen["head0"]) == 2  # the last view's state is not returned


def test_layers_per_placement(make_guided):
    g = make_guided(streams=("pose_token", "state"), encoder_fusion=True).guidance
    assert len(g.zero_convs) == 0 and len(g.pose_token_convs) == 4 and len(g.state_convs) == 4
    assert (g.encoder_conv.in_features, g.encoder_conv.out_features) == (16, 64)  # C -> E of the tiny preset
    one = make_guided(streams=("image", "state"), zero_conv="shared").guidance
    assert len(one.zero_convs) == 1 and len(one.state_convs) == 1 and not hasattr(one, "pose_token_convs")
    early = make_guided(encoder_fusion=True, taps=(), zero_conv="shared").guidance
    assert len(early.zero_convs) == 0 and not any(n.startswith("zero_convs") for n, _ in early.named_parameters())


def test_default_placement_adds_no_state_dict_key(make_guided, tiny_model):
    keys = set(make_guided().state_dict()) - set(tiny_model.state_dict())
    assert not any(k.split(".")[1] in ("pose_token_convs", "state_convs", "encoder_conv") for k in keys)
    added = set(make_guided(streams=("image", "pose_token", "state"), encoder_fusion=True).state_dict()) - keys
    assert {k.split(".")[1] for k in added - set(tiny_model.state_dict())} == {
        "pose_token_convs",
        "state_convs",
        "encoder_conv",
    }


def test_restricted_modality_does_not_feed_the_encoder_fusion(make_guided):
    guided = make_guided(encoder_fusion=True, modality_args={"depth": {"taps": (0,)}})
    _perturb(guided, ("encoder_conv",))
    calls = []
    guided.guidance.encoder_conv.register_forward_hook(lambda *a: calls.append(1))
    views = synthetic_views(2, H, W)
    for v in views:
        v["priors"] = {"depth": {"depthmap": torch.ones(1, H, W)}}
    _run(guided, views)
    assert calls == []


# ------------------------------------------------------------------ configs
def test_placement_fields_round_trip_and_default_to_the_paper():
    cfg = tiny_guidance(streams=("state", "image"), encoder_fusion=True, tap_levels=[4, 4, 4, 4])
    assert cfg.streams == ("image", "state") and cfg.tap_levels == (4, 4, 4, 4)
    assert GuidanceConfig.from_dict(cfg.to_dict()) == cfg
    old = tiny_guidance().to_dict()
    for key in ("streams", "encoder_fusion", "tap_levels"):  # a checkpoint written before the fields
        old.pop(key)
    assert GuidanceConfig.from_dict(old) == tiny_guidance()
    paper = GuidanceConfig(PAPER)
    assert (paper.streams, paper.encoder_fusion, paper.tap_levels) == (("image",), False, None)
    assert GuidanceConfig(PAPER, streams="image,pose_token").streams == ("image", "pose_token")


@pytest.mark.parametrize(
    "kw, message",
    [
        (
            dict(streams=("image", "pose")),
            r"streams must be .*\['image', 'pose_token', 'state'\].*got \['image', 'pose'\]",
        ),
        (dict(streams=()), r"streams must be a non-empty"),
        (dict(streams=("image", "image")), r"streams must be .*distinct"),
        (dict(tap_levels=(4, 4)), r"tap_levels needs one prior-encoder level per tap \(4 taps"),
        (dict(tap_levels=(0, 1, 2, 5)), r"tap_levels \[5\] are not levels of a 4-block prior encoder"),
        (dict(tap_levels=(-1, 1, 2, 3)), r"tap_levels \[-1\]"),
        (dict(taps=()), r"taps is empty: .*encoder_fusion true"),
        (dict(taps=(), encoder_fusion=True, streams=("state",)), r"streams \['state'\] need decoder taps"),
        (dict(fusion="pow3r", streams=("image", "pose_token")), r"fusion='pow3r' injects into the image tokens only"),
        (dict(fusion="pow3r", encoder_fusion=True), r"fusion='pow3r' .* set encoder_fusion false"),
        (dict(fusion="pow3r", tap_levels=(1, 1, 1)), r"fusion='pow3r' .* set tap_levels null"),
    ],
)
def test_bad_placements_are_one_line_config_errors(kw, message):
    with pytest.raises(ConfigError, match=message) as info:
        tiny_guidance(**kw)
    assert "\n" not in str(info.value)


def test_tap_levels_follow_the_encoder_depth():
    assert tiny_guidance(encoder_depth=2, tap_levels=(2, 2, 2, 2)).tap_levels == (2, 2, 2, 2)
    with pytest.raises(ConfigError, match=r"use 0 \(stem tokens\) to 2"):
        tiny_guidance(encoder_depth=2, tap_levels=(3, 3, 3, 3))
