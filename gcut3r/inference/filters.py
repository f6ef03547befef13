"""Which predicted points a reconstruction exports: the filters of ``gcut3r reconstruct``.

Letter legend: H x W pixels of the model input, N points. Frames: ``points_self`` in the frame's
own camera (OpenCV: x right, y down, z forward), metres; exported points in the reconstruction's
world frame (metres).

Two stages, so that a stream of frames never has to be held in memory:

* **per pixel, per frame** (:func:`pixel_mask`): finite points, confidence above the absolute
  threshold (``conf >= 1``; the official demo's 1.5 by default), the user's mask (white = keep; the
  alpha channel of RGBA inputs counts as a mask), and depth edges — pixels whose depth differs
  from a 4-neighbour's by more than ``edge_depth_jump`` (relative: |z - z_n| / min(z, z_n)) or
  whose surface normal makes more than ``edge_normal_deg`` with the viewing ray (grazing
  surfaces, where points smear between foreground and background);
* **over the whole cloud** (:func:`cloud_selection`), in this order: the confidence percentile
  (drop exactly the stated share of the lowest-confidence points), the voxel filter (at most one
  point per ``voxel_size`` cube: the most confident, ties by order), then the ``max_points`` cap
  (uniform over what is left).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcut3r.errors import ConfigError
from gcut3r.options import checked_number


@dataclass(frozen=True)
class CloudFilter:
    """The point-cloud filters of an export.

    Args:
        conf_threshold: Keep pixels whose confidence exceeds this (confidence >= 1).
        conf_percentile: Drop this percentage (0-100) of the remaining points, the least confident
            first, over the whole cloud (None: off).
        edge_depth_jump: Drop pixels whose relative depth jump to a 4-neighbour exceeds this,
            e.g. 0.05 (None: off).
        edge_normal_deg: Drop pixels whose surface normal is more than this many degrees from the
            viewing ray, e.g. 80 (None: off).
        voxel_size: Keep at most one point per cube of this side, metres (None: off).
        max_points: Cap of the exported cloud (uniform subsampling), applied last.
    """

    conf_threshold: float = 1.5
    conf_percentile: float | None = None
    edge_depth_jump: float | None = None
    edge_normal_deg: float | None = None
    voxel_size: float | None = None
    max_points: int = 2_000_000

    def __post_init__(self) -> None:
        checked_number(self.conf_threshold, "conf_threshold (--conf-threshold)")
        if self.conf_percentile is not None:
            checked_number(self.conf_percentile, "conf_percentile (--conf-percentile)", 0, 100, high_open=True)
        if self.edge_depth_jump is not None:
            checked_number(
                self.edge_depth_jump,
                "edge_depth_jump (--edge-depth-jump)",
                0,
                low_open=True,
                unit="(a relative depth jump, e.g. 0.05)",
            )
        if self.edge_normal_deg is not None:
            checked_number(
                self.edge_normal_deg,
                "edge_normal_deg (--edge-normal-deg)",
                0,
                90,
                low_open=True,
                high_open=True,
                unit="degrees",
            )
        if self.voxel_size is not None:
            checked_number(self.voxel_size, "voxel_size (--voxel-size)", 0, low_open=True, unit="metres")
        if self.max_points < 1:
            raise ConfigError(f"max_points (--max-points) must be >= 1, got {self.max_points}")


def depth_jumps(depth: np.ndarray, max_jump: float) -> np.ndarray:
    """(H, W) bool: pixels with a valid 4-neighbour whose depth differs by more than ``max_jump``
    relative to the nearer of the two (both sides of a depth edge are flagged). depth (H, W)
    metres, 0 / non-finite invalid (invalid pixels are never flagged and never count as neighbours)."""
    z = np.asarray(depth, np.float64)
    valid = np.isfinite(z) & (z > 0)
    flagged = np.zeros(z.shape, bool)
    for axis in (0, 1):
        a = np.swapaxes(z, 0, axis)
        v = np.swapaxes(valid, 0, axis)
        pair = v[1:] & v[:-1]
        near = np.minimum(a[1:], a[:-1])
        jump = np.zeros(pair.shape, bool)
        jump[pair] = np.abs(a[1:] - a[:-1])[pair] > max_jump * near[pair]
        f = np.swapaxes(flagged, 0, axis)  # a view: writes go to ``flagged``
        f[1:] |= jump
        f[:-1] |= jump
    return flagged


def grazing(points_self: np.ndarray, max_deg: float) -> np.ndarray:
    """(H, W) bool: pixels whose surface normal (from central differences of the camera-frame
    points (H, W, 3), one-sided at the border) is more than ``max_deg`` degrees from the viewing
    ray. Pixels without a finite normal are not flagged."""
    p = np.asarray(points_self, np.float64)
    du = np.gradient(p, axis=1)
    dv = np.gradient(p, axis=0)
    n = np.cross(du, dv)
    norm_n = np.linalg.norm(n, axis=-1)
    norm_p = np.linalg.norm(p, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.abs((n * p).sum(-1)) / (norm_n * norm_p)
    ok = np.isfinite(cos) & (norm_n > 0) & (norm_p > 0)
    flagged = np.zeros(p.shape[:2], bool)
    flagged[ok] = cos[ok] < math.cos(math.radians(max_deg))
    return flagged


def pixel_mask(
    points: np.ndarray,
    conf: np.ndarray,
    cfg: CloudFilter,
    points_self: np.ndarray | None = None,
    depth: np.ndarray | None = None,
    user_mask: np.ndarray | None = None,
) -> tuple[np.ndarray, dict[str, int]]:
    """The pixels of one frame that enter the cloud.

    Args:
        points: (H, W, 3) exported points (any frame).
        conf: (H, W) their confidence.
        cfg: The filters.
        points_self: (H, W, 3) camera-frame points (needed by ``edge_normal_deg``).
        depth: (H, W) metres (needed by ``edge_depth_jump``).
        user_mask: (H, W) bool, True = keep (None: keep all).

    Returns:
        (H, W) bool keep mask, and how many otherwise kept pixels each filter removed
        (``masked``, ``depth_edge``, ``grazing``), each counted once in that order.
    """
    keep = np.isfinite(points).all(-1) & (conf > cfg.conf_threshold)
    removed: dict[str, int] = {}
    steps: list[tuple[str, np.ndarray | None]] = [("masked", None if user_mask is None else ~user_mask)]
    if cfg.edge_depth_jump is not None:
        if depth is None:
            raise ValueError("edge_depth_jump needs the depth map")
        steps.append(("depth_edge", depth_jumps(depth, cfg.edge_depth_jump)))
    if cfg.edge_normal_deg is not None:
        if points_self is None:
            raise ValueError("edge_normal_deg needs the camera-frame points")
        steps.append(("grazing", grazing(points_self, cfg.edge_normal_deg)))
    for name, drop in steps:
        if drop is None:
            continue
        hit = keep & drop
        removed[name] = int(hit.sum())
        keep &= ~drop
    return keep, removed


def percentile_keep(conf: np.ndarray, percentile: float) -> np.ndarray:
    """(N,) bool keeping exactly N - floor(N * percentile / 100) points, the most confident
    (ties: the earlier point first). conf (N,)."""
    n = len(conf)
    k = n - math.floor(n * percentile / 100)
    order = np.argsort(-np.asarray(conf, np.float64), kind="stable")
    keep = np.zeros(n, bool)
    keep[order[:k]] = True
    return keep


def voxel_keep(points: np.ndarray, conf: np.ndarray, size: float) -> np.ndarray:
    """Sorted indices of at most one point per cube of side ``size`` (grid anchored at the
    origin): the most confident point of each occupied cube, ties broken by index. points (N, 3)
    metres, conf (N,)."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    cells = np.floor(np.asarray(points, np.float64) / size).astype(np.int64)
    order = np.lexsort((np.arange(len(points)), -np.asarray(conf, np.float64)))  # best first
    _, first = np.unique(cells[order], axis=0, return_index=True)
    return np.sort(order[first])


