"""Checkpoints: CUT3R -> G-CUT3R (fresh guidance), G-CUT3R round trip, G-CUT3R -> plain refused."""

from __future__ import annotations

import pytest
import torch
from prior_helpers import tiny_guidance, views_with_priors

import gcut3r
from gcut3r.checkpoint import CheckpointError, load_state_dict_checked
from gcut3r.guidance import GCUT3R


def _trained(make_guided) -> GCUT3R:
    guided = make_guided(fusion="zeroconv")
    with torch.no_grad():
        for p in guided.guidance.parameters():
            p.add_(0.01 * torch.randn_like(p))
    return guided


def test_round_trip_keeps_guidance(tmp_path, make_guided):
    guided = _trained(make_guided)
    gcut3r.save_model(guided, tmp_path / "g.pth")
    loaded = gcut3r.load_model(tmp_path / "g.pth")
    assert isinstance(loaded, GCUT3R) and loaded.guidance_config == guided.guidance_config
    views = views_with_priors(2)
    with torch.no_grad():
        a, b = guided.forward_sequence(views), loaded.forward_sequence(views)
    for x, y in zip(a, b, strict=True):
        for k in x:
            assert torch.equal(x[k], y[k])


def test_guided_checkpoint_into_plain_model_is_refused_or_dropped(tmp_path, make_guided, tiny_model):
    gcut3r.save_model(_trained(make_guided), tmp_path / "g.pth")
    with pytest.raises(CheckpointError, match=r"is a G-CUT3R checkpoint .*drop_guidance=True"):
        gcut3r.load_model(tmp_path / "g.pth", guidance=None)
    plain = gcut3r.load_model(tmp_path / "g.pth", guidance=None, drop_guidance=True)
    assert type(plain) is gcut3r.CUT3R
    for k, v in tiny_model.state_dict().items():
        assert torch.equal(plain.state_dict()[k], v)
    with pytest.raises(CheckpointError, match="guidance parameters"):
        load_state_dict_checked(tiny_model, torch.load(tmp_path / "g.pth", weights_only=True)["model"])


def test_official_layout_into_gcut3r_starts_guidance_at_zero(tiny_dir):
    guided = gcut3r.load_model(tiny_dir / "model_official_format.pth", guidance=tiny_guidance())
    assert isinstance(guided, GCUT3R)
    assert all(torch.count_nonzero(zc.weight) == 0 for zc in guided.guidance.zero_convs)
    assert all(torch.isfinite(p).all() for p in guided.guidance.parameters())
    assert guided.load_report == {"missing": [], "unexpected": [], "mismatched": []}


def test_guidance_config_mismatch_is_listed(tmp_path, make_guided):
    gcut3r.save_model(_trained(make_guided), tmp_path / "g.pth")
    with pytest.raises(CheckpointError, match=r"unexpected: guidance\.modalities\.intrinsics"):
        gcut3r.load_model(tmp_path / "g.pth", guidance=tiny_guidance(modalities=("depth",)))


def test_the_old_name_of_the_block_count_still_reads(tmp_path):
    """Checkpoints and recipes written before ``depth`` (ViT blocks) became ``encoder_depth``."""
    import warnings

    from gcut3r.guidance import GuidanceConfig

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a checkpoint is not the user's to fix: no warning
        cfg = GuidanceConfig.from_dict({"modalities": ["depth"], "depth": 2, "num_heads": 2, "taps": [0, 1, 2, 3]})
    assert cfg.encoder_depth == 2 and "depth" not in cfg.to_dict()
    model = gcut3r.GCUT3R(gcut3r.get_preset("cut3r_tiny_dpt"), cfg)
    gcut3r.save_model(model, tmp_path / "new.pth")
    payload = torch.load(tmp_path / "new.pth", weights_only=True)
    payload["guidance"]["depth"] = payload["guidance"].pop("encoder_depth")  # the old layout
    torch.save(payload, tmp_path / "old.pth")
    old = gcut3r.load_model(tmp_path / "old.pth")
    assert old.guidance_config == cfg and len(old.guidance.modalities["depth"].blocks) == 2
    with pytest.warns(DeprecationWarning, match="encoder_depth"):  # a recipe key: the user can rename it
        assert GuidanceConfig(("depth",), depth=3).encoder_depth == 3


def test_checkpoints_written_before_the_placement_fields_still_load(tmp_path, make_guided):
    """Guidance configs stored before ``streams``, ``encoder_fusion`` and ``tap_levels`` existed
    load as the paper placement, with the same tensors and outputs."""
    guided = _trained(make_guided)
    gcut3r.save_model(guided, tmp_path / "new.pth")
    payload = torch.load(tmp_path / "new.pth", weights_only=True)
    for key in ("streams", "encoder_fusion", "tap_levels"):
        payload["guidance"].pop(key)
    torch.save(payload, tmp_path / "old.pth")
    old = gcut3r.load_model(tmp_path / "old.pth")
    assert old.guidance_config == guided.guidance_config and old.load_report["missing"] == []
    views = views_with_priors(2)
    with torch.no_grad():
        a, b = guided.forward_sequence(views), old.forward_sequence(views)
    assert all(torch.equal(x[k], y[k]) for x, y in zip(a, b, strict=True) for k in x)


def test_placement_round_trip(tmp_path, make_guided):
    guided = make_guided(streams=("image", "pose_token", "state"), encoder_fusion=True, tap_levels=(4, 4, 2, 2))
    with torch.no_grad():
        for p in guided.guidance.parameters():
            p.add_(0.01 * torch.randn_like(p))
    gcut3r.save_model(guided, tmp_path / "g.pth")
    loaded = gcut3r.load_model(tmp_path / "g.pth")
    assert loaded.guidance_config == guided.guidance_config
    views = views_with_priors(2)
    with torch.no_grad():
        a, b = guided.forward_sequence(views), loaded.forward_sequence(views)
    assert all(torch.equal(x[k], y[k]) for x, y in zip(a, b, strict=True) for k in x)
