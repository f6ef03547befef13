"""Our video-depth metrics against the official CUT3R ``depth_evaluation`` on seeded inputs.

The expected numbers (``tests/fixtures/official_depth_eval/expected.json``) were produced by the
official function; the inputs are regenerated here from the seeded recipe of the fixture's
README. Every (seed, dataset, alignment) case must match: Abs Rel, Sq Rel, RMSE, log RMSE,
delta < 1.25^k, the valid-pixel count and the applied scale / shift.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from gcut3r.eval.metrics.depth import ALIGNMENTS, sequence_depth_metrics

FIXTURE = json.loads(
    (Path(__file__).parents[1] / "fixtures" / "official_depth_eval" / "expected.json").read_text(encoding="utf-8")
)
METRICS = ("abs_rel", "sq_rel", "rmse", "log_rmse", "delta_1.25", "delta_1.25^2", "delta_1.25^3")
# measured: bit-identical on the reference CPU; the margins cover a different float32 summation
# order (README of the fixture): ~8 float32 roundings relative, 2 float32 ulps of ~10 m absolute
REL, SHIFT_ABS = 1e-6, 2e-6


def seeded_case(seed: int, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(GT (F, H, W) float64 with a tenth of the pixels 0, prediction (F, H, W) float64)."""
    rng = np.random.default_rng(seed)
    gt = rng.uniform(1.0, 10.0, shape)
    noise = rng.normal(0.0, 1.0, shape)
    pred = 1.7 * gt + noise * (0.05 * gt)
    invalid = rng.choice(gt.size, size=gt.size // 10, replace=False)
    gt.reshape(-1)[invalid] = 0.0
    return gt, pred


def recovered_map(pred: np.ndarray, gt: np.ndarray, m: dict[str, float], mode: str) -> tuple[float, float]:
    """(s, t) read back from the full-size aligned prediction, as the fixture's numbers were: the
    alignment applied like the official code (scale: the 0-dim tensor in the promoted dtype; shift:
    Python floats), then solved from flat pixels 0 and 1 in float64."""
    P = torch.from_numpy(pred)
    if mode == "scale":
        full = P * torch.tensor(m["scale"], dtype=torch.promote_types(P.dtype, torch.from_numpy(gt).dtype))
    else:
        full = P * m["scale"] + m["shift"]
    pf, po = full.double().reshape(-1).numpy(), P.double().reshape(-1).numpy()
    s = (pf[0] - pf[1]) / (po[0] - po[1])
    return float(s), float(pf[0] - s * po[0])


def test_the_recipe_gives_the_official_input_statistics():
    gt, pred = seeded_case(0, tuple(FIXTURE["shape"]))
    assert (gt == 0).sum() == 614 and gt.dtype == np.float64
    ratio = pred[gt > 0] / gt[gt > 0]  # 1.7 + 0.05 N(0, 1)
    assert abs(ratio.mean() - 1.7) < 5e-3 and 0.045 < ratio.std() < 0.055
    assert FIXTURE["cases"]["seed0/kitti/metric"]["valid_pixels"] == gt.size - 614


@pytest.mark.parametrize("mode", ALIGNMENTS)
@pytest.mark.parametrize("dataset", ["sintel", "bonn", "kitti"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sequence_metrics_equal_the_official_function(seed, dataset, mode):
    cfg = FIXTURE["datasets"][dataset]
    expected = FIXTURE["cases"][f"seed{seed}/{dataset}/{mode}"]
    gt, pred = seeded_case(seed, tuple(FIXTURE["shape"]))
    gt = gt.astype(cfg["gt_dtype"])
    pred = pred.astype(FIXTURE["pred_dtype"])
    m = sequence_depth_metrics(
        list(pred), list(gt), mode, max_depth=cfg["max_depth"], post_clip=cfg["post_clip"], device="cpu"
    )
    assert m["valid_pixels"] == expected["valid_pixels"]
    for k in METRICS:
        assert m[k] == pytest.approx(expected[k], rel=REL, abs=1e-12), k
    s, t = recovered_map(pred, gt, m, mode)
    assert s == pytest.approx(expected["scale_recovered"], rel=REL)
    assert t == pytest.approx(expected["shift_recovered"], abs=SHIFT_ABS)
    if mode == "metric":
        assert (m["scale"], m["shift"]) == (1.0, 0.0)
