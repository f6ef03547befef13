"""The point-cloud filters on synthetic scenes with known edges, masks and confidences."""

from __future__ import annotations

import numpy as np
import pytest

from gcut3r.errors import ConfigError
from gcut3r.inference.filters import (
    CloudFilter,
    cloud_selection,
    depth_jumps,
    grazing,
    percentile_keep,
    pixel_mask,
    voxel_keep,
)


def _backproject(depth: np.ndarray, f: float = 50.0) -> np.ndarray:
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    x = (u - (w - 1) / 2) / f * depth
    y = (v - (h - 1) / 2) / f * depth
    return np.stack([x, y, depth], axis=-1)


def _box_scene(h: int = 40, w: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """A wall at 4 m with a box face at 2 m over rows 10..24, columns 20..39; (depth, box mask)."""
    depth = np.full((h, w), 4.0)
    box = np.zeros((h, w), bool)
    box[10:25, 20:40] = True
    depth[box] = 2.0
    return depth, box


def test_depth_jumps_flag_exactly_the_pixels_on_both_sides_of_the_edge():
    depth, box = _box_scene()
    flagged = depth_jumps(depth, 0.1)
    # the boundary by definition: a 4-neighbour on the other side of the box outline
    other = np.zeros_like(box)
    for axis in (0, 1):
        for shift in (1, -1):
            other |= np.roll(box, shift, axis=axis) != box
    border = np.zeros_like(box)
    border[[0, -1], :] = border[:, [0, -1]] = True
    expected = other & ~(border & ~box)  # np.roll wraps; the box does not touch the image border
    assert np.array_equal(flagged, expected)
    assert flagged.sum() == (2 * 15 + 2 * 20 - 4) + (2 * 15 + 2 * 20)  # the box's inner ring + the wall's 4-ring
    assert not depth_jumps(depth, 1.5).any()  # a jump of 2 m over 2 m is 100 %: below 150 %
    # invalid pixels are neither flagged nor neighbours
    holes = depth.copy()
    holes[:, :10] = 0
    assert not depth_jumps(holes, 0.1)[:, :11].any()


def test_grazing_flags_a_steep_plane_and_not_a_facing_one():
    facing = _backproject(np.full((30, 40), 3.0))
    assert not grazing(facing, 80.0).any()
    # the plane z = 3 + tan(86 deg) x, seen by a long-focal camera (rays within 0.6 deg of the axis)
    h, w, f = 30, 40, 2000.0
    u = np.arange(w) - (w - 1) / 2
    z = 3.0 / (1 - np.tan(np.radians(86.0)) * u / f)
    steep = _backproject(np.tile(z, (h, 1)), f)
    assert grazing(steep, 80.0).all()
    assert not grazing(steep, 87.0).any()


def test_pixel_mask_applies_confidence_user_mask_and_edges_and_counts_each_once():
    depth, box = _box_scene()
    pts = _backproject(depth)
    conf = np.full(depth.shape, 3.0)
    conf[0, :] = 1.2  # below the default threshold 1.5
    pts[1, 0] = np.nan
    user = np.ones_like(box)
    user[:, :5] = False  # "sky" on the left
    cfg = CloudFilter(edge_depth_jump=0.1)
    keep, removed = pixel_mask(pts, conf, cfg, points_self=pts, depth=depth, user_mask=user)
    assert not keep[:, :5].any() and not keep[0].any() and not keep[1, 0]
    assert not (keep & depth_jumps(depth, 0.1)).any()
    base = np.isfinite(pts).all(-1) & (conf > 1.5)
    assert removed["masked"] == int((base & ~user).sum())
    assert removed["depth_edge"] == int((base & user & depth_jumps(depth, 0.1)).sum())
    assert keep.sum() == base.sum() - removed["masked"] - removed["depth_edge"]


@pytest.mark.parametrize("n,percentile", [(1000, 25.0), (999, 10.0), (7, 50.0), (10, 0.0)])
def test_percentile_keeps_exactly_the_stated_share(n, percentile):
    conf = np.random.default_rng(0).uniform(1, 5, n)
    conf[:3] = 2.0  # ties are resolved by order
    keep = percentile_keep(conf, percentile)
    assert keep.sum() == n - int(np.floor(n * percentile / 100))
    if 0 < keep.sum() < n:
        assert conf[keep].min() >= conf[~keep].max()


def test_voxel_filter_keeps_at_most_one_point_per_voxel_deterministically():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1, 1, (5000, 3))
    conf = rng.uniform(1, 3, 5000)
    idx = voxel_keep(pts, conf, 0.25)
    cells = np.floor(pts[idx] / 0.25).astype(int)
    assert len(np.unique(cells, axis=0)) == len(idx) == len(np.unique(np.floor(pts / 0.25).astype(int), axis=0))
    assert np.array_equal(idx, voxel_keep(pts.copy(), conf.copy(), 0.25))
    # the most confident point of its voxel
    all_cells = np.floor(pts / 0.25).astype(int)
    for i in idx[:50]:
        same = (all_cells == all_cells[i]).all(1)
        assert conf[i] == conf[same].max()


def test_cloud_selection_runs_percentile_then_voxel_then_cap():
    rng = np.random.default_rng(2)
    pts = rng.uniform(0, 1, (2000, 3))
    conf = rng.uniform(1, 3, 2000)
    idx, removed = cloud_selection(pts, conf, CloudFilter(conf_percentile=50, voxel_size=0.2, max_points=40))
    assert removed["conf_percentile"] == 1000 and len(idx) == 40
    assert removed["voxel"] == 1000 - len(
        voxel_keep(pts[percentile_keep(conf, 50)], conf[percentile_keep(conf, 50)], 0.2)
    )
    assert np.all(np.diff(idx) > 0) and conf[idx].min() >= np.median(conf) - 1e-12


def test_cloud_selection_without_whole_cloud_filters_allocates_only_the_cap():
    """A 50-million-point cloud (as a long capture's memory-mapped one; here a broadcast view of no
    memory): the selection allocates the capped indices only, not an index per point."""
    import tracemalloc

    n = 50_000_000
    pts = np.broadcast_to(np.zeros(3, np.float32), (n, 3))
    conf = np.broadcast_to(np.float32(2.0), (n,))
    tracemalloc.start()
    idx, removed = cloud_selection(pts, conf, CloudFilter(max_points=1000))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(idx) == 1000 and idx[0] == 0 and idx[-1] == n - 1 and removed == {"max_points": n - 1000}
    assert peak < 1_000_000, peak  # an index per point would be 400 MB
    small, removed = cloud_selection(pts[:10], conf[:10], CloudFilter(max_points=1000))
    assert small.tolist() == list(range(10)) and removed == {"max_points": 0}


@pytest.mark.parametrize(
    "kw,text",
    [
        ({"conf_percentile": 100}, "conf_percentile"),
        ({"edge_depth_jump": 0}, "edge_depth_jump"),
        ({"edge_normal_deg": 95}, "edge_normal_deg"),
        ({"voxel_size": -1}, "voxel_size"),
    ],
)
def test_bad_settings_name_the_option(kw, text):
    with pytest.raises(ConfigError, match=text):
        CloudFilter(**kw)
