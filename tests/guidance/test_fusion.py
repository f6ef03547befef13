"""Fusion: zero-init exactness, learning, per-view/per-sample priors, tap placements, variants."""

from __future__ import annotations

import pytest
import torch
from prior_helpers import H, W, intrinsics, translation, views_with_priors

from gcut3r.synthetic_views import synthetic_views

VARIANTS = [
    dict(fusion="zeroconv"),
    dict(fusion="zeroconv", shared_encoder=True),
    dict(fusion="conv"),
    dict(fusion="pow3r"),
    dict(fusion="zeroconv", zero_conv="shared"),
    dict(fusion="zeroconv", stem_pre_conv=8),
]
IDS = ["zeroconv", "shared", "conv", "pow3r", "one-zeroconv", "pre-conv"]
ZERO_INIT = [VARIANTS[i] for i in (0, 1, 4, 5)]


def _run(model, views, mode="batched"):
    with torch.no_grad():
        return model.forward_sequence(views, mode=mode)


def _max_diff(a, b):
    return max(float((x[k] - y[k]).abs().max()) for x, y in zip(a, b, strict=True) for k in x)


@pytest.mark.parametrize("mode", ["batched", "recurrent"])
@pytest.mark.parametrize("kw", ZERO_INIT, ids=["zeroconv", "zeroconv-shared", "one-zeroconv", "pre-conv"])
def test_zero_init_gives_exactly_cut3r(tiny_model, make_guided, kw, mode):
    guided = make_guided(**kw)
    views = views_with_priors(3, batch=2)
    assert _max_diff(_run(tiny_model, views, mode), _run(guided, views, mode)) == 0.0


@pytest.mark.parametrize("kw", [VARIANTS[2], VARIANTS[3]], ids=["conv", "pow3r"])
def test_default_init_variants_change_outputs_at_once(tiny_model, make_guided, kw):
    """The ablations without zero-init disturb the pre-trained model from the first step."""
    views = views_with_priors(3)
    assert _max_diff(_run(tiny_model, views), _run(make_guided(**kw), views)) > 1e-3


@pytest.mark.parametrize("kw", VARIANTS, ids=IDS)
def test_one_step_on_the_guidance_changes_outputs_with_priors_only(make_guided, kw):
    guided = make_guided(**kw)
    with_priors = views_with_priors(3)
    without = synthetic_views(3, H, W)
    before_with, before_without = _run(guided, with_priors), _run(guided, without)
    opt = torch.optim.SGD(guided.guidance.parameters(), lr=0.1)
    guided.train()
    out = guided.forward_sequence(with_priors)
    loss = sum(o["pts3d_in_other_view"].square().mean() + o["camera_pose"].square().sum() for o in out)
    loss.backward()
    assert all(p.grad is not None for p in guided.guidance.parameters() if p.requires_grad and p.dim() > 1)
    opt.step()
    guided.eval()
    assert _max_diff(before_with, _run(guided, with_priors)) > 1e-5
    assert _max_diff(before_without, _run(guided, without)) == 0.0  # no prior: no residual at all


def test_priors_per_view_and_per_sample_match_separate_runs(make_guided):
    """One batch mixing views and samples with no prior, one prior or all of them."""
    guided = make_guided(fusion="conv")  # non-zero init so that priors matter
    views = synthetic_views(3, H, W, batch=3, seed=5)
    depth = 1 + torch.rand(3, 3, H, W)
    for i, v in enumerate(views):
        priors = {"depth": {"depthmap": depth[i], "mask": torch.tensor([True, False, i != 1])}}
        if i != 2:
            priors["intrinsics"] = {"camera_intrinsics": intrinsics(3), "mask": torch.tensor([False, False, True])}
        priors["pose"] = {"camera_pose": translation(3, 0.2 * i), "mask": torch.tensor([True, False, True])}
        v["priors"] = priors
    mixed = _run(guided, views)
    for b in range(3):
        single = []
        for v in views:
            sv = {k: t[b : b + 1] for k, t in v.items() if k != "priors"}
            sv["priors"] = {}
            for name, p in v["priors"].items():
                if bool(p["mask"][b]):
                    sv["priors"][name] = {k: t[b : b + 1] for k, t in p.items() if k != "mask"}
            single.append(sv)
        alone = _run(guided, single)
        for i in range(3):
            for key in alone[i]:
                torch.testing.assert_close(mixed[i][key][b : b + 1], alone[i][key], atol=2e-5, rtol=1e-5)


def test_absent_modalities_cost_no_encoder_compute(make_guided, monkeypatch):
    guided = make_guided()
    calls = []
    for name, m in guided.guidance.modalities.items():
        original = m.features
        monkeypatch.setattr(m, "features", lambda x, n, o=original, nm=name: calls.append((nm, x.shape[0])) or o(x, n))
    views = synthetic_views(2, H, W, batch=4)
    views[1]["priors"] = {"depth": {"depthmap": torch.ones(4, H, W), "mask": torch.tensor([False, True, False, True])}}
    _run(guided, views)
    assert calls == [("depth", 2)]  # only the two present samples of the one view with depth


