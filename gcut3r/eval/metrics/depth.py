"""Video-depth metrics and the three alignments of the official protocol, with its numerics.

Letter legend: N valid pixels (all frames of a sequence, flattened in frame-major, row-major order).
Depth in metres (or the prediction's own unit before alignment).

Everything runs in torch with the dtypes of the inputs, as the official evaluation does: the
prediction is float32 (the saved ``pts3d_in_self_view`` z, resized bicubically to the GT size) and
the GT keeps the dtype of the benchmark's official reader (Sintel ``.dpt``: float32; 16-bit PNG
benchmarks -- Bonn, KITTI, and by the same rule ScanNet and TUM -- float64). Mixed dtypes follow
torch's promotion rules: a 0-dim float64 scale times a float32 tensor stays float32, a float32
tensor minus a float64 one is float64. Reproducing this (rather than computing in float64) is what
makes our numbers equal the official ones to float rounding (see
``tests/fixtures/official_depth_eval/README.md`` for the measured agreement).

Valid pixels: GT > 0 and, when ``max_depth`` is set, GT < ``max_depth``.

Alignments, per sequence (all frames jointly):

* ``metric``: none (the model's metric depth as is);
* ``scale``: s towards the minimiser of sum |s p - g| by iteratively reweighted least squares:
  s0 = nanmean(g) / nanmean(p), then 10 times w = 1 / (|s p - g| + 1e-8),
  s = sum(w p g) / sum(w p^2); finally s >= 1e-3 (10 steps do not always reach the L1 optimum;
  the protocol fixes the count). Applied as the 0-dim tensor s times p;
* ``scale&shift``: s, t towards the minimiser of sum |s p + t - g| by Adam (lr 1e-4, <= 1000
  steps, stop when the summed loss changes by < 1e-6) from s = median(g) / median(p), t = 0, the
  parameters in the prediction's dtype. Applied as Python floats s p + t.

Then (Sintel) the aligned prediction is clipped at ``post_clip``.

Metrics, in this order: Abs Rel = mean |p - g| / g; Sq Rel = mean (p - g)^2 / g; RMSE; then p is
clamped at >= 1e-5 and log RMSE and delta < 1.25^k = share of pixels with max(p / g, g / p) < 1.25^k
(a float32 mean of the 0/1 indicator) are computed on the clamped p.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import torch
from torch import Tensor

from gcut3r.errors import ConfigError, InputError

Alignment = Literal["metric", "scale", "scale&shift"]
ALIGNMENTS: tuple[Alignment, ...] = ("metric", "scale", "scale&shift")

ArrayLike = np.ndarray | Tensor


def default_device() -> str:
    """Where the official evaluation runs its depth metrics: the GPU when there is one."""
    return "cuda" if torch.cuda.is_available() else "cpu"


def _as_tensor(x: ArrayLike, device: str | torch.device) -> Tensor:
    """A tensor on ``device`` with the dtype of ``x`` (numpy arrays are not copied on the CPU)."""
    t = x if isinstance(x, Tensor) else torch.from_numpy(np.ascontiguousarray(x))
    return t.to(device)


def _irls_scale(p: Tensor, g: Tensor, iterations: int, eps: float) -> Tensor:
    """The 0-dim scale tensor of the ``scale`` alignment (dtype by torch's promotion of p and g)."""
    s = torch.nanmean(g) / torch.nanmean(p)
    for _ in range(iterations):
        weight = 1.0 / ((s * p - g).abs() + eps)
        s = torch.sum(weight * p * g) / torch.sum(weight * p**2)
    return s.clamp(min=1e-3).detach()


def scale_irls(
    pred: ArrayLike, gt: ArrayLike, iterations: int = 10, eps: float = 1e-8, device: str | torch.device = "cpu"
) -> float:
    """L1-optimal scale s of ``pred`` onto ``gt`` ((N,) each), IRLS from the ratio of means, in the
    inputs' dtypes (see the module docstring)."""
    return float(_irls_scale(_as_tensor(pred, device), _as_tensor(gt, device), iterations, eps))


def scale_shift_l1(
    pred: ArrayLike,
    gt: ArrayLike,
    lr: float = 1e-4,
    max_iters: int = 1000,
    tol: float = 1e-6,
    device: str | torch.device | None = None,
) -> tuple[float, float]:
    """(s, t) from Adam on sum |s p + t - g| over ``pred``, ``gt`` ((N,) each), with s and t in the
    prediction's dtype and the loss in the promoted dtype of p and g, as the official evaluation
    runs it (on the GPU when one is available: up to 1000 passes over every valid pixel)."""
    dev = device or default_device()
    p, g = _as_tensor(pred, dev), _as_tensor(gt, dev)
    s0 = float(torch.median(g) / torch.median(p))
    s = torch.tensor([s0], dtype=p.dtype, device=dev, requires_grad=True)
    t = torch.tensor([0.0], dtype=p.dtype, device=dev, requires_grad=True)
    opt = torch.optim.Adam([s, t], lr=lr)
    previous: float | None = None
    for _ in range(max_iters):
        opt.zero_grad()
        loss = torch.sum(torch.abs(s * p + t - g))
        loss.backward()
        opt.step()
        if previous is not None and bool(torch.abs(previous - loss) < tol):
            break
        previous = float(loss.detach())
    return float(s.detach()), float(t.detach())


def align(
    pred: ArrayLike, gt: ArrayLike, mode: Alignment, device: str | torch.device | None = None
) -> tuple[Tensor, dict[str, float]]:
    """Apply ``mode`` to the valid pixels ``pred`` (N,) given ``gt`` (N,).

    Returns:
        The aligned prediction (N,) as a tensor on ``device`` (dtype: the prediction's) and the
        fitted ``scale`` / ``shift``.
    """
    dev = device or default_device()
    p, g = _as_tensor(pred, dev), _as_tensor(gt, dev)
    if mode == "metric":
        return p, {"scale": 1.0, "shift": 0.0}
    if mode == "scale":
        s = _irls_scale(p, g, 10, 1e-8)
        return s * p, {"scale": float(s), "shift": 0.0}
    if mode == "scale&shift":
        sf, tf = scale_shift_l1(p, g, device=dev)
        return sf * p + tf, {"scale": sf, "shift": tf}
    raise ConfigError(f"unknown depth alignment {mode!r}; choose from {', '.join(ALIGNMENTS)}")


def depth_errors(pred: ArrayLike, gt: ArrayLike) -> dict[str, float]:
    """Metrics of the aligned ``pred`` against ``gt``, both (N,) valid pixels (gt > 0), in torch
    with the inputs' dtypes and the official order (errors before the 1e-5 clamp, log RMSE and the
    delta shares after it)."""
    dev = pred.device if isinstance(pred, Tensor) else "cpu"
    p, g = _as_tensor(pred, dev), _as_tensor(gt, dev)
    diff = p - g
    out = {
        "abs_rel": torch.mean(torch.abs(diff) / g).item(),
        "sq_rel": torch.mean(diff**2 / g).item(),
        "rmse": torch.sqrt(torch.mean(diff**2)).item(),
    }
    p = torch.clamp(p, min=1e-5)
    out["log_rmse"] = torch.sqrt(torch.mean((torch.log(p) - torch.log(g)) ** 2)).item()
    ratio = torch.maximum(p / g, g / p)
    for key, bound in (("delta_1.25", 1.25), ("delta_1.25^2", 1.25**2), ("delta_1.25^3", 1.25**3)):
        out[key] = torch.mean((ratio < bound).float()).item()
    return out


def sequence_depth_metrics(
    preds: Sequence[ArrayLike],
    gts: Sequence[ArrayLike],
    mode: Alignment,
    max_depth: float | None = 70.0,
    post_clip: float | None = None,
    device: str | torch.device | None = None,
) -> dict[str, float]:
    """Align one sequence jointly and measure it, with the official numerics.

    Args:
        preds: Per frame (H, W) predicted depth, already resized to the GT size (float32 in the
            protocol; the dtype is kept).
        gts: Per frame (H, W) GT depth in its reader's dtype; valid where > 0 (and < ``max_depth``).
        mode: Alignment.
        max_depth: GT at or beyond this is invalid (70 m for Sintel / Bonn; None = no limit, KITTI).
        post_clip: Clip aligned predictions at this depth (Sintel: 70).
        device: Torch device of the computation (default: the GPU when there is one, as the
            official evaluation; CPU and GPU reductions differ in the last bits).

    Returns:
        The metrics plus ``valid_pixels`` (the weight for averaging over sequences) and the fitted
        ``scale`` / ``shift``.

    Raises:
        InputError: Shapes differ, no valid GT pixel, or a non-finite prediction at a valid pixel.
    """
    if mode not in ALIGNMENTS:
        raise ConfigError(f"unknown depth alignment {mode!r}; choose from {', '.join(ALIGNMENTS)}")
    for i, (p, g) in enumerate(zip(preds, gts, strict=True)):
        if tuple(p.shape) != tuple(g.shape):
            raise InputError(
                f"frame {i}: prediction {tuple(p.shape)} and GT {tuple(g.shape)} differ; "
                "resize the prediction to the GT first"
            )
    dev = device or default_device()
    P = _as_tensor(np.stack([np.asarray(p) for p in preds]), dev)
    G = _as_tensor(np.stack([np.asarray(g) for g in gts]), dev)
    valid = G > 0
    if max_depth is not None:
        valid &= torch.lt(G, max_depth)
    p, g = P[valid], G[valid]
    if g.numel() == 0:
        raise InputError("no valid GT pixel in this sequence (GT depth <= 0 or beyond max_depth everywhere)")
    bad = int((~torch.isfinite(p)).sum())
    if bad:
        raise InputError(f"the prediction is NaN or infinite at {bad} valid GT pixels; check the model outputs")
    aligned, params = align(p, g, mode, dev)
    if post_clip is not None:
        aligned = torch.clamp(aligned, max=post_clip)
    return {**depth_errors(aligned, g), "valid_pixels": float(g.numel()), **params}


def weighted_mean(rows: Sequence[dict[str, float]], weight: str = "valid_pixels") -> dict[str, float]:
    """Average sequence metrics weighted by ``weight`` (the official video-depth aggregation)."""
    w = np.array([r[weight] for r in rows], np.float64)
    keys = [k for k in rows[0] if k not in (weight, "scale", "shift")]
    return {k: float(np.sum(w * np.array([r[k] for r in rows])) / w.sum()) for k in keys}
