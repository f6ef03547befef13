"""The architecture-derived FLOP counts equal a counted forward pass; `gcut3r info` prints them."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent / "guidance"))
from prior_helpers import H, W, intrinsics, tiny_guidance, translation

import gcut3r
from gcut3r.flops import FlopCounter, frame_flops, parameter_counts
from gcut3r.guidance import GCUT3R
from gcut3r.synthetic_views import synthetic_views


def _counted(model, n_views: int, priors) -> int:
    views = synthetic_views(n_views, H, W)
    for i, v in enumerate(views):
        v["priors"] = {}
        if "intrinsics" in priors:
            v["priors"]["intrinsics"] = {"camera_intrinsics": intrinsics()}
        if "pose" in priors:
            v["priors"]["pose"] = {"camera_pose": translation(1, 0.1 * i)}
        if "depth" in priors:
            v["priors"]["depth"] = {"depthmap": torch.ones(1, H, W)}
    with torch.no_grad(), FlopCounter() as fc:
        model.forward_sequence(views, mode="recurrent", return_state=True)
    return fc.total


def _steady_frame(model, priors=()) -> int:
    """Second view of a sequence = counted(2 views) - counted(1 view)."""
    return _counted(model, 2, priors) - _counted(model, 1, priors)


@pytest.mark.parametrize("preset", ["cut3r_tiny_dpt", "cut3r_tiny_linear"])
def test_backbone_flops_equal_a_counted_pass(preset):
    model = gcut3r.create_model(preset).eval()
    assert sum(frame_flops(model, H, W).values()) == _steady_frame(model)


@pytest.mark.parametrize(
    "kw",
    [
        dict(),
        dict(shared_encoder=True),
        dict(fusion="pow3r"),
        dict(taps=(1, 3)),
        dict(zero_conv="shared"),
        dict(stem_pre_conv=8),
        dict(streams=("image", "pose_token")),
        dict(streams=("image", "state")),
        dict(streams=("pose_token", "state"), zero_conv="shared"),
        dict(encoder_fusion=True),
        dict(encoder_fusion=True, taps=()),
        dict(tap_levels=(4, 4, 4, 4)),
        dict(taps=(1, 3), tap_levels=(2, 2)),
        dict(
            shared_encoder=True, streams=("image", "pose_token", "state"), encoder_fusion=True, tap_levels=(1, 1, 2, 2)
        ),
        dict(streams=("image", "state"), encoder_fusion=True, modality_args={"depth": {"taps": (0,)}}),
        dict(shared_encoder=True, encoder_fusion=True, modality_args={"depth": {"taps": (0,)}}),
    ],
    ids=[
        "zeroconv",
        "shared",
        "pow3r",
        "taps",
        "one-zeroconv",
        "pre-conv",
        "streams-pose-token",
        "streams-state",
        "streams-pooled-one-zeroconv",
        "encoder-fusion",
        "encoder-fusion-only",
        "tap-levels-last",
        "tap-levels-low",
        "shared-encoder-all",
        "restricted-modality",
        "shared-encoder-restricted-modality",
    ],
)
@pytest.mark.parametrize("priors", [("depth",), ("intrinsics", "pose", "depth")], ids=["depth", "all"])
def test_guidance_flops_equal_a_counted_pass(kw, priors):
    model = GCUT3R(gcut3r.get_preset("cut3r_tiny_dpt"), tiny_guidance(**kw)).eval()
    assert sum(frame_flops(model, H, W, priors).values()) == _steady_frame(model, priors)


def test_parameter_counts_add_up():
    model = GCUT3R(gcut3r.get_preset("cut3r_tiny_linear"), tiny_guidance())
    counts = parameter_counts(model)
    assert sum(counts.values()) == sum(p.numel() for p in model.parameters())
    assert counts["guidance/depth"] > 0 and counts["guidance/fusion"] == 4 * (16 * 16 + 16)


@pytest.mark.parametrize(
    "kw, extra",
    [
        (dict(streams=("image", "pose_token", "state")), 2 * 4 * (16 * 16 + 16)),  # 2 pooled streams x 4 taps
        (dict(streams=("image", "state"), zero_conv="shared"), 16 * 16 + 16),  # one state conv for every tap
        (dict(encoder_fusion=True), 16 * 64 + 64),  # C -> E
        (dict(tap_levels=(4, 4, 4, 4)), 0),
    ],
    ids=["streams", "state-shared", "encoder-fusion", "tap-levels"],
)
def test_placement_parameters(kw, extra):
    same_convs = {k: v for k, v in kw.items() if k == "zero_conv"}
    base = parameter_counts(GCUT3R(gcut3r.get_preset("cut3r_tiny_linear"), tiny_guidance(**same_convs)))
    model = GCUT3R(gcut3r.get_preset("cut3r_tiny_linear"), tiny_guidance(**kw))
    counts = parameter_counts(model)
    assert sum(counts.values()) == sum(p.numel() for p in model.parameters())
    assert counts["guidance/fusion"] - base["guidance/fusion"] == extra
    assert {k: v for k, v in counts.items() if k != "guidance/fusion"} == {
        k: v for k, v in base.items() if k != "guidance/fusion"
    }


def test_info_cli_on_the_released_preset(capsys):
    from workflows.cli import main

    priors = "intrinsics,pose,depth"
    assert main(["info", "--preset", "cut3r_512_dpt", "--size", "384x512", "--priors", priors]) == 0
    out = capsys.readouterr().out
    assert "guidance/depth" in out and "vs CUT3R: +" in out
    assert "pose [P] from gcut3r, needs the first view" in out and "pose.rot_deg" in out
    total = next(line for line in out.splitlines() if line.strip().startswith("total"))
    assert 880 < float(total.split()[1]) < 890  # million parameters, CUT3R 793.3 + guidance
