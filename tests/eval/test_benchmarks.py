"""Benchmark readers on generated fakes of the official raw layouts."""

from __future__ import annotations

import numpy as np
import pytest

from gcut3r.eval.benchmarks import BenchmarkError, read_benchmark
from gcut3r.eval.benchmarks.sevenscenes import K_7SCENES
from gcut3r.eval.benchmarks.sintel import read_cam, read_dpt, write_cam, write_dpt
from gcut3r.io.images import read_depth_png
from tests.eval.fake_benchmarks import make_kitti


def test_7scenes_keyframes_and_depth(fake_data):
    seqs = read_benchmark("7scenes", fake_data)
    assert [s.name for s in seqs] == ["chess/seq-01", "fire/seq-01"]
    assert [f.timestamp for f in seqs[0].frames] == [0.0, 200.0, 400.0]  # every 200th of 401
    assert [f.timestamp for f in seqs[1].frames] == [0.0, 200.0]
    np.testing.assert_array_equal(seqs[0].frames[1].K, K_7SCENES)
    d = seqs[0].depth(0)
    assert d.dtype == np.float32 and d.shape == (480, 640) and d[d > 0].min() > 0 and d.max() <= 10


def test_nrgbd_converts_opengl_poses(fake_data):
    from datamodules.synthetic.scenes import render_clip  # noqa: F401  (the fake's renderer)
    from tests.eval.fake_benchmarks import _clip

    (seq,) = read_benchmark("nrgbd", fake_data)
    assert [f.timestamp for f in seq.frames] == [0.0, 2.0]  # range(4)[::min(500, 4 // 2)]
    clip = _clip(20, 640, 480, 2, focal=554.2562584220408)
    for f, T in zip(seq.frames, clip.c2w, strict=True):
        np.testing.assert_allclose(f.c2w, T, atol=1e-6)  # back in OpenCV axes


def test_video_and_pose_benchmarks(fake_data):
    (bonn,) = read_benchmark("bonn", fake_data)
    assert (
        bonn.name == "balloon2"
        and len(bonn.frames) == 6
        and all(f.c2w is not None and f.depth is not None for f in bonn.frames)
    )
    assert bonn.depth(0).max() < 12
    (scan,) = read_benchmark("scannet", fake_data)
    assert scan.frames[3].c2w is None and scan.frames[2].c2w is not None  # the -inf pose
    assert scan.frames[0].K[0, 0] == pytest.approx(580.0 * 1296 / 640, rel=1e-6)
    (tum,) = read_benchmark("tum", fake_data)
    assert all(f.depth is not None for f in tum.frames)  # associated within 0.02 s
    assert tum.frames[0].timestamp == pytest.approx(1341846313.004)
    (sin,) = read_benchmark("sintel", fake_data)
    assert sin.name == "alley_2" and [f.timestamp for f in sin.frames] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert sin.post_clip == 70.0


def test_sintel_binary_formats_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 30, (7, 9)).astype(np.float32)
    d[0, 0] = -1
    write_dpt(tmp_path / "a.dpt", d)
    got = read_dpt(tmp_path / "a.dpt")
    assert got[0, 0] == 0
    np.testing.assert_array_equal(got[1:], d[1:])
    K = np.array([[700.0, 0, 511.5], [0, 700, 217.5], [0, 0, 1]])
    T = np.eye(4)
    T[:3, 3] = [1, 2, 3]
    write_cam(tmp_path / "a.cam", K, T)
    K2, T2 = read_cam(tmp_path / "a.cam")
    np.testing.assert_allclose(K2, K)
    np.testing.assert_allclose(T2, T, atol=1e-12)
    (tmp_path / "bad.dpt").write_bytes(b"\x00" * 12)
    with pytest.raises(BenchmarkError, match=r"not a Sintel \.dpt"):
        read_dpt(tmp_path / "bad.dpt")


def test_missing_tree_names_the_layout(tmp_path):
    with pytest.raises(BenchmarkError, match=r"README\.md for the layouts"):
        read_benchmark("bonn", tmp_path)
    with pytest.raises(BenchmarkError, match="unknown benchmark"):
        read_benchmark("eth3d", tmp_path)
    with pytest.raises(BenchmarkError, match=r"KITTI: .*val_selection_cropped is not a folder"):
        read_benchmark("kitti", tmp_path)


def test_gt_depth_keeps_the_official_readers_dtype(fake_data, tmp_path):
    """Sintel .dpt float32; 16-bit PNGs float64 value / divisor, exactly (the video-depth numerics
    follow the GT dtype); the multi-view benchmarks float32."""
    (sin,) = read_benchmark("sintel", fake_data)
    assert sin.depth(0).dtype == np.float32
    for name, divisor in (("bonn", 5000), ("tum", 5000), ("scannet", 1000)):
        (seq,) = read_benchmark(name, fake_data)
        d = seq.depth(0)
        raw = read_depth_png(seq.frames[0].depth, 1.0)
        assert d.dtype == np.float64 and np.array_equal(d, raw.astype(np.float64) / divisor), name
        assert d[raw == 0].max(initial=0) == 0
    assert read_benchmark("7scenes", fake_data)[0].depth(0).dtype == np.float32
    make_kitti(tmp_path, views=3)
    (kit,) = read_benchmark("kitti", tmp_path)
    assert kit.name == "2011_09_26_drive_0002_sync_02" and len(kit.frames) == 3 and kit.max_depth is None
    d = kit.depth(1)
    assert d.dtype == np.float64 and d.shape == (40, 128)
    np.testing.assert_array_equal(d, read_depth_png(kit.frames[1].depth, 1.0).astype(np.float64) / 256)
