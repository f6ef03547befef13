"""Validation metrics on point maps and poses (pure functions on batched views and outputs).

Letter legend: B batch, V views, H x W pixels. Frames: the first view's camera (OpenCV).

* ``L2/i`` — the metric of the paper's Table 3 (``tab:ablation_pow3r``): mean Euclidean distance
  between predicted and GT points of the same pixel, in the first camera's frame, for view i
  (1-based). Both are divided by their mean distance to the origin over the valid pixels of all
  views (the loss's '?avg_dis' without confidence weights); metric samples divide the prediction
  by the GT's factor, so metric errors count.
* ``L2m/i`` — the same distance in the ground truth's units (metres for metric datasets): ``L2/i``
  times the GT's factor, i.e. the raw prediction against the raw GT for metric samples. The
  paper does not state the units of its Table 3; its Waymo values (1-2) suggest metres.
* ``conf_err`` — the same distances weighted by the predicted confidence ``conf``.
* ``trans_err`` — |t - t'| of the camera centres relative to view 0, in the same normalised units,
  and ``rot_err_deg`` — geodesic angle between predicted and GT relative rotations, over views 1..V-1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import torch
from torch import Tensor

from gcut3r.backbone.pose_encoding import pose_encoding_to_c2w


def _factor(maps: Sequence[Tensor], valid: Sequence[Tensor]) -> Tensor:
    num = sum((m.norm(dim=-1) * v).flatten(1).sum(1) for m, v in zip(maps, valid, strict=True))
    den = sum(v.flatten(1).sum(1) for v in valid)
    return (num / den.clamp(min=1)).clamp(min=1e-6)


@torch.no_grad()
def sequence_metrics(views: Sequence[Mapping[str, Tensor]], preds: Sequence[Mapping[str, Tensor]]) -> dict[str, Tensor]:
    """Per-sample metrics: {name: (B,)} for ``L2/1..V``, ``L2``, ``L2m/1..V``, ``L2m``, ``conf_err``,
    ``trans_err``, ``rot_err_deg``."""
    in_cam0 = torch.linalg.inv(views[0]["camera_pose"].float())
    gt = [
        torch.einsum("bij,bhwj->bhwi", in_cam0[:, :3, :3], v["pts3d"].float()) + in_cam0[:, None, None, :3, 3]
        for v in views
    ]
    valid = [v["valid_mask"].bool().float() for v in views]
    pr = [p["pts3d_in_other_view"].float() for p in preds]
    fg = _factor(gt, valid)
    fp = torch.where(views[0]["is_metric"].bool(), fg, _factor(pr, valid))
    out: dict[str, Tensor] = {}
    dist_sum, conf_sum, w_sum, n_sum = 0, 0, 0, 0
    for i, (g, p, v, pred) in enumerate(zip(gt, pr, valid, preds, strict=True)):
        d = (p / fp[:, None, None, None] - g / fg[:, None, None, None]).norm(dim=-1)
        n = v.flatten(1).sum(1)
        out[f"L2/{i + 1}"] = (d * v).flatten(1).sum(1) / n.clamp(min=1)
        out[f"L2m/{i + 1}"] = out[f"L2/{i + 1}"] * fg
        c = pred["conf"].float() * v
        dist_sum = dist_sum + (d * v).flatten(1).sum(1)
        n_sum = n_sum + n
        conf_sum = conf_sum + (d * c).flatten(1).sum(1)
        w_sum = w_sum + c.flatten(1).sum(1)
    out["L2"] = dist_sum / n_sum.clamp(min=1)
    out["L2m"] = out["L2"] * fg
    out["conf_err"] = conf_sum / w_sum.clamp(min=1e-6)
    if len(views) > 1:
        trans, rot = [], []
        for v, p in zip(views[1:], preds[1:], strict=True):
            gt_rel = in_cam0 @ v["camera_pose"].float()
            pr_rel = pose_encoding_to_c2w(p["camera_pose"].float())
            trans.append((pr_rel[:, :3, 3] / fp[:, None] - gt_rel[:, :3, 3] / fg[:, None]).norm(dim=-1))
            r = pr_rel[:, :3, :3].transpose(1, 2) @ gt_rel[:, :3, :3]
            cos = ((r.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)
            rot.append(torch.acos(cos) * 180 / math.pi)
        out["trans_err"] = torch.stack(trans).mean(0)
        out["rot_err_deg"] = torch.stack(rot).mean(0)
    return out