@pytest.mark.parametrize("taps", [(0,), (0, 1, 2, 3), (1, 3), (3,)], ids=["first", "all", "odd", "after-last"])
def test_every_tap_placement_runs_and_reaches_the_output(make_guided, taps):
    guided = make_guided(fusion="conv", taps=taps)
    views = views_with_priors(2)
    assert len(guided.guidance.zero_convs) == len(taps)
    out = _run(guided, views)
    assert _max_diff(out, _run(guided, synthetic_views(2, H, W))) > 0


def test_modality_restricted_to_some_taps(make_guided):
    guided = make_guided(modality_args={"depth": {"taps": (0,)}})
    assert guided.guidance.modalities["depth"].taps == (0,)
    with pytest.raises(ValueError, match=r"feeds taps \[7\]"):
        make_guided(modality_args={"depth": {"taps": (7,)}})


def test_tap_beyond_the_decoder_is_refused(make_guided):
    with pytest.raises(ValueError, match="tap position 4 is beyond the decoder"):
        make_guided(taps=(0, 4))


def test_shared_encoder_has_one_vit(make_guided):
    guided = make_guided(shared_encoder=True)
    assert len(guided.guidance.shared_blocks) == 4
    assert all(len(m.blocks) == 0 and m.stem is not None for m in guided.guidance.modalities.values())


def test_pow3r_variant_structure(make_guided):
    guided = make_guided(fusion="pow3r")
    g = guided.guidance
    assert all(m.stem is None for m in g.modalities.values())  # no modality ViT, patch MLPs instead
    assert set(g.pow3r_embed) == {"intrinsics", "pose", "depth"}
    assert len(g.pow3r_inject["depth"]) == 3 and not hasattr(g, "zero_convs")


def test_guidance_keys_live_under_their_prefix(make_guided, tiny_model):
    guided = make_guided()
    keys = set(guided.state_dict())
    base = set(tiny_model.state_dict())
    assert base <= keys
    assert all(k.startswith("guidance.") for k in keys - base)


def test_streaming_keeps_the_pose_reference(make_guided):
    guided = make_guided(fusion="conv")
    views = views_with_priors(3)
    ref = _run(guided, views, mode="recurrent")
    state = None
    with torch.no_grad():
        for i, v in enumerate(views):
            out, state = guided.step(v, state)
            for k in out:
                assert torch.equal(out[k], ref[i][k])
    assert torch.equal(state.context["pose/reference_c2w"], views[0]["priors"]["pose"]["camera_pose"])
    assert state.context["guidance/sequence_index"].tolist() == [3]


def test_reset_starts_a_new_pose_reference(make_guided):
    guided = make_guided(fusion="conv")
    views = views_with_priors(3)
    views[0]["reset"] = torch.tensor([True])  # view 1 starts a new sequence
    with torch.no_grad():
        _, states = guided.forward_sequence(views, return_state=True)
    assert states[1].context["guidance/sequence_index"].tolist() == [0]
    assert torch.equal(states[2].context["pose/reference_c2w"], views[1]["priors"]["pose"]["camera_pose"])


def test_one_zero_conv_serves_every_tap(make_guided):
    guided = make_guided(zero_conv="shared")
    assert len(guided.guidance.zero_convs) == 1
    calls = []
    guided.guidance.zero_convs[0].register_forward_hook(lambda *a: calls.append(1))
    _run(guided, views_with_priors(2))
    assert len(calls) == 2 * len(guided.guidance_config.taps)  # views x taps


def test_stem_pre_conv_runs_at_full_resolution(make_guided):
    from gcut3r.flops import frame_flops

    plain, pre = make_guided(), make_guided(stem_pre_conv=8)
    depth = pre.guidance.modalities["depth"]
    assert (depth.pre_conv[0].in_channels, depth.pre_conv[0].out_channels, depth.pre_conv[0].kernel_size) == (
        2,
        8,
        (3, 3),
    )
    assert depth.stem.in_channels == 8 and plain.guidance.modalities["depth"].pre_conv is None
    assert "guidance.modalities.depth.pre_conv.0.weight" in pre.state_dict()
    extra = frame_flops(pre, H, W, priors=("depth",))["guidance/depth"]
    base = frame_flops(plain, H, W, priors=("depth",))["guidance/depth"]
    stem_diff = 2 * (8 - 2) * depth.stem.out_channels * 16 * 16 * (H // 16) * (W // 16)
    assert extra - base == 2 * 2 * 8 * 9 * H * W + stem_diff  # the 3x3 conv at H x W, a wider stem
