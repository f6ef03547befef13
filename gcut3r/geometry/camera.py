"""Pinhole cameras: pixel grids, rays and depth unprojection (torch and numpy side by side).

Letter legend: B batch, H x W pixels. Conventions: pixel (u, v) = (column, row) integer index with
pixel centres at integer coordinates (no +0.5 offset, as CUT3R's training data); intrinsics K
(3, 3) in pixels; depth in metres along the camera z axis, 0 (or NaN) = no measurement; poses
camera-to-world, OpenCV axes (x right, y down, z forward).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


def pixel_grid(height: int, width: int, device: torch.device | str | None = None) -> Tensor:
    """Homogeneous pixel coordinates [u, v, 1], (H, W, 3) float32."""
    v, u = torch.meshgrid(
        torch.arange(height, dtype=torch.float32, device=device),
        torch.arange(width, dtype=torch.float32, device=device),
        indexing="ij",
    )
    return torch.stack([u, v, torch.ones_like(u)], dim=-1)


def camera_rays(K: Tensor, height: int, width: int) -> Tensor:
    """``K^-1 [u, v, 1]^T`` per pixel (not normalised; z = 1), skew included.

    Args:
        K: (B, 3, 3) intrinsics.

    Returns:
        (B, H, W, 3) ray directions in the camera frame.
    """
    K_inv = torch.linalg.inv(K.double()).to(torch.float32)
    grid = pixel_grid(height, width, K.device)
    return torch.einsum("bij,hwj->bhwi", K_inv, grid)


def unit(x: Tensor, eps: float = 1e-12) -> Tensor:
    """x / |x| along the last axis."""
    return x / x.norm(dim=-1, keepdim=True).clamp(min=eps)


def unproject_depth(depth: Tensor, K: Tensor) -> Tensor:
    """Camera-frame points (B, H, W, 3) of depth maps (B, H, W) with intrinsics K (B, 3, 3):
    ``((u - cx) d / fx, (v - cy) d / fy, d)`` (zero skew assumed, as the datasets' loaders do).
    Invalid depth (0) gives the camera centre."""
    h, w = depth.shape[-2:]
    v, u = torch.meshgrid(
        torch.arange(h, dtype=depth.dtype, device=depth.device),
        torch.arange(w, dtype=depth.dtype, device=depth.device),
        indexing="ij",
    )
    K = K.to(depth.dtype)
    fx, fy, cx, cy = (K[:, i, j][:, None, None] for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)))
    return torch.stack([(u - cx) * depth / fx, (v - cy) * depth / fy, depth], dim=-1)


def unproject_depth_np(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame points (H, W, 3) float64 of a depth map (H, W) with intrinsics K (3, 3); the
    numpy twin of :func:`unproject_depth` (zero skew assumed)."""
    h, w = depth.shape
    v, u = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    x = (u - K[0, 2]) * depth / K[0, 0]
    y = (v - K[1, 2]) * depth / K[1, 1]
    return np.stack([x, y, depth], axis=-1).astype(np.float64)


def depth_to_world_np(depth: np.ndarray, K: np.ndarray, c2w: np.ndarray) -> np.ndarray:
    """World points (H, W, 3) float64 of a depth map (H, W), intrinsics K and camera-to-world pose."""
    return unproject_depth_np(depth, K) @ c2w[:3, :3].T + c2w[:3, 3]


def ray_map(K: Tensor, rel_c2w: Tensor, height: int, width: int) -> Tensor:
    """CUT3R's 6-channel ray map of cameras in the frame of a sequence's first camera.

    Channels 0:3 are the camera centre ``t`` (constant over the image); channels 3:6 are
    ``R K^-1 [u, v, 1]^T + t`` normalised to unit length, i.e. the direction from the first
    camera's origin to the pixel's point at depth 1, as CUT3R's training data computes it
    (official convention, kept for checkpoint compatibility).

    Args:
        K: (B, 3, 3) intrinsics in pixels.
        rel_c2w: (B, 4, 4) camera-to-first-camera poses (``inv(c2w_0) @ c2w``), OpenCV axes.

    Returns:
        (B, H, W, 6) float32.
    """
    rays = camera_rays(K, height, width)
    R, t = rel_c2w[:, :3, :3].to(rays.dtype), rel_c2w[:, :3, 3].to(rays.dtype)
    d = unit(torch.einsum("bij,bhwj->bhwi", R, rays) + t[:, None, None])
    return torch.cat([t[:, None, None].expand_as(d), d], dim=-1)


def ray_map_np(K: np.ndarray, rel_c2w: np.ndarray, height: int, width: int) -> np.ndarray:
    """The numpy twin of :func:`ray_map` for one camera: K (3, 3), rel_c2w (4, 4) -> (H, W, 6) float32."""
    v, u = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    pix = np.stack([u, v, np.ones_like(u)], axis=-1).astype(np.float64)
    rays = pix @ np.linalg.inv(K.astype(np.float64)).T
    t = rel_c2w[:3, 3].astype(np.float64)
    d = rays @ rel_c2w[:3, :3].astype(np.float64).T + t
    d = d / np.linalg.norm(d, axis=-1, keepdims=True).clip(min=1e-12)
    return np.concatenate([np.broadcast_to(t, d.shape), d], axis=-1).astype(np.float32)


def pinhole_np(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """(3, 3) float64 pinhole intrinsics without skew."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], np.float64)


def image_centre(width: int, height: int) -> tuple[float, float]:
    """Principal point (cx, cy) at the centre of a W x H image: ((W - 1) / 2, (H - 1) / 2)."""
    return (width - 1) / 2, (height - 1) / 2
