"""Choosing the views of a training sample from a clip (the paper's appendix, CUT3R's loaders).

Units: positions and intervals count *stored* frames of a clip (a converter keeps every
``frame_step``-th frame of a video, so one stored interval is ``frame_step`` original frames).

Per-gap sampling (``method="per_gap"``, every dataset of the paper; the official sampler's rules):

1. a start s uniform among the clip's frames with at least ``n - 1`` frames after it; r = the
   frames after s (``remaining``);
2. if r == n - 1: the views are s .. s + n - 1 in order;
3. k_eff = min(k, 2 r // (n - 1)) (k = the policy's ``max_interval`` or the clip's ``max_stride``),
   and n - 1 gaps drawn independently and uniformly from 1..k_eff;
4. with probability ``video_prob`` the draw is a *video*: then, with probability
   ``fix_interval_prob``, all gaps are one interval drawn from 1..min(r // (n - 1), k_eff);
5. positions s + cumulative gaps past the clip's end are dropped and replaced by distinct unused
   positions drawn from s..end;
6. a video draw is sorted; any other draw is shuffled block-wise (``block_shuffle`` positions per
   block, 0 = the whole sequence; with 4 views and blocks of 16 this is a full permutation).

Every gap between time-sorted views is <= k (the replacements lie within k of the last kept view),
and a sample spans at most (n - 1) k stored frames.

Clips shorter than n frames (``sample with replacement``): every frame once plus n - N repeats
drawn with replacement, sorted for a video draw, block-shuffled otherwise.

Unordered sets (clips with ``is_video`` False, e.g. MegaDepth, BlendedMVS), in every method: a
random walk on the clip's co-visibility scores (each next frame drawn among the unvisited ones in
proportion to its overlap with the current one), or a random subset without overlap scores.

``method="consecutive"`` (evaluation, the paper's Table 3 "four consecutive views"): s .. s + n - 1.
``method="single_stride"`` (the synthetic demo's sampler, kept bit-identical): one stride drawn from
1..k (lowered so that the views fit), frames s, s + stride, ...

:data:`POLICIES` holds the official per-dataset settings, keyed by the clip's ``dataset`` name;
names not in it get :data:`DEFAULT` (the official defaults).

Not reproduced: the official loaders of ARKitScenes, ScanNet++ and Map-free draw part of their
samples (1/2, 3/10, 2/5) from precomputed image collections that the converters do not store;
here every sample of theirs is a per-gap draw. The official short-sequence branch (only reached
with ``allow_repeat``, which the 4-view training stage leaves off) is the simpler rule above.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from datamodules.shards.format import ClipData
from gcut3r.errors import ConfigError

Method = Literal["per_gap", "consecutive", "single_stride"]


@dataclass(frozen=True)
class ViewSampling:
    """One dataset's view-sampling policy (official CUT3R loader settings by default).

    Args:
        max_interval: Largest gap k between two time-consecutive views, in stored frames; None =
            the clip's ``max_stride`` (the dataset's official maximum interval / ``frame_step``,
            written into every shard by the converter).
        video_prob: Probability that a draw is a video (views sorted in time); other draws are
            block-shuffled.
        fix_interval_prob: Probability, given a video draw, that all gaps are one interval.
        block_shuffle: Block size (views) of the shuffle of non-video draws; 0 = shuffle the whole
            sequence (the official ``None``).
        method: ``per_gap`` (the official sampler), ``consecutive`` (start .. start + n - 1, sorted)
            or ``single_stride`` (one stride per sample; the synthetic demo's).
        scene_divisors: Clips whose scene name ends with a key use k // value (Waymo camera 4:
            ``{"/4": 2}``, the official half interval of that camera).
    """

    max_interval: int | None = None
    video_prob: float = 0.5
    fix_interval_prob: float = 0.5
    block_shuffle: int = 0
    method: Method = "per_gap"
    scene_divisors: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = "view sampling"
        if self.max_interval is not None and (not isinstance(self.max_interval, int) or self.max_interval < 1):
            raise ConfigError(f"{where}: max_interval must be an integer >= 1 or null, got {self.max_interval!r}")
        for name in ("video_prob", "fix_interval_prob"):
            value = getattr(self, name)
            if not 0.0 <= float(value) <= 1.0:
                raise ConfigError(f"{where}: {name} must be a probability in [0, 1], got {value!r}")
        if not isinstance(self.block_shuffle, int) or self.block_shuffle < 0:
            raise ConfigError(
                f"{where}: block_shuffle must be an integer >= 0 (0 = shuffle the whole sequence), "
                f"got {self.block_shuffle!r}"
            )
        if self.method not in ("per_gap", "consecutive", "single_stride"):
            raise ConfigError(
                f"{where}: method must be 'per_gap', 'consecutive' or 'single_stride', got {self.method!r}"
            )
        bad = {k: v for k, v in self.scene_divisors.items() if not isinstance(v, int) or v < 1}
        if bad:
            raise ConfigError(f"{where}: scene_divisors values must be integers >= 1, got {bad}")

    def stride_limit(self, clip: ClipData) -> int:
        """k for ``clip``: ``max_interval`` (or the clip's ``max_stride``) after ``scene_divisors``, >= 1."""
        k = self.max_interval or clip.max_stride
        for suffix, divisor in self.scene_divisors.items():
            if clip.scene.endswith(suffix):
                k //= divisor
        return max(1, int(k))

    def replace(self, **changes: object) -> ViewSampling:
        """A copy with the given fields changed (None values are ignored: "keep this one")."""
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})


