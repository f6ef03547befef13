"""The procedural scenes: deterministic per seed, and the camera-pan option changes the rotations
only, as documented (positions kept, a constant turn rate about the world's vertical axis)."""

from __future__ import annotations

import math

import numpy as np

from datamodules.synthetic.scenes import SceneConfig, render_clip
from datamodules.synthetic.shards import SyntheticScenes


def test_the_same_seed_gives_the_same_clip_and_no_pan_is_the_default_scene():
    a, b = render_clip(11), render_clip(11, SceneConfig(pan_deg=0.0))
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_array_equal(a.c2w, b.c2w)
    assert "pan_deg" not in SyntheticScenes(2).settings()["scene"]  # shards rendered before the option stay reusable
    assert SyntheticScenes(2, pan_deg=5.0).settings()["scene"]["pan_deg"] == 5.0


def test_a_pan_turns_each_camera_about_the_vertical_by_a_constant_rate():
    for seed in range(6):
        still, panned = render_clip(seed), render_clip(seed, SceneConfig(pan_deg=10.0))
        np.testing.assert_allclose(panned.c2w[:, :3, 3], still.c2w[:, :3, 3], atol=1e-6)  # same centres
        np.testing.assert_array_equal(panned.depth[0], still.depth[0])  # frame 0 is not turned
        turns = [panned.c2w[i, :3, :3] @ still.c2w[i, :3, :3].T for i in range(len(still.c2w))]
        angles = [math.atan2(t[1, 0], t[0, 0]) for t in turns]
        for i, t in enumerate(turns):
            np.testing.assert_allclose(t[2], [0, 0, 1], atol=1e-6)  # about world z
            assert abs(angles[i] - i * angles[1]) < 1e-5
        assert 0 < abs(math.degrees(angles[1])) <= 10.0
        assert not np.array_equal(panned.images[-1], still.images[-1])
