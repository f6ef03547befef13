"""Crop/resize keeps the geometry consistent; jitter is drawn per sequence; view strides
(the single-stride sampler; the per-gap rules are in ``test_view_sampling.py``)."""

from __future__ import annotations

import numpy as np

from datamodules.augment import JitterParams, crop_resize
from datamodules.sampling import POLICIES, sample_views
from datamodules.shards.format import ClipData


def test_crop_resize_moves_pixels_with_the_intrinsics():
    """A 3-D point projects through the new K onto the pixel where its depth went."""
    h, w = 60, 80
    K = np.array([[70.0, 0, 37.0], [0, 72.0, 31.0], [0, 0, 1]])
    depth = np.zeros((h, w), np.float32)
    u, v = 50, 20
    depth[v - 3 : v + 4, u - 3 : u + 4] = 3.0  # a 7 x 7 blob around (u, v)
    image = np.zeros((h, w, 3), np.uint8)
    X = np.linalg.inv(K) @ np.array([u, v, 1.0]) * 3.0
    for target, enlarge in (((48, 32), 0), ((32, 48), 7), ((96, 64), 3)):
        _, d2, _, K2 = crop_resize(image, depth, np.zeros((h, w), bool), K, target, enlarge)
        assert d2.shape == (target[1], target[0])
        p = K2.astype(np.float64) @ X
        pu, pv = p[0] / p[2], p[1] / p[2]
        hits = np.argwhere(d2 == 3.0)  # nearest-neighbour resize: the depth value survives
        assert len(hits) >= 1
        assert abs(hits[:, 1].mean() - pu) <= 1.0 and abs(hits[:, 0].mean() - pv) <= 1.0
        assert set(np.unique(d2)) <= {0.0, 3.0}


def test_principal_point_is_centred_after_the_crop():
    K = np.array([[50.0, 0, 30.0], [0, 50.0, 20.0], [0, 0, 1]])  # off-centre principal point
    _, _, _, K2 = crop_resize(
        np.zeros((50, 90, 3), np.uint8), np.ones((50, 90), np.float32), np.zeros((50, 90), bool), K, (32, 32)
    )
    assert abs(K2[0, 2] - 15.5) < 0.75 and abs(K2[1, 2] - 15.5) < 0.75


def test_jitter_is_one_draw_per_sequence():
    rng = np.random.default_rng(0)
    params = JitterParams.draw(rng)
    img = np.random.default_rng(1).integers(0, 256, (8, 8, 3), dtype=np.uint8)
    assert np.array_equal(params.apply(img), params.apply(img))
    assert 0.5 <= params.brightness <= 1.5 and abs(params.hue) <= 0.1
    assert not np.array_equal(JitterParams(brightness=1.3).apply(img), img)
    assert np.array_equal(JitterParams().apply(img), img)


def _clip(n, video=True, overlap=None, stride=4):
    z = np.zeros((2, 2), np.float32)
    return ClipData(
        "d",
        "s",
        "c",
        [np.zeros((2, 2, 3), np.uint8)] * n,
        [z] * n,
        np.zeros((n, 3, 3)),
        np.zeros((n, 4, 4)),
        [str(i) for i in range(n)],
        True,
        video,
        overlap=overlap,
        max_stride=stride,
    )


def test_single_stride_views_use_strides_up_to_the_maximum():
    rng = np.random.default_rng(0)
    strides = set()
    single = POLICIES["synthetic"]
    for _ in range(300):
        idx = sample_views(_clip(24), 4, rng, single)
        diffs = np.diff(idx)
        assert len(set(diffs)) == 1 and 1 <= diffs[0] <= 4 and idx[-1] < 24
        strides.add(int(diffs[0]))
    assert strides == {1, 2, 3, 4}
    short = sample_views(_clip(2), 4, rng, single)
    assert len(short) == 4 and short == sorted(short)


def test_unordered_sets_walk_the_overlap():
    n = 6
    overlap = np.zeros((n, n), np.float32)
    for i in range(n - 1):  # a chain: only neighbours overlap
        overlap[i, i + 1] = overlap[i + 1, i] = 1
    rng = np.random.default_rng(0)
    for _ in range(50):
        walk = sample_views(_clip(n, video=False, overlap=overlap), 3, rng)
        assert len(set(walk)) == 3
        for k in range(1, 3):  # each step goes to an unvisited neighbour when one exists
            free = [j for j in (walk[k - 1] - 1, walk[k - 1] + 1) if 0 <= j < n and j not in walk[:k]]
            if free:
                assert walk[k] in free
    assert len(sample_views(_clip(n, video=False), 4, rng)) == 4
