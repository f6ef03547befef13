"""The criterion reproduces the official training loss and gradients of the tiny fixture."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import gcut3r
from gcut3r.train.freeze import apply_freeze
from gcut3r.train.loss import CUT3RLoss, LossConfig

OFFICIAL = {
    "Regr3DPoseBatchList_self_pts3d/": "self_pts3d/",
    "Regr3DPoseBatchList_pts3d/": "pts3d/",
    "ConfLoss(Regr3DPoseBatchList(L21Loss()))_conf_loss_self/": "conf_self/",
    "ConfLoss(Regr3DPoseBatchList(L21Loss()))_conf_loss/": "conf/",
    "RGBLoss_rgb/": "rgb/",
}


@pytest.fixture(scope="module")
def run(tiny_dir, load_case):
    case = load_case("train_loss")
    views = case.views()
    model = gcut3r.load_model(tiny_dir / "model.pth").train()
    apply_freeze(model, "encoder")  # the fixture's official model had freeze='encoder'
    preds = model.forward_sequence(views)
    loss, details = CUT3RLoss()(views, preds)
    loss.backward()
    return model, case, loss, details


def test_total_and_every_term(run, tiny_dir):
    _, _, loss, details = run
    ref = json.loads((tiny_dir / "train_loss.json").read_text())
    assert loss.item() == pytest.approx(ref["total_loss"], rel=1e-5)
    assert details["total"] == pytest.approx(ref["total_loss"], rel=1e-5)
    checked = 0
    for key, value in ref["details"].items():
        ours = (
            details["pose"]
            if key == "pose_loss"
            else next(details[b + key[len(a) :]] for a, b in OFFICIAL.items() if key.startswith(a))
        )
        assert ours == pytest.approx(value, rel=1e-5), key
        checked += 1
    assert checked == 16


def test_gradients(run, tiny_dir):
    model, case, _, _ = run
    params = dict(model.named_parameters())
    grads = [k for k in case.data.files if k.startswith("grad/")]
    assert len(grads) == 7
    for key in grads:
        ours, ref = params[key[5:]].grad, torch.from_numpy(case.ref(key))
        rel = float((ours - ref).norm() / ref.norm())
        assert rel <= 1e-4, (key, rel)
    ref = json.loads((tiny_dir / "train_loss.json").read_text())
    with_grad = [p for p in model.parameters() if p.grad is not None]
    assert len(with_grad) == ref["params_with_grad"]
    norm = torch.sqrt(sum((p.grad**2).sum() for p in with_grad))
    assert float(norm) == pytest.approx(ref["grad_global_l2_norm"], rel=1e-5)


def test_special_sample_kinds_and_masks(load_case):
    """depth_only and single-view non-metric samples take their own losses; all stay finite."""
    case = load_case("train_loss")
    views = case.views()
    preds = [
        {k: v.detach().requires_grad_() if v.is_floating_point() else v for k, v in p.items()}
        for p in _fixture_preds(case)
    ]
    base, _ = CUT3RLoss()(views, preds)
    for flag in ("depth_only", "single_view"):
        changed = [
            dict(v, **{flag: torch.tensor([False, True]), "is_metric": torch.tensor([True, False])}) for v in views
        ]
        loss, _ = CUT3RLoss()(changed, preds)
        assert torch.isfinite(loss) and abs(loss.item() - base.item()) > 1e-4, flag
    no_sky, _ = CUT3RLoss(LossConfig(sky_loss_value=0))(views, preds)
    assert no_sky.item() != base.item()
    with pytest.raises(ValueError, match="camera_only"):
        CUT3RLoss()([dict(v, camera_only=torch.tensor([True, False])) for v in views], preds)


def _fixture_preds(case):
    keys = ["pts3d_in_self_view", "conf_self", "rgb", "camera_pose", "pts3d_in_other_view", "conf"]
    return [
        {k: torch.from_numpy(np.ascontiguousarray(case.ref(f"train_forward/v{i}/{k}"))) for k in keys} for i in range(3)
    ]


def test_loss_on_recorded_predictions_matches(load_case, tiny_dir):
    """Computed from the official predictions themselves (no model in the loop)."""
    case = load_case("train_loss")
    loss, _ = CUT3RLoss()(case.views(), _fixture_preds(case))
    ref = json.loads((tiny_dir / "train_loss.json").read_text())
    assert loss.item() == pytest.approx(ref["total_loss"], rel=1e-5)


def test_pose_weight_scales_the_pose_term_only(load_case):
    """``pose_weight`` w adds (w - 1) x the logged pose term to the official total (w = 1)."""
    case = load_case("train_loss")
    views, preds = case.views(), _fixture_preds(case)
    base, details = CUT3RLoss()(views, preds)
    heavy, heavy_details = CUT3RLoss(LossConfig(pose_weight=10.0))(views, preds)
    assert details["pose"] > 0 and heavy_details["pose"] == details["pose"]
    assert heavy.item() == pytest.approx(base.item() + 9.0 * details["pose"], rel=1e-6)