#: The official defaults (``get_seq_from_start_id``'s keyword defaults): datasets not in POLICIES.
DEFAULT = ViewSampling()

#: The official loaders' per-dataset ``max_interval`` in original frames (converters store
#: ceil(value / frame_step) as each clip's ``max_stride``; documented here, checked by the tests).
OFFICIAL_MAX_INTERVAL: dict[str, int] = {
    "scannet": 30,
    "scannetpp": 3,
    "waymo": 8,
    "arkitscenes": 8,
    "mapfree": 30,
    "dl3dv": 20,
    "tartanair": 20,
    "hypersim": 4,
    "co3d": 25,
    "wildrgbd": 25,
}

#: Per-dataset policies (CUT3R's ``src/dust3r/datasets/<name>.py`` call of the sampler; the
#: training configs do not change them). max_interval None = the clip's max_stride.
POLICIES: dict[str, ViewSampling] = {
    "scannet": ViewSampling(video_prob=0.6, fix_interval_prob=0.6, block_shuffle=16),
    "scannetpp": ViewSampling(video_prob=0.8, fix_interval_prob=0.5, block_shuffle=16),
    "waymo": ViewSampling(video_prob=0.9, fix_interval_prob=0.9, block_shuffle=16, scene_divisors={"/4": 2}),
    "arkitscenes": ViewSampling(video_prob=0.8, fix_interval_prob=0.5, block_shuffle=16),
    "mapfree": ViewSampling(video_prob=0.8, fix_interval_prob=0.5, block_shuffle=16),
    "dl3dv": ViewSampling(video_prob=0.5, fix_interval_prob=0.5, block_shuffle=25),
    "tartanair": ViewSampling(video_prob=0.8, fix_interval_prob=0.8, block_shuffle=16),
    "hypersim": ViewSampling(video_prob=0.5, fix_interval_prob=0.5, block_shuffle=16),
    "co3d": ViewSampling(video_prob=0.5, fix_interval_prob=0.5, block_shuffle=0),
    "wildrgbd": ViewSampling(video_prob=0.5, fix_interval_prob=0.5, block_shuffle=0),
    # unordered sets (is_video False): the co-visibility walk / random subset, fields unused
    "megadepth": ViewSampling(),
    "blendedmvs": ViewSampling(),
    # the procedural demo data: the earlier single-stride sampler (the README's demo numbers)
    "synthetic": ViewSampling(method="single_stride"),
}


def policy_for(dataset: str, table: str | None = None) -> ViewSampling:
    """The policy of clips named ``dataset`` (``table``, when given, picks another table entry).

    Raises:
        ConfigError: ``table`` is not a key of :data:`POLICIES`.
    """
    if table is not None:
        if table not in POLICIES:
            raise ConfigError(f"view sampling policy {table!r} is not one of {', '.join(sorted(POLICIES))}")
        return POLICIES[table]
    return POLICIES.get(dataset, DEFAULT)


@dataclass(frozen=True)
class ViewDraw:
    """The views of one sample.

    Attributes:
        indices: ``num_views`` frame indices into the clip, in view order.
        ordered: The views are in time order (a video draw; the views' ``is_video``).
        fixed_interval: All gaps were one drawn interval (per-gap video draws only).
    """

    indices: list[int]
    ordered: bool
    fixed_interval: bool = False


def block_shuffle(positions: list[int], rng: np.random.Generator, block: int) -> list[int]:
    """``positions`` permuted within consecutive blocks of ``block`` entries (0: one block)."""
    size = block or max(1, len(positions))
    out: list[int] = []
    for i in range(0, len(positions), size):
        out += rng.permutation(positions[i : i + size]).tolist()
    return [int(p) for p in out]


