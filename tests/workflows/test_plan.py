"""``gcut3r plan``: the live-memory measurement, the linear extension from two small steps, the
static memory by parameter counts, and the verdicts and knobs end to end on the demo recipe."""

from __future__ import annotations

import json

import pytest
import torch

from gcut3r.errors import ConfigError
from gcut3r.train.live_memory import LiveTensorMemory
from workflows.cli import main
from workflows.plan.planner import (
    DEVICES_MIB,
    RESERVE,
    Setup,
    build_module,
    device_bytes,
    fit_activations,
    measure_step,
    synthetic_batch,
    usable_bytes,
)

MB = 1000 * 1000 * 4  # bytes of a 1000 x 1000 float32 tensor


def test_live_memory_counts_what_autograd_keeps_and_the_gradients():
    a = torch.randn(1000, 1000, requires_grad=True)
    with LiveTensorMemory() as live:
        b = a.exp()  # kept for backward
        c = (b * 2).sum()  # b * 2 is a temporary
        del b
        assert live.current == MB + 4 and live.peak == 2 * MB + 4  # + the 4-byte sum, still alive
        c.backward()  # a.grad: one more tensor; the saved b is released with the graph
        del c
    assert live.current == MB and live.peak >= 3 * MB
    # views of memory that existed before (a weight's transpose, a reshape) are no allocation
    w, x = torch.randn(1000, 1000), torch.ones(1000)
    with LiveTensorMemory() as live:
        wt = w.t()
        flat = w.view(-1)
        y = x @ wt  # the only allocation: 1000 floats
    assert live.peak == 4000 and flat.numel() == 10**6 and y.shape == (1000,)


def test_devices_and_budget():
    assert device_bytes("h100-80gb") == DEVICES_MIB["h100-80gb"] * 2**20
    assert device_bytes("85899345920") == 85899345920
    assert usable_bytes(10 * 2**30) == int((10 * 2**30 - RESERVE) * 0.9)
    with pytest.raises(ConfigError, match="--device 'tpu'"):
        device_bytes("tpu")


def test_two_small_steps_predict_a_larger_one():
    """The fit from B = 1 with 2 and 4 views predicts B = 2 with 5 views within 15 % of a
    direct measurement (tiny G-CUT3R with every prior, 96 x 128)."""
    setup = Setup(
        preset="cut3r_tiny_dpt",
        guidance={"modalities": ["intrinsics", "pose", "depth"], "num_heads": 2, "encoder_depth": 2, "taps": [0, 1]},
        freeze="encoder",
        checkpointing=False,
        views=5,
        batch=2,
        size=(96, 128),
        precision="32-true",
        world_size=1,
    )
    module = build_module(setup)
    fit = fit_activations(module, setup)
    assert fit.per_view > 0 and fit.per_sample > 0
    direct = measure_step(module, synthetic_batch(module, 2, 5, setup.size), setup.precision)
    assert abs(fit.bytes(2, 5) - direct) <= 0.15 * direct, (fit.bytes(2, 5), direct)


def test_plan_on_the_demo_recipe(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", "--config", "recipes/demo.yaml", "--device", "h100-80gb", "--quick", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "FITS" in text and "cut3r_tiny_dpt  4 x 4 views at 64x96" in text
    plan = json.loads(out.read_text())
    module = build_module(Setup(**{**plan["setup"], "size": tuple(plan["setup"]["size"])}))
    params = sum(p.numel() for p in module.model.parameters())
    trainable = sum(p.numel() for p in module.model.parameters() if p.requires_grad)
    assert plan["static"] == {
        "parameters": 4 * params,
        "gradients": 4 * trainable,
        "adamw_state": 8 * trainable,
        "ddp_buckets": 0,
    }
    assert plan["total"] == sum(plan["static"].values()) + plan["activations"] and plan["fits"]
    # a card too small for the step: the verdict and the knobs that would get it under
    budget = RESERVE + int((sum(plan["static"].values()) + plan["activations"] // 3) / 0.9)
    args = ["plan", "--config", "recipes/demo.yaml", "--device", str(budget), "--json", str(out), "--overwrite"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "DOES NOT FIT" in text and "batch_size: 1" in text and "tbptt_chunk" in text
    small = json.loads(out.read_text())
    assert not small["fits"] and small["max_batch_at_views"] == 1
    # the world size adds DDP's buckets
    args = ["plan", "--config", "recipes/demo.yaml", "--world-size", "2", "--quick", "--json", str(out), "--overwrite"]
    assert main(args) == 0
    assert json.loads(out.read_text())["static"]["ddp_buckets"] == 4 * trainable


def test_plan_with_plugin_modalities(tmp_path):
    """A recipe overlay that guides with the example plugin packages (``tests/plugins``): the plan
    builds their encoders and measures a step with their priors, through the same code path."""
    overlay = tmp_path / "plugins.yaml"
    overlay.write_text("model:\n  init_args:\n    guidance:\n      modalities: [intrinsics, gravity, lidar]\n")
    base, plugged = tmp_path / "base.json", tmp_path / "plugged.json"
    only_k = tmp_path / "k.yaml"
    only_k.write_text("model:\n  init_args:\n    guidance:\n      modalities: [intrinsics]\n")
    assert main(["plan", "--config", "recipes/demo.yaml", "--config", str(only_k), "--quick", "--json", str(base)]) == 0
    args = ["plan", "--config", "recipes/demo.yaml", "--config", str(overlay), "--quick", "--json", str(plugged)]
    assert main(args) == 0
    a, b = json.loads(base.read_text()), json.loads(plugged.read_text())
    assert b["setup"]["guidance"]["modalities"] == ["intrinsics", "gravity", "lidar"]
    module = build_module(Setup(**{**b["setup"], "size": tuple(b["setup"]["size"])}))
    assert sorted(module.model.guidance.modalities) == ["gravity", "intrinsics", "lidar"]
    assert b["static"]["parameters"] > a["static"]["parameters"]  # two more prior encoders
    assert b["fit"]["measured"]["B1_V2"] > a["fit"]["measured"]["B1_V2"]  # and their activations


def test_plan_errors_are_one_line(capsys):
    assert main(["plan", "--config", "recipes/missing.yaml"]) == 2
    assert "no such recipe file" in capsys.readouterr().err
    assert main(["plan", "--config", "recipes/demo.yaml", "--size", "big"]) == 2
    assert "HxW" in capsys.readouterr().err
