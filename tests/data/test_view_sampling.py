"""View sampling: the official per-gap rules for every table entry, the fixed-interval and video
rates, block shuffles, short clips, consecutive evaluation views, the synthetic demo sampler drawn
exactly as before, and the converters' clip length."""

from __future__ import annotations

import math
from itertools import permutations

import numpy as np
import pytest

from datamodules.converters.base import Converter, get_converter
from datamodules.mix import DatasetSpec, EvalStream, MixDataModule
from datamodules.sampling import (
    DEFAULT,
    OFFICIAL_MAX_INTERVAL,
    POLICIES,
    ViewSampling,
    block_shuffle,
    draw_views,
    policy_for,
)
from datamodules.shards.format import ClipData
from gcut3r.errors import ConfigError

VIDEO_ENTRIES = sorted(OFFICIAL_MAX_INTERVAL)


def _clip(n, *, dataset="d", video=True, stride=4, scene="s", overlap=None):
    z = np.zeros((2, 2), np.float32)
    return ClipData(
        dataset,
        scene,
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


def _binomial_ok(hits: int, trials: int, p: float, sigmas: float = 4.0) -> bool:
    """|hits / trials - p| within ``sigmas`` binomial standard deviations."""
    return abs(hits / trials - p) <= sigmas * math.sqrt(p * (1 - p) / trials) + 1e-12


def _converter(name, root):
    return get_converter(name)(root)


def test_the_table_matches_the_converters_official_intervals():
    for name, interval in OFFICIAL_MAX_INTERVAL.items():
        cls = get_converter(name)
        assert cls.max_interval == interval, name
        assert cls.is_video and POLICIES[name].method == "per_gap", name
    for name in ("megadepth", "blendedmvs"):  # unordered sets: the co-visibility walk
        assert not get_converter(name).is_video
    assert policy_for("no-such-dataset") == DEFAULT == ViewSampling(None, 0.5, 0.5, 0)
    assert (POLICIES["scannet"].video_prob, POLICIES["scannet"].fix_interval_prob) == (0.6, 0.6)
    assert POLICIES["dl3dv"].block_shuffle == 25 and POLICIES["waymo"].scene_divisors == {"/4": 2}


@pytest.mark.parametrize("name", VIDEO_ENTRIES)
def test_per_gap_intervals_never_exceed_the_datasets_k(name, tmp_path):
    conv = _converter(name, tmp_path)
    k = conv.max_stride
    assert k == math.ceil(OFFICIAL_MAX_INTERVAL[name] / max(1, OFFICIAL_MAX_INTERVAL[name] // 8))
    scenes = ["seg/1", "seg/4"] if name == "waymo" else ["s"]
    for scene in scenes:
        limit = k // 2 if scene == "seg/4" else k
        clip = _clip(conv.clip_length, dataset=name, stride=k, scene=scene)
        largest = 0
        for seed in range(1500):
            draw = draw_views(clip, 4, np.random.default_rng(seed))
            idx = draw.indices
            assert len(idx) == 4 == len(set(idx)) and min(idx) >= 0 and max(idx) < len(clip)
            gaps = np.diff(sorted(idx))
            assert gaps.max() <= limit and max(idx) - min(idx) <= 3 * limit, (name, seed, idx)
            largest = max(largest, int(gaps.max()))
        assert largest == limit  # the full k is used


def test_gaps_vary_within_a_sample():
    clip = _clip(61, dataset="scannet", stride=10)
    varied = free = 0
    for seed in range(2000):
        draw = draw_views(clip, 4, np.random.default_rng(seed))
        if draw.ordered and not draw.fixed_interval and len(set(draw.indices)) == 4:
            free += 1
            varied += len(set(np.diff(draw.indices).tolist())) > 1
    assert free > 300 and varied / free > 0.9  # per-gap: 3 independent gaps, rarely all equal


@pytest.mark.parametrize("name", VIDEO_ENTRIES)
def test_fixed_interval_and_video_draws_follow_the_policy_probabilities(name):
    p = POLICIES[name]
    n_frames, trials = 61, 3000
    clip = _clip(n_frames, dataset=name, stride=8)
    consecutive_start = 1 / (n_frames - 3)  # the one start with exactly 3 frames after it
    fixed = video = 0
    for seed in range(trials):
        draw = draw_views(clip, 4, np.random.default_rng(10_000 + seed))
        fixed += draw.fixed_interval
        video += draw.ordered
        if draw.fixed_interval:
            assert len(set(np.diff(draw.indices).tolist())) == 1  # one interval for every gap
    p_fixed = p.video_prob * p.fix_interval_prob * (1 - consecutive_start)
    p_video = p.video_prob * (1 - consecutive_start) + consecutive_start
    assert _binomial_ok(fixed, trials, p_fixed), (name, fixed / trials, p_fixed)
    assert _binomial_ok(video, trials, p_video), (name, video / trials, p_video)


def test_non_video_draws_are_block_shuffled_permutations():
    positions = list(range(100, 140))
    rng = np.random.default_rng(0)
    out = block_shuffle(positions, rng, 16)
    for b in range(0, 40, 16):  # each block is a permutation of itself
        assert sorted(out[b : b + 16]) == positions[b : b + 16] and out[b : b + 16] != positions[b : b + 16]
    whole = block_shuffle(positions, rng, 0)
    assert sorted(whole) == positions and whole[:16] != sorted(whole[:16])
    # 4 views, blocks of 16: every order of the 4 positions, uniformly
    clip = _clip(61, dataset="scannet", stride=10)
    orders, trials = {}, 0
    for seed in range(6000):
        draw = draw_views(clip, 4, np.random.default_rng(seed))
        if not draw.ordered:
            trials += 1
            ranks = tuple(np.argsort(np.argsort(draw.indices)).tolist())
            orders[ranks] = orders.get(ranks, 0) + 1
    assert set(orders) == set(permutations(range(4)))
    assert all(_binomial_ok(c, trials, 1 / 24) for c in orders.values())
    assert _binomial_ok(trials, 6000, 0.4 * (1 - 1 / 58))  # scannet: video_prob 0.6


def test_long_sequences_shuffle_within_blocks():
    """32 views of DL3DV (blocks of 25) on a clip long enough that no position is dropped."""
    clip = _clip(4000, dataset="dl3dv", stride=10)
    checked = 0
    for seed in range(200):
        draw = draw_views(clip, 32, np.random.default_rng(seed))
        if draw.ordered or min(draw.indices) + 31 * 10 >= len(clip):  # a video, or the end was in reach
            continue
        chain = sorted(draw.indices)
        assert sorted(draw.indices[:25]) == chain[:25] and sorted(draw.indices[25:]) == chain[25:]
        assert draw.indices != chain
        checked += 1
    assert checked > 50


def test_short_clips_sample_with_replacement():
    ordered = 0
    for seed in range(400):
        draw = draw_views(_clip(2, dataset="scannet"), 4, np.random.default_rng(seed))
        assert len(draw.indices) == 4 and set(draw.indices) == {0, 1}  # every frame, then repeats
        if draw.ordered:
            ordered += 1
            assert draw.indices == sorted(draw.indices)
    assert _binomial_ok(ordered, 400, 0.6)
    assert draw_views(_clip(3, dataset="x"), 4, np.random.default_rng(0), ViewSampling(method="consecutive")).ordered


def test_the_consecutive_setting_gives_four_consecutive_views():
    clip = _clip(49, dataset="waymo", stride=8, scene="seg/1")
    by_flag = DatasetSpec("w", "unused", consecutive=True).sampling("waymo")
    by_interval = DatasetSpec("w", "unused", max_stride=1, video_prob=1.0).sampling("waymo")
    starts = set()
    for seed in range(300):
        for policy in (by_flag, by_interval):
            draw = draw_views(clip, 4, np.random.default_rng(seed), policy)
            s = draw.indices[0]
            assert draw.indices == [s, s + 1, s + 2, s + 3] and draw.ordered
            starts.add(s)
        assert draw_views(clip, 4, np.random.default_rng(seed), by_flag) == draw_views(
            clip, 4, np.random.default_rng(seed), by_flag
        )
    assert starts == set(range(46))  # every start can occur


def test_consecutive_evaluation_through_the_stream_is_deterministic(tmp_path):
    from datamodules.synthetic.shards import write_synthetic_shards

    write_synthetic_shards(tmp_path / "v", 3, samples_per_shard=2, frames=9, height=32, width=48, progress=False)
    dm = MixDataModule(
        [DatasetSpec("v", str(tmp_path / "v"))],
        val_datasets=[DatasetSpec("v", str(tmp_path / "v"), consecutive=True)],
        resolutions=[(48, 32)],
        batch_size=1,
        num_workers=0,
        num_views=4,
    )
    dm.setup("validate")

    def instances():
        stream = EvalStream(dm.specs["val"], dm.urls["val"], dm.cfg, 0, 1)
        return [[int(v["instance"][0]) for v in b.views] for b in stream]

    first = instances()
    assert len(first) == 3 and first == instances()
    for frames in first:
        assert frames == list(range(frames[0], frames[0] + 4))


def _old_sample_views(clip, num_views, rng, max_stride=None):
    """The sampler before per-gap intervals (datamodules/sampling.py of commit 2e4248e), verbatim logic."""
    n = len(clip)
    if n < num_views:
        return sorted(rng.choice(n, size=num_views, replace=True).tolist())
    if clip.is_video:
        k = max(1, min(max_stride or clip.max_stride, (n - 1) // max(1, num_views - 1)))
        stride = int(rng.integers(1, k + 1))
        start = int(rng.integers(0, n - (num_views - 1) * stride))
        return [start + i * stride for i in range(num_views)]
    if clip.overlap is None:
        return rng.choice(n, size=num_views, replace=False).tolist()
    walk = [int(rng.integers(n))]
    for _ in range(num_views - 1):
        weights = np.asarray(clip.overlap[walk[-1]], dtype=np.float64).copy()
        weights[walk] = 0
        if weights.sum() <= 0:
            weights = np.ones(n)
            weights[walk] = 0
        walk.append(int(rng.choice(n, p=weights / weights.sum())))
    return walk


def test_the_synthetic_policy_reproduces_the_old_sampler_draw_for_draw():
    overlap = np.random.default_rng(5).uniform(0, 1, (7, 7)).astype(np.float32)
    cases = [
        (_clip(8, dataset="synthetic", stride=2), 4, None),  # the demo: 8-frame clips, k = 2
        (_clip(8, dataset="synthetic", stride=2), 2, None),
        (_clip(24, dataset="synthetic", stride=5), 4, 3),  # a max_stride override
        (_clip(3, dataset="synthetic"), 4, None),  # too short: repeats
        (_clip(7, dataset="synthetic", video=False, overlap=overlap), 4, None),
        (_clip(7, dataset="synthetic", video=False), 3, None),
    ]
    for clip, views, override in cases:
        policy = DatasetSpec("synthetic", "unused", max_stride=override).sampling(clip.dataset)
        assert policy.method == "single_stride"
        for seed in range(300):
            old_rng, new_rng = np.random.default_rng(seed), np.random.default_rng(seed)
            assert draw_views(clip, views, new_rng, policy).indices == _old_sample_views(clip, views, old_rng, override)
            assert old_rng.bit_generator.state == new_rng.bit_generator.state  # later draws match too


def test_bad_overrides_name_the_dataset_entry():
    with pytest.raises(ConfigError, match=r"datasets\[0\] \(x\): view sampling: video_prob must be a probability"):
        MixDataModule([DatasetSpec("x", "y", video_prob=1.5)])
    with pytest.raises(ConfigError, match=r"val_datasets\[0\] \(v\): view sampling policy 'nope' is not one of"):
        MixDataModule([DatasetSpec("x", "y")], val_datasets=[DatasetSpec("v", "y", policy="nope")])
    with pytest.raises(ConfigError, match="block_shuffle must be an integer >= 0"):
        ViewSampling(block_shuffle=-1)


class _Fake(Converter):
    name = "fake"


@pytest.mark.parametrize(
    ("max_interval", "frame_step", "clip_length"),
    [(30, 3, 61), (25, 3, 55), (20, 2, 61), (8, 1, 49), (4, 1, 25), (3, 1, 24), (2, 1, 24)],
)
def test_default_clips_hold_four_views_at_the_full_reach(tmp_path, max_interval, frame_step, clip_length):
    conv = type("C", (_Fake,), {"max_interval": max_interval})(tmp_path)
    assert (conv.frame_step, conv.clip_length) == (frame_step, clip_length)
    assert type("C", (_Fake,), {"max_interval": max_interval})(tmp_path, clip_length=12).clip_length == 12