def _with_repeats(n: int, num_views: int, rng: np.random.Generator, policy: ViewSampling, video: bool) -> ViewDraw:
    """A clip of n < num_views frames: every frame once, the rest drawn with replacement."""
    pos = list(range(n)) + rng.choice(n, size=num_views - n, replace=True).tolist()
    ordered = video and (policy.method == "consecutive" or rng.random() < policy.video_prob)
    return ViewDraw(sorted(pos) if ordered else block_shuffle(pos, rng, policy.block_shuffle), ordered)


def _per_gap(n: int, num_views: int, k: int, rng: np.random.Generator, policy: ViewSampling) -> ViewDraw:
    start = int(rng.integers(0, n - num_views + 1))
    remaining = n - 1 - start
    if remaining == num_views - 1:
        return ViewDraw(list(range(start, n)), True)
    k_eff = max(1, min(k, 2 * remaining // (num_views - 1)))
    gaps = rng.integers(1, k_eff + 1, size=num_views - 1)
    video = bool(rng.random() < policy.video_prob)
    fixed = video and bool(rng.random() < policy.fix_interval_prob)
    if fixed:
        top = max(1, min(remaining // (num_views - 1), k_eff))
        gaps = np.full(num_views - 1, rng.integers(1, top + 1))
    pos = [int(p) for p in start + np.concatenate([[0], np.cumsum(gaps)]) if p < n]
    if len(pos) < num_views:
        taken = set(pos)
        free = [p for p in range(start, n) if p not in taken]
        pos += [int(p) for p in rng.choice(free, size=num_views - len(pos), replace=False)]
    return ViewDraw(sorted(pos) if video else block_shuffle(pos, rng, policy.block_shuffle), video, fixed)


def _single_stride(clip: ClipData, num_views: int, rng: np.random.Generator, k: int) -> ViewDraw:
    n = len(clip)
    k = max(1, min(k, (n - 1) // max(1, num_views - 1)))
    stride = int(rng.integers(1, k + 1))
    start = int(rng.integers(0, n - (num_views - 1) * stride))
    return ViewDraw([start + i * stride for i in range(num_views)], True)


def _walk(clip: ClipData, num_views: int, rng: np.random.Generator) -> ViewDraw:
    n = len(clip)
    if clip.overlap is None:
        return ViewDraw(rng.choice(n, size=num_views, replace=False).tolist(), False)
    walk = [int(rng.integers(n))]
    for _ in range(num_views - 1):
        weights = np.asarray(clip.overlap[walk[-1]], dtype=np.float64).copy()
        weights[walk] = 0
        if weights.sum() <= 0:
            weights = np.ones(n)
            weights[walk] = 0
        walk.append(int(rng.choice(n, p=weights / weights.sum())))
    return ViewDraw(walk, False)


def draw_views(
    clip: ClipData, num_views: int, rng: np.random.Generator, policy: ViewSampling | None = None
) -> ViewDraw:
    """The views of one sample of ``clip`` (see the module docstring).

    Args:
        clip: The clip (only its length, ``is_video``, ``overlap``, ``max_stride`` and ``scene``
            are read; frames are not decoded).
        num_views: Views per sample (>= 1).
        rng: The generator (the whole draw is a function of its state).
        policy: The sampling policy; None = :func:`policy_for` of the clip's dataset.
    """
    if num_views < 1:
        raise ConfigError(f"num_views must be >= 1, got {num_views}")
    policy = policy or policy_for(clip.dataset)
    n = len(clip)
    if policy.method == "single_stride":  # the earlier sampler, draw for draw
        if n < num_views:
            return ViewDraw(sorted(rng.choice(n, size=num_views, replace=True).tolist()), clip.is_video)
        return (
            _single_stride(clip, num_views, rng, policy.stride_limit(clip))
            if clip.is_video
            else _walk(clip, num_views, rng)
        )
    if n < num_views:
        return _with_repeats(n, num_views, rng, policy, clip.is_video)
    if not clip.is_video:
        return _walk(clip, num_views, rng)
    if policy.method == "consecutive" or num_views == 1:
        start = int(rng.integers(0, n - num_views + 1))
        return ViewDraw(list(range(start, start + num_views)), True)
    return _per_gap(n, num_views, policy.stride_limit(clip), rng, policy)


def sample_views(
    clip: ClipData, num_views: int, rng: np.random.Generator, policy: ViewSampling | None = None
) -> list[int]:
    """Frame indices (length ``num_views``) into ``clip``: :func:`draw_views`'s ``indices``."""
    return draw_views(clip, num_views, rng, policy).indices
