"""The shipped tiny CUT3R base of the demo: a small plain-CUT3R checkpoint that loads safely, whose
recorded held-out evaluation reproduces from the weights, and whose training log is shipped."""

from __future__ import annotations

import csv
import json

import pytest
import torch

import gcut3r
from gcut3r.backbone.model import CUT3R
from gcut3r.guidance.model import GCUT3R
from workflows.demo.base import BASE_CHECKPOINT, BASE_RECORD, base_record, held_out_loader


def test_the_base_is_a_small_plain_cut3r():
    assert BASE_CHECKPOINT.stat().st_size < 4 * 2**20
    model = gcut3r.load_model(BASE_CHECKPOINT)
    assert isinstance(model, CUT3R) and not isinstance(model, GCUT3R)
    assert sum(p.numel() for p in model.parameters()) == 636_322  # cut3r_tiny_dpt


def test_the_recorded_evaluation_reproduces(tmp_path):
    record = json.loads(BASE_RECORD.read_text())
    torch.set_num_threads(1)
    model = gcut3r.load_model(BASE_CHECKPOINT).eval()
    again = base_record(model, held_out_loader(tmp_path / "test"))
    stored = record["evaluation"]
    assert again["sequences"] == stored["sequences"] == 32
    # float32 kernels differ between CPUs in the last bits; 1e-4 relative is far below any effect reported
    for key in ("L2_mean", "L2_scale_free", "ATE_m"):
        assert again[key] == pytest.approx(stored[key], rel=1e-4), key
    # per view 1e-3: with the same code and packages, view 1's L2 was 0.481335 on the machine that wrote the
    # record and 0.481521 on another 2-vCPU machine (3.9e-4 apart; not reproduced by switching torch's,
    # MKL's, oneDNN's, OpenCV's or NumPy's instruction sets on the latter), while the means stay within 1e-4
    assert again["L2_per_view"] == pytest.approx(stored["L2_per_view"], rel=1e-3)
    assert again["extent_ratio"] == pytest.approx(stored["extent_ratio"], rel=1e-3)


def test_the_training_log_and_settings_are_shipped():
    record = json.loads(BASE_RECORD.read_text())
    training = record["training"]
    assert training["recipe"] == ["recipes/demo.yaml", "recipes/demo_base.yaml"]
    log = BASE_CHECKPOINT.with_name("cut3r_tiny_base.metrics.csv")
    rows = list(csv.DictReader(log.open()))
    steps = [int(r["step"]) for r in rows if r.get("val/L2")]
    assert steps and max(steps) + 1 == training["steps"]
    last = next(r for r in reversed(rows) if r.get("val/L2"))
    assert float(last["val/L2"]) == pytest.approx(training["final_val_L2"], rel=1e-6)
