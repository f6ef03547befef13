"""Validation point-map metrics: normalised L2 (the training-time metric) and L2m in the ground
truth's units (the paper's Table 3 values look metric), on oracle predictions."""

from __future__ import annotations

import pytest
import torch
from prior_views import training_batch

from gcut3r.backbone.pose_encoding import c2w_to_pose_encoding
from gcut3r.train.dataset_metrics import DatasetMetrics
from gcut3r.train.metrics import sequence_metrics


def _oracle(views, offset=(0.0, 0.0, 0.0), scale=1.0):
    """Predictions = GT in the first camera's frame, times ``scale``, plus ``offset`` metres."""
    in_cam0 = torch.linalg.inv(views[0]["camera_pose"].float())
    out = []
    for v in views:
        pts = torch.einsum("bij,bhwj->bhwi", in_cam0[:, :3, :3], v["pts3d"].float()) + in_cam0[:, None, None, :3, 3]
        rel = in_cam0 @ v["camera_pose"].float()
        out.append(
            {
                "pts3d_in_other_view": pts * scale + torch.tensor(offset),
                "conf": torch.ones(pts.shape[:3]),
                "camera_pose": c2w_to_pose_encoding(rel),
            }
        )
    return out


def test_l2_metric_units_on_oracles():
    views = training_batch(batch=2, views=3)
    views = [{**v, "is_metric": torch.tensor([True, False])} for v in views]
    exact = sequence_metrics(views, _oracle(views))
    for key in ("L2", "L2m", "L2/1", "L2m/3"):
        assert exact[key].abs().max() < 1e-5, key
    shifted = sequence_metrics(views, _oracle(views, offset=(0.5, 0.0, 0.0)))
    # metric sample 0: every valid pixel is 0.5 m off -> L2m = 0.5 exactly, L2 = 0.5 / its scale
    for i in (1, 2, 3):
        assert float(shifted[f"L2m/{i}"][0]) == pytest.approx(0.5, abs=1e-5)
    fg = float(shifted["L2m"][0] / shifted["L2"][0])
    assert fg > 1.0 and float(shifted["L2"][0]) == pytest.approx(0.5 / fg, rel=1e-5)
    doubled = sequence_metrics(views, _oracle(views, scale=2.0))
    assert float(doubled["L2m"][1]) < 1e-5  # non-metric sample: the scale is free
    assert float(doubled["L2m"][0]) > 0.1  # metric sample: twice as far is an error


def test_per_dataset_means():
    acc = DatasetMetrics()
    acc.add(["waymo", "scannetpp"], "none", {"L2/1": torch.tensor([1.0, 3.0]), "conf_err": torch.tensor([9.0, 9.0])})
    acc.add(["waymo"], "none", {"L2/1": torch.tensor([2.0])})
    assert acc.reduce(torch.device("cpu")) == {"scannetpp/none/L2/1": 3.0, "waymo/none/L2/1": 1.5}
    acc.clear()
    assert acc.reduce(torch.device("cpu")) == {}
