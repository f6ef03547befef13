"""Chaining recurrent segments (:mod:`gcut3r.inference.segments`): the segment layout, the rigid
chaining through one shared frame and the Sim(3) fit over several, against known transforms and
a perfect model on a long walk."""

from __future__ import annotations

import numpy as np
import pytest

from gcut3r.errors import ConfigError
from gcut3r.geometry.rotations import axis_angle_to_matrix_np
from gcut3r.inference.segments import apply_chain, chain_segment, check_segments, depth_scale, segment_starts


def _rotation(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    return axis_angle_to_matrix_np(axis / np.linalg.norm(axis), float(rng.uniform(0, max_angle)))


def _rigid(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = _rotation(rng, np.pi), rng.normal(size=3)
    return T


def _walk(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    walk = [np.eye(4)]
    for _ in range(n - 1):
        step = np.eye(4)
        step[:3, :3], step[:3, 3] = _rotation(rng, np.radians(5)), rng.normal(scale=0.1, size=3)
        walk.append(walk[-1] @ step)
    return walk


def test_segment_layout_and_checks():
    assert segment_starts(5, None) == [(0, 0, 5)]
    assert segment_starts(5, 8) == [(0, 0, 5)]
    assert segment_starts(8, 3) == [(0, 0, 3), (2, 3, 6), (5, 6, 8)]
    assert segment_starts(10, 4, 2) == [(0, 0, 4), (2, 4, 8), (6, 8, 10)]
    check_segments(None)
    check_segments(4, 3)
    with pytest.raises(ConfigError, match="--reset-every must be >= 2"):
        check_segments(1)
    with pytest.raises(ConfigError, match="between 1 and --reset-every - 1 = 3"):
        check_segments(4, 4)
    with pytest.raises(ConfigError, match="needs --reset-every"):
        check_segments(None, 2)


def test_one_shared_frame_is_the_exact_rigid_map():
    rng = np.random.default_rng(0)
    a, b = _rigid(rng), _rigid(rng)
    T, s = chain_segment([a], [b])
    assert s == 1.0
    np.testing.assert_allclose(apply_chain(b, T, s), a, atol=1e-12)


def test_the_sim3_fit_recovers_a_known_similarity():
    """K = 3 shared frames seen by a segment in a gauge of its own (rotation, translation and a
    scale of 1/1.7): the fit gives back the gauge; poses and depths map exactly."""
    rng = np.random.default_rng(1)
    world = _walk(rng, 3)
    depth = [rng.uniform(1, 4, size=(6, 8)) for _ in world]
    gauge, scale = _rigid(rng), 1 / 1.7  # segment frame = gauge (world frame), lengths x scale
    seg = []
    for T in world:
        S = np.linalg.inv(gauge) @ T
        S[:3, 3] *= scale
        seg.append(S)
    T, s = chain_segment(world, seg, depth, [d * scale for d in depth])
    assert s == pytest.approx(1.7, rel=1e-12)
    np.testing.assert_allclose(T, gauge, atol=1e-9)
    for w, p in zip(world, seg, strict=True):
        np.testing.assert_allclose(apply_chain(p, T, s), w, atol=1e-9)


def test_the_sim3_fit_averages_noisy_frames():
    """With noise on each shared pose, the fit over K frames is closer to the truth than the map
    through the single shared frame (the K = 1 chaining) on average over 50 draws."""
    rng = np.random.default_rng(2)
    err_one, err_fit = [], []
    for _ in range(50):
        world = _walk(rng, 4)
        gauge = _rigid(rng)
        seg = []
        for T in world:
            noise = np.eye(4)
            noise[:3, :3], noise[:3, 3] = _rotation(rng, np.radians(2)), rng.normal(scale=0.02, size=3)
            seg.append(np.linalg.inv(gauge) @ T @ noise)
        depth = [np.full((2, 2), 2.0)] * 4
        T1, _ = chain_segment(world[-1:], seg[-1:])
        T4, s = chain_segment(world, seg, depth, depth)
        assert s == 1.0
        err_one.append(np.linalg.norm(T1 - gauge))
        err_fit.append(np.linalg.norm(T4 - gauge))
    assert np.mean(err_fit) < 0.7 * np.mean(err_one)


def test_depth_scale_ignores_invalid_pixels():
    a = np.array([[2.0, 0.0, np.nan], [4.0, 6.0, -1.0]])
    b = np.array([[1.0, 1.0, 1.0], [2.0, 3.0, 1.0]])
    assert depth_scale([a], [b]) == 2.0
    assert depth_scale([np.zeros((2, 2))], [np.ones((2, 2))]) == 1.0


def test_chaining_a_perfect_model_with_a_similarity_gauge_per_segment():
    """A perfect model on a 64-frame walk, resets every 8 with 3 shared frames: each segment sees
    the walk relative to its first re-read frame, in a random rigid gauge and at a random scale.
    Chaining gives the walk back."""
    rng = np.random.default_rng(3)
    walk = _walk(rng, 64)
    depth = [rng.uniform(1, 5, size=(4, 5)) for _ in walk]
    got: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for read, start, end in segment_starts(64, 8, 3):
        gauge, scale = _rigid(rng), float(rng.uniform(0.3, 3))

        def predict(i: int) -> tuple[np.ndarray, np.ndarray]:
            P = gauge @ np.linalg.inv(walk[read]) @ walk[i]  # noqa: B023
            P[:3, 3] *= scale  # noqa: B023
            return P, depth[i] * scale  # noqa: B023

        T, s = np.eye(4), 1.0
        if start:
            shared = [predict(i) for i in range(read, start)]
            T, s = chain_segment(
                [got[i][0] for i in range(read, start)],
                [p for p, _ in shared],
                [got[i][1] for i in range(read, start)],
                [d for _, d in shared],
            )
        else:
            T, s = np.linalg.inv(gauge), 1 / scale  # the first segment defines the world: the walk's
        for i in range(start, end):
            P, d = predict(i)
            got[i] = (apply_chain(P, T, s), d * s)
    for i in range(64):
        np.testing.assert_allclose(got[i][0], walk[i], atol=1e-8)
        np.testing.assert_allclose(got[i][1], depth[i], rtol=1e-9)


def test_a_bad_overlap_is_one_line_before_anything_runs(tmp_path, capsys):
    from workflows.cli import main

    (tmp_path / "images").mkdir()
    rc = main(["reconstruct", str(tmp_path / "images"), "--ckpt", str(tmp_path / "missing.pth"), "--out",
               str(tmp_path / "out"), "--reset-every", "4", "--reset-overlap", "4"])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2 and "--reset-overlap must be between 1 and --reset-every - 1 = 3" in err
    assert "Traceback" not in err and not (tmp_path / "out").exists()
