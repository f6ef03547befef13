"""CUT3R's training criterion, reimplemented from its description (our own code).

Official name: ``ConfLoss(Regr3DPoseBatchList(L21, norm_mode='?avg_dis'), alpha=0.2) + RGBLoss(MSE)``;
the paper's L_point and L_pose are its parts. Letter legend: B batch, V views, H x W pixels.
Frames: OpenCV camera axes; ``camera_pose`` is camera-to-world; points in metres.

Per batch (all in float32, autocast off):

1. GT in camera frames: self points ``inv(c2w_v) X_v``, cross points ``inv(c2w_0) X_v``.
2. Scale ('?avg_dis'): per sample, z = sum(w |x|) / (sum(w) + 1e-8) over the valid pixels of the
   self and cross maps of all views, with w = clip(log(conf_pred), 1e-3) detached (the GT scale
   uses the predicted confidences). Metric samples divide predictions by the GT factor; others
   by the same formula on the predictions. Factors are clipped to >= 1e-3.
3. Poses: GT = encoding of ``inv(c2w_0) c2w_v``; translations divided by the factors; a sample's
   pose counts if both factors exceed 1e-3 and the *last* view has an image (official quirk).
4. Pixel losses on valid | sky pixels (sky = sky_mask & ~valid, constant loss 2): per sample,
   ``depth_only`` -> |z - z'| after per-view shift/scale normalisation; ``single_view`` and not
   metric -> scale-invariant point distance; else Euclidean distance.
5. Confidence: per view and map, mean of ``loss * c - alpha log c``; total = 2 x the mean of the
   2V terms + pose loss (mean |t - t'| + mean |q - q'| over the views of the counted samples).
6. RGB: mean squared error of the predicted colour per view, averaged over views, weight 1.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from gcut3r.backbone.pose_encoding import c2w_to_pose_encoding

View = Mapping[str, Tensor]


@dataclass
class LossConfig:
    """Hyper-parameters of the criterion (defaults: the official training criterion).

    Args:
        alpha: Weight of the ``-log c`` confidence regulariser (0.2).
        sky_loss_value: Constant pixel loss on sky pixels (2).
        metric_keeps_scale: '?avg_dis': metric samples keep metric scale for the prediction
            (True); False normalises every sample's prediction by its own factor ('avg_dis').
        rgb_weight: Weight of the RGB loss (1).
        pose_weight: Weight of the pose loss (1, the official criterion's; docs/demo.md measures
            what a larger weight does to a small model's pose).
        eps: Lower clip of scale factors and confidence weights (1e-3).
    """

    alpha: float = 0.2
    sky_loss_value: float = 2.0
    metric_keeps_scale: bool = True
    rgb_weight: float = 1.0
    pose_weight: float = 1.0
    eps: float = 1e-3


def _value(x: Tensor) -> float:
    return float(x.detach())


def _transform(T: Tensor, pts: Tensor) -> Tensor:
    """R p + t for T (B, 4, 4) and pts (B, H, W, 3)."""
    return torch.einsum("bij,bhwj->bhwi", T[:, :3, :3], pts) + T[:, None, None, :3, 3]


def _avg_dis(pts: Sequence[Tensor], valid: Sequence[Tensor], weight: Sequence[Tensor]) -> Tensor:
    """Weighted mean distance to the origin over the valid pixels of several maps: (B,)."""
    num = sum(((w * p.norm(dim=-1)) * v).flatten(1).sum(1) for p, v, w in zip(pts, valid, weight, strict=True))
    den = sum((w * v).flatten(1).sum(1) for v, w in zip(valid, weight, strict=True))
    return (num / (den + 1e-8)).clip(min=1e-8)


def _scale_shift_normalise(z: Tensor, mask: Tensor) -> Tensor:
    """(V, H, W) depths, shift = mean and scale = mean |centred| over each view's mask."""
    m = mask.to(z.dtype)
    count = m.flatten(1).sum(1)
    shift = (z * m).flatten(1).sum(1) / count
    scale = ((z - shift[:, None, None]).abs() * m).flatten(1).sum(1) / count
    return (z - shift[:, None, None]) / scale.clamp(min=1e-6)[:, None, None]


def _scale_invariant(pred: Tensor, gt: Tensor, mask: Tensor) -> Tensor:
    """(V, H, W, 3) point maps, each divided by its mean point norm over the mask: per-pixel distance."""
    m = mask.to(pred.dtype)
    count = m.flatten(1).sum(1).clamp(min=1e-6)
    fp = (pred.norm(dim=-1) * m).flatten(1).sum(1) / count
    fg = (gt.norm(dim=-1) * m).flatten(1).sum(1) / count
    pred = pred / fp.clamp(min=1e-6)[:, None, None, None]
    gt = gt / fg.clamp(min=1e-6)[:, None, None, None]
    return (pred - gt).norm(dim=-1)


class CUT3RLoss(nn.Module):
    """The official CUT3R training criterion.

    Args:
        config: Hyper-parameters (defaults reproduce the official values).
    """

    def __init__(self, config: LossConfig | None = None) -> None:
        super().__init__()
        self.config = config or LossConfig()

    def _pixel_losses(self, pred: list[Tensor], gt: list[Tensor], masks: list[Tensor], kind: Tensor) -> list[Tensor]:
        """Dense per-pixel losses (B, H, W) per view. kind (B,): 0 Euclidean, 1 depth-only, 2 scale-invariant."""
        dense = [(p - g).norm(dim=-1) for p, g in zip(pred, gt, strict=True)]
        special = (kind != 0).nonzero().flatten().tolist()
        if not special:
            return dense
        dense = [d.clone() for d in dense]
        for b in special:
            pb = torch.stack([p[b] for p in pred])  # (V, H, W, 3)
            gb = torch.stack([g[b] for g in gt])
            mb = torch.stack([m[b] for m in masks])
            if int(kind[b]) == 1:
                lb = (_scale_shift_normalise(pb[..., 2], mb) - _scale_shift_normalise(gb[..., 2], mb)).abs()
            else:
                lb = _scale_invariant(pb, gb, mb)
            for v in range(len(dense)):
                dense[v][b] = lb[v]
        return dense

    def forward(
        self, views: Sequence[View], preds: Sequence[Mapping[str, Tensor]], reference_c2w: Tensor | None = None
    ) -> tuple[Tensor, dict[str, float]]:
        """Loss of one batch.

        Args:
            views: V training views with ``img`` (B, 3, H, W), ``pts3d`` (B, H, W, 3) world points,
                ``valid_mask``, ``sky_mask`` (B, H, W) bool, ``camera_pose`` (B, 4, 4) c2w, and per
                sample ``is_metric``, ``depth_only``, ``single_view``, ``camera_only``, ``img_mask`` (B,) bool.
            preds: V model outputs.
            reference_c2w: (B, 4, 4) camera whose frame the cross points and poses are expressed
                in (default: the first view's; truncated back-propagation passes view 0's pose
                for later chunks, as the official ``camera1``).

        Returns:
            The total loss (scalar) and per-term values: ``self_pts3d/i``, ``pts3d/i`` (pixel
            losses), ``conf_self/i``, ``conf/i`` (confidence-weighted), ``rgb/i``, ``pose``,
            ``total`` (i = 1..V, like the official names).
        """
        cfg = self.config
        with torch.autocast(device_type=views[0]["img"].device.type, enabled=False):
            preds = [{k: v.float() for k, v in p.items()} for p in preds]
            return self._forward(views, preds, cfg, reference_c2w)

    def _forward(self, views, preds, cfg: LossConfig, reference_c2w: Tensor | None) -> tuple[Tensor, dict[str, float]]:
        first = views[0]
        if bool(first["camera_only"].any()):
            raise ValueError(
                "camera_only samples are not supported by this criterion (none of the 12 training datasets has them)"
            )
        ref = first["camera_pose"] if reference_c2w is None else reference_c2w
        in_cam0 = torch.linalg.inv(ref.float())
        gt_self = [_transform(torch.linalg.inv(v["camera_pose"].float()), v["pts3d"].float()) for v in views]
        gt_cross = [_transform(in_cam0, v["pts3d"].float()) for v in views]
        valid = [v["valid_mask"].bool() for v in views]
        pr_self = [p["pts3d_in_self_view"] for p in preds]
        pr_cross = [p["pts3d_in_other_view"] for p in preds]
        w_self = [torch.log(p["conf_self"]).detach().clip(min=cfg.eps) for p in preds]
        w_cross = [torch.log(p["conf"]).detach().clip(min=cfg.eps) for p in preds]
        maps_valid = valid + valid
        weights = w_self + w_cross

        factor_gt = _avg_dis(gt_self + gt_cross, maps_valid, weights)
        factor_pr = _avg_dis(pr_self + pr_cross, maps_valid, weights)
        if cfg.metric_keeps_scale:
            factor_pr = torch.where(first["is_metric"].bool(), factor_gt, factor_pr)
        factor_gt, factor_pr = factor_gt.clip(min=cfg.eps), factor_pr.clip(min=cfg.eps)
        fg, fp = factor_gt[:, None, None, None], factor_pr[:, None, None, None]
        gt_self = [x / fg for x in gt_self]
        gt_cross = [x / fg for x in gt_cross]
        pr_self = [x / fp for x in pr_self]
        pr_cross = [x / fp for x in pr_cross]

        gt_pose = [c2w_to_pose_encoding(in_cam0 @ v["camera_pose"].float()) for v in views]
        pr_pose = [p["camera_pose"] for p in preds]
        pose_mask = (factor_gt > cfg.eps) & (factor_pr > cfg.eps) & views[-1]["img_mask"].bool()

        skies = [v["sky_mask"].bool() & ~m for v, m in zip(views, valid, strict=True)]
        masks = [m | s for m, s in zip(valid, skies, strict=True)] if cfg.sky_loss_value > 0 else valid
        kind = torch.zeros_like(first["is_metric"], dtype=torch.long)
        kind = torch.where(first["single_view"].bool() & ~first["is_metric"].bool(), 2, kind)
        kind = torch.where(first["depth_only"].bool(), 1, kind)

        details: dict[str, float] = {}
        conf_terms: list[Tensor] = []
        for name, pred, gt, conf_key in (
            ("self_pts3d", pr_self, gt_self, "conf_self"),
            ("pts3d", pr_cross, gt_cross, "conf"),
        ):
            dense = self._pixel_losses(pred, gt, masks, kind)
            for i, (d, m, s) in enumerate(zip(dense, masks, skies, strict=True)):
                if cfg.sky_loss_value > 0:
                    d = torch.where(s, torch.as_tensor(cfg.sky_loss_value, dtype=d.dtype, device=d.device), d)
                loss_px = d[m]
                details[f"{name}/{i + 1}"] = _value(loss_px.mean()) if loss_px.numel() else 0.0
                conf = preds[i][conf_key][m]
                term = (loss_px * conf - cfg.alpha * torch.log(conf)).mean() if conf.numel() else d.sum() * 0
                conf_terms.append(term)
                details[f"{conf_key}/{i + 1}"] = _value(term)
        total = sum(conf_terms) / len(conf_terms) * 2.0

        if bool(pose_mask.any()):
            gt_t = torch.stack([g[:, :3] for g in gt_pose], dim=1) / factor_gt[:, None, None]
            pr_t = torch.stack([p[:, :3] for p in pr_pose], dim=1) / factor_pr[:, None, None]
            gt_q = torch.stack([g[:, 3:] for g in gt_pose], dim=1)
            pr_q = torch.stack([p[:, 3:] for p in pr_pose], dim=1)
            pose = (pr_t - gt_t).norm(dim=-1)[pose_mask].mean() + (pr_q - gt_q).norm(dim=-1)[pose_mask].mean()
        else:
            pose = total.new_zeros(())
        details["pose"] = _value(pose)
        total = total + cfg.pose_weight * pose

        rgb_terms = []
        for i, (v, p) in enumerate(zip(views, preds, strict=True)):
            term = (p["rgb"] - v["img"].float().permute(0, 2, 3, 1)).square().mean()
            rgb_terms.append(term)
            details[f"rgb/{i + 1}"] = _value(term)
        total = total + cfg.rgb_weight * (sum(rgb_terms) / len(rgb_terms))
        details["total"] = _value(total)
        return total, details
