"""Which cameras are usable: the rules for intrinsics and camera poses, in one place.

The intrinsics and pose priors validate with these (``modalities/``), converters check every frame
with them before writing a shard, and the shard reader checks every sample (a bad one is skipped
and counted). Each function returns the rules a batch breaks, in order, as ``(bad, reason)`` with
``bad`` a (B,) bool tensor and ``reason`` a message fragment; the caller names the field and the fix.

Limits (documented in ``docs/security.md``):

* intrinsics: finite; fx, fy in [``MIN_FOCAL``, ``MAX_FOCAL``] x max(H, W) (fields of view from
  ~169° down to ~1°); an upper-triangular pinhole with last row (0, 0, 1); the principal point inside
  the image, [-0.5, W - 0.5] x [-0.5, H - 0.5] (pixel centres at integer coordinates);
* poses: finite; last row (0, 0, 0, 1); rotation orthonormal with det +1 within
  ``ROTATION_TOLERANCE``; the translation at most ``MAX_TRANSLATION`` metres from the world origin
  (float32 keeps ~6 cm of precision at 1e6 m: shards, converters and float32 tensors), or at most
  ``MAX_WORLD_TRANSLATION`` for float64 poses (prior files are read in float64, so UTM or ECEF
  world frames, whose coordinates reach 1e7 m, keep sub-micrometre precision).
"""

from __future__ import annotations

import torch
from torch import Tensor

#: Focal lengths, as multiples of the image's longer side.
MIN_FOCAL, MAX_FOCAL = 0.05, 50.0
#: Tolerance on |R^T R - I| (max entry) and |det R - 1| for camera-to-world rotations.
ROTATION_TOLERANCE = 1e-3
#: Largest accepted camera-centre coordinate in metres (poses stored or given in float32).
MAX_TRANSLATION = 1e6
#: Largest accepted camera-centre coordinate of float64 poses (Earth-scale: UTM northings reach
#: 1e7 m, ECEF coordinates 6.4e6 m).
MAX_WORLD_TRANSLATION = 1e8


def intrinsics_problems(K: Tensor, size: tuple[int, int]) -> list[tuple[Tensor, str]]:
    """Rules broken by K (B, 3, 3) in pixels of an H x W image (``size`` = (H, W))."""
    h, w = size
    out = []
    finite = torch.isfinite(K).flatten(1).all(dim=1)
    out.append((~finite, "has NaN/inf values"))
    Kf = torch.where(finite[:, None, None], K, torch.eye(3, dtype=K.dtype, device=K.device))
    long_side = float(max(h, w))
    fx, fy = Kf[:, 0, 0], Kf[:, 1, 1]
    out.append((finite & ((fx <= 0) | (fy <= 0)), "has a focal length <= 0"))
    lo, hi = MIN_FOCAL * long_side, MAX_FOCAL * long_side
    bad = finite & (fx > 0) & (fy > 0) & ((fx < lo) | (fy < lo) | (fx > hi) | (fy > hi))
    out.append(
        (
            bad,
            f"has a focal length outside [{lo:g}, {hi:g}] pixels ({MIN_FOCAL:g}-{MAX_FOCAL:g} x the {w}x{h} image's long side)",
        )
    )
    last = torch.tensor([0.0, 0.0, 1.0], dtype=K.dtype, device=K.device)
    bad = finite & (((Kf[:, 2] - last).abs() > 1e-6).any(dim=1) | (Kf[:, 1, 0].abs() > 1e-6))
    out.append((bad, "is not an upper-triangular pinhole matrix with last row (0, 0, 1)"))
    cx, cy = Kf[:, 0, 2], Kf[:, 1, 2]
    bad = finite & ((cx < -0.5) | (cx > w - 0.5) | (cy < -0.5) | (cy > h - 0.5))
    out.append((bad, f"has its principal point outside the {w}x{h} (WxH) image"))
    return out


def pose_problems(c2w: Tensor, max_translation: float = MAX_TRANSLATION) -> list[tuple[Tensor, str]]:
    """Rules broken by camera-to-world poses c2w (B, 4, 4); camera centres at most
    ``max_translation`` metres from the world origin per axis."""
    out = []
    finite = torch.isfinite(c2w).flatten(1).all(dim=1)
    out.append((~finite, "has NaN/inf values"))
    P = torch.where(finite[:, None, None], c2w, torch.eye(4, dtype=c2w.dtype, device=c2w.device))
    last = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=P.dtype, device=P.device)
    out.append((finite & ((P[:, 3] - last).abs() > 1e-6).any(dim=1), "last row is not (0, 0, 0, 1)"))
    R = P[:, :3, :3].double()
    gram = (R[:, :, :, None] * R[:, :, None, :]).sum(dim=1)  # R^T R, element-wise (no matmul)
    ortho = (gram - torch.eye(3, dtype=R.dtype, device=R.device)).abs().flatten(1).amax(dim=1)
    det = torch.linalg.det(R)
    bad = finite & ((ortho > ROTATION_TOLERANCE) | ((det - 1).abs() > ROTATION_TOLERANCE))
    out.append((bad, f"rotation is not orthonormal with det +1 (tolerance {ROTATION_TOLERANCE:g})"))
    far = finite & (P[:, :3, 3].abs().amax(dim=1) > max_translation)
    out.append((far, f"translation is more than {max_translation:g} m from the world origin"))
    return out


def first_problem(problems: list[tuple[Tensor, str]], present: Tensor | None = None) -> tuple[str, list[int]] | None:
    """The first broken rule among the ``present`` samples: (reason, sample indices), or None."""
    for bad, reason in problems:
        hit = bad if present is None else bad & present
        if bool(hit.any()):
            return reason, hit.nonzero().flatten().tolist()
    return None