def cap_indices(n: int, max_points: int) -> np.ndarray:
    """Indices of at most ``max_points`` of ``n`` points, spread uniformly (all when n fits)."""
    if n <= max_points:
        return np.arange(n)
    return np.linspace(0, n - 1, max_points).round().astype(np.int64)


def cloud_selection(points: np.ndarray, conf: np.ndarray, cfg: CloudFilter) -> tuple[np.ndarray, dict[str, int]]:
    """Indices (sorted) of the exported points of a whole cloud, and how many each stage removed
    (``conf_percentile``, ``voxel``, ``max_points``). points (N, 3) metres, conf (N,).

    Without the whole-cloud filters nothing of size N is allocated (the cloud of a long capture,
    memory-mapped, can be far larger than memory): only the <= ``max_points`` indices."""
    removed: dict[str, int] = {}
    if cfg.conf_percentile is None and cfg.voxel_size is None:
        capped = cap_indices(len(points), cfg.max_points)
        removed["max_points"] = len(points) - len(capped)
        return capped, removed
    idx = np.arange(len(points))
    if cfg.conf_percentile is not None:
        keep = percentile_keep(conf, cfg.conf_percentile)
        removed["conf_percentile"] = int((~keep).sum())
        idx = idx[keep]
    if cfg.voxel_size is not None:
        kept = voxel_keep(points[idx], conf[idx], cfg.voxel_size)
        removed["voxel"] = len(idx) - len(kept)
        idx = idx[kept]
    capped = cap_indices(len(idx), cfg.max_points)
    removed["max_points"] = len(idx) - len(capped)
    return idx[capped], removed
