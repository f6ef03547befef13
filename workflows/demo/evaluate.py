"""Held-out evaluation of one model under every prior combination (the paper's Table 3, in miniature).

Letter legend: B batch, V views (4 in the table), H x W pixels. Every sequence is evaluated once per
combination with the *exact* ground-truth priors of that combination, so the rows differ only in
which priors the model sees.

Metrics per sequence (then averaged over sequences):

* ``L2/i`` (i = 1..V): :func:`gcut3r.train.metrics.sequence_metrics` — per-pixel distance between
  predicted and GT points in the first camera's frame, both normalised by their mean distance to
  the origin; metric datasets (the synthetic scenes are) divide the prediction by the GT's factor,
  so a wrong metric scale counts.
* ``L2 scale-free``: the same, but the prediction is divided by its own factor also on metric
  scenes, so a wrong global scale does not count (what is left is shape and relative pose).
* ``ATE``: RMSE (metres) of the camera centres after a Sim(3) Umeyama alignment of the predicted
  camera-to-first-camera poses to the GT ones — the protocol of ``gcut3r eval relpose``
  (:func:`gcut3r.eval.metrics.pose.trajectory_errors`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from gcut3r.backbone.pose_encoding import pose_encoding_to_c2w
from gcut3r.errors import InputError
from gcut3r.eval.metrics.pose import trajectory_errors
from gcut3r.geometry.rigid import relative_pose
from gcut3r.guidance.combinations import normalise, short_label
from gcut3r.guidance.modality import Modality
from gcut3r.guidance.priors import exact_priors
from gcut3r.train.batch import ViewBatch, unpack
from gcut3r.train.metrics import sequence_metrics


@dataclass
class ComboResult:
    """Mean metrics of one prior combination over the held-out sequences.

    Attributes:
        key: Combination key (``"none"``, ``"intrinsics+pose"``, ...).
        l2: Mean L2 per view index, length V (normalised units, see the module docstring).
        ate: Mean ATE in metres (Sim(3)-aligned).
        rot_err_deg: Mean relative-rotation error over views 2..V (degrees).
        sequences: How many sequences were averaged.
        l2_scale_free: Mean L2 over all views with the prediction's own scale normalisation.
        per_sequence_l2: Mean L2 of each sequence (over its views).
        model: Which model the row is of ("": the trained one; e.g. "base CUT3R" for the
            checkpoint it was initialised from).
    """

    key: str
    l2: list[float]
    ate: float
    rot_err_deg: float
    sequences: int
    l2_scale_free: float = float("nan")
    per_sequence_l2: list[float] = field(default_factory=list)
    model: str = ""

    @property
    def label(self) -> str:
        return f"{self.model}: {short_label(self.key)}" if self.model else short_label(self.key)

    @property
    def mean_l2(self) -> float:
        return float(np.mean(self.l2))


def predicted_c2w(preds: Sequence[dict[str, torch.Tensor]]) -> torch.Tensor:
    """(B, V, 4, 4) predicted camera-to-first-camera poses from the pose-head encodings."""
    return torch.stack([pose_encoding_to_c2w(p["camera_pose"].float()) for p in preds], dim=1)


def gt_c2w_in_first(views: Sequence[dict[str, Any]]) -> torch.Tensor:
    """(B, V, 4, 4) ground-truth camera-to-first-camera poses (metres)."""
    first = views[0]["camera_pose"].float()
    return torch.stack([relative_pose(v["camera_pose"].float(), first) for v in views], dim=1)


def sequence_ate(pred: torch.Tensor, gt: torch.Tensor) -> list[float]:
    """ATE (metres, Sim(3)) of each sequence: pred, gt (B, V, 4, 4) -> B floats."""
    return [
        trajectory_errors(p.double().numpy(), g.double().numpy(), with_scale=True)["ate"]
        for p, g in zip(pred.cpu(), gt.cpu(), strict=True)
    ]


@torch.no_grad()
def evaluate_combinations(
    model: torch.nn.Module,
    batches: Iterable[ViewBatch | list[dict[str, Any]]],
    combos: Sequence[str],
    progress: Callable[[Iterable], Iterable] | None = None,
    on_prediction: Callable[[int, str, list[dict[str, Any]], list[dict[str, torch.Tensor]]], None] | None = None,
    modalities: Mapping[str, Modality] | None = None,
) -> list[ComboResult]:
    """Run ``model.forward_sequence`` on every batch once per combination, with each modality's
    exact ground-truth prior (:func:`gcut3r.guidance.priors.exact_priors`).

    Args:
        model: A (G-)CUT3R model in eval mode.
        batches: Batches of V batched views (``datamodules/views.py`` keys), e.g. a test loader.
        combos: Combination keys or letters (``["none", "K", ..., "KPD"]``).
        progress: Optional wrapper of the batch iterable (e.g. ``tqdm``).
        on_prediction: Called with (batch index, combination key, prior views, outputs), e.g. to
            export one scene.
        modalities: The modalities that make the priors (default: the model's).

    Returns:
        One :class:`ComboResult` per combination, in the order given.
    """
    if modalities is None:
        guidance = getattr(model, "guidance", None)
        modalities = dict(guidance.modalities) if guidance is not None else {}
    names = list(modalities)
    keys = [normalise(c, names) for c in combos]
    sums: dict[str, dict[str, list[float]]] = {k: {"free": [], "ate": [], "rot": []} for k in keys}
    per_view: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    iterable = progress(batches) if progress is not None else batches
    for index, loaded in enumerate(iterable):
        batch, _ = unpack(loaded)
        gt = gt_c2w_in_first(batch)
        for key in keys:
            views = exact_priors(batch, key, modalities)
            preds = model.forward_sequence(views)
            metrics = sequence_metrics(views, preds)
            free = sequence_metrics([{**x, "is_metric": torch.zeros_like(x["is_metric"])} for x in views], preds)
            sums[key]["free"] += free["L2"].cpu().tolist()
            v = len(views)
            per_view[key].append(torch.stack([metrics[f"L2/{i + 1}"] for i in range(v)], dim=1).cpu().numpy())
            sums[key]["ate"] += sequence_ate(predicted_c2w(preds), gt)
            if "rot_err_deg" in metrics:
                sums[key]["rot"] += metrics["rot_err_deg"].cpu().tolist()
            if on_prediction is not None:
                on_prediction(index, key, views, preds)
    results = []
    for key in keys:
        if not per_view[key]:
            raise InputError("evaluate_combinations got no batches: is the held-out split empty?")
        table = np.concatenate(per_view[key])  # (sequences, V)
        results.append(
            ComboResult(
                key=key,
                l2=[float(x) for x in table.mean(0)],
                ate=float(np.mean(sums[key]["ate"])),
                rot_err_deg=float(np.mean(sums[key]["rot"])) if sums[key]["rot"] else float("nan"),
                sequences=len(table),
                l2_scale_free=float(np.mean(sums[key]["free"])),
                per_sequence_l2=[float(x) for x in table.mean(1)],
            )
        )
    return results
