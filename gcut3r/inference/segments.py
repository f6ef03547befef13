"""Chaining recurrent segments of a long capture (``--reset-every N --reset-overlap K``).

A fresh recurrent state is started every N frames. The new segment first re-reads the last K
frames of the previous one (their new outputs are only used for the chaining, never exported),
then goes on with new frames. Its predictions are in a frame of its own (its first camera, at its
own scale); :func:`chain_segment` gives the transform into the run's world:

* K = 1: the rigid transform that puts the shared frame's new pose exactly onto its pose from the
  previous segment (:func:`segment_world`); scale 1.
* K >= 2: a similarity (Sim(3)) fitted over the K shared frames: the rotation is the chordal mean
  of the K rotation offsets, the scale the median ratio of the previous to the new depth over
  the pixels both predicted (positive depths), and the translation puts the mean of the K new
  camera centres, scaled and rotated, onto the mean of their previous centres.

Segments of a run with ``n`` frames: ``[0, N)``, then ``[mN - K, (m + 1)N)`` for m = 1, 2, ...;
frames ``[mN - K, mN)`` of each are re-read. Poses (4, 4) camera-to-frame, OpenCV cameras; depth
(H, W) metres (or the model's units) along each camera's z.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gcut3r.errors import ConfigError


def check_segments(reset_every: int | None, overlap: int = 1) -> None:
    """``reset_every`` None (one segment) or >= 2 frames, and ``1 <= overlap < reset_every``
    (ConfigError naming the option otherwise)."""
    if reset_every is None:
        if overlap != 1:
            raise ConfigError(f"--reset-overlap {overlap} needs --reset-every N (it sets how segments overlap)")
        return
    if reset_every < 2:
        raise ConfigError(f"--reset-every must be >= 2 frames, got {reset_every}")
    if not 1 <= overlap < reset_every:
        raise ConfigError(
            f"--reset-overlap must be between 1 and --reset-every - 1 = {reset_every - 1} frames, got {overlap}"
        )


def segment_starts(n: int, reset_every: int | None, overlap: int = 1) -> list[tuple[int, int, int]]:
    """``(first_read, first_new, end)`` of each segment of an ``n``-frame run: frames
    ``[first_read, first_new)`` are re-read from the previous segment, ``[first_new, end)`` are
    the segment's own."""
    if reset_every is None or n <= reset_every:
        return [(0, 0, n)]
    out = [(0, 0, reset_every)]
    for start in range(reset_every, n, reset_every):
        out.append((start - overlap, start, min(n, start + reset_every)))
    return out


def segment_world(c2w_shared_world: np.ndarray, c2w_shared_segment: np.ndarray) -> np.ndarray:
    """(4, 4) segment-to-world rigid transform of a new recurrent segment: it maps the shared
    frame's pose in the new segment (``c2w_shared_segment``) exactly onto its pose in the world
    (``c2w_shared_world``, from the previous segment). Poses (4, 4) camera-to-frame."""
    return np.asarray(c2w_shared_world, np.float64) @ np.linalg.inv(np.asarray(c2w_shared_segment, np.float64))


def _nearest_rotation(M: np.ndarray) -> np.ndarray:
    """(3, 3) the rotation closest to ``M`` in the Frobenius norm (SVD, det +1)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def depth_scale(depth_world: Sequence[np.ndarray], depth_segment: Sequence[np.ndarray]) -> float:
    """Median of ``depth_world / depth_segment`` over every pixel of every frame where both are
    finite and positive; 1.0 when no pixel is (then the segment keeps its own scale).

    Args:
        depth_world: K (H, W) depths of the shared frames from the previous segment (world scale).
        depth_segment: K (H, W) depths of the same frames from the new segment.
    """
    ratios = []
    for a, b in zip(depth_world, depth_segment, strict=True):
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
        ratios.append(a[ok] / b[ok])
    r = np.concatenate(ratios) if ratios else np.empty(0)
    return float(np.median(r)) if r.size else 1.0


def chain_segment(
    c2w_world: Sequence[np.ndarray],
    c2w_segment: Sequence[np.ndarray],
    depth_world: Sequence[np.ndarray] | None = None,
    depth_segment: Sequence[np.ndarray] | None = None,
) -> tuple[np.ndarray, float]:
    """The (rigid (4, 4), scale) that take a new segment's predictions into the world: a point
    ``x`` of the segment (its own frame) goes to ``R (s x) + t``; a pose ``[Rc | c]`` goes to
    ``[R Rc | R (s c) + t]`` and its camera-frame depths are multiplied by ``s``.

    Args:
        c2w_world: K (4, 4) poses of the shared frames in the world (previous segment).
        c2w_segment: K (4, 4) poses of the same frames in the new segment.
        depth_world, depth_segment: K (H, W) depths of the shared frames in the world and in the
            new segment (needed for K >= 2: they fix the scale).

    Returns:
        ``(T, s)``: T (4, 4) rigid; s > 0. For K = 1 ``(segment_world(...), 1.0)`` exactly.
    """
    if len(c2w_world) != len(c2w_segment) or not c2w_world:
        raise ValueError(f"chain_segment needs K >= 1 matching poses, got {len(c2w_world)} and {len(c2w_segment)}")
    if len(c2w_world) == 1:
        return segment_world(c2w_world[0], c2w_segment[0]), 1.0
    if depth_world is None or depth_segment is None:
        raise ValueError("chain_segment over several frames needs their depths (they fix the scale)")
    W = np.stack([np.asarray(T, np.float64) for T in c2w_world])  # (K, 4, 4)
    S = np.stack([np.asarray(T, np.float64) for T in c2w_segment])
    R = _nearest_rotation(np.einsum("kij,klj->il", W[:, :3, :3], S[:, :3, :3]))  # mean of Rw Rs^T
    s = depth_scale(depth_world, depth_segment)
    t = W[:, :3, 3].mean(0) - s * R @ S[:, :3, 3].mean(0)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T, s


def apply_chain(c2w: np.ndarray, T: np.ndarray, s: float) -> np.ndarray:
    """(4, 4) a segment pose moved into the world by :func:`chain_segment`'s ``(T, s)``."""
    out = np.asarray(c2w, np.float64).copy()
    if s != 1.0:
        out[:3, 3] *= s
    return T @ out
