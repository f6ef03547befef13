"""The mix datamodule: WebDataset shards of several datasets streamed as one weighted mix.

Training (per rank r of R, DataLoader worker w of W): an endless stream. Each dataset's shards are
drawn with replacement by a generator seeded with (seed, r, w, start), read sequentially, passed
through a shuffle buffer; for every sample a dataset is drawn with probability proportional to
``samples_per_epoch x weight``. Each worker builds whole batches at one resolution drawn per batch
from ``resolutions`` (the first half twice as likely, as the official training), samples
``num_views`` frames per clip with the clip's dataset policy (``datamodules/sampling.py``: the
official per-gap intervals; :class:`DatasetSpec` overrides), decodes only those frames (clips are
opened with :func:`~datamodules.shards.format.open_clip`, so the shuffle buffer holds encoded
bytes), crops and resizes them with the intrinsics updated and applies one colour jitter per clip
(``datamodules/augment.py``). Rank and world size come from the trainer, never from the
environment, so the split also holds under ``ddp_spawn``. An epoch is ``sum(samples_per_epoch)``
samples over all ranks.

Validation / test: every sample exactly once across all ranks and workers (each reads the shards
in order and keeps the samples whose running index is its own modulo R x W), at one resolution,
with deterministic view sampling (a generator seeded by (seed, clip name): the same views in every
run, on every rank layout), so uneven shard counts neither duplicate samples nor hang. A spec with
``consecutive: true`` evaluates views s, s + 1, ..., s + n - 1 (the paper's Table 3).

Unreadable shards, samples with missing fields and sampled frames whose pixels do not decode are
skipped and counted; the counts travel beside the views (:class:`gcut3r.train.batch.ViewBatch`)
and the LightningModule logs them.
"""

from __future__ import annotations

import hashlib
import random
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import braceexpand
import lightning.pytorch as pl
import numpy as np
import torch
from torch.utils.data import DataLoader, IterableDataset, default_collate, get_worker_info

from datamodules.augment import RESOLUTIONS_512, JitterParams, crop_resize
from datamodules.sampling import ViewSampling, draw_views, policy_for
from datamodules.shards.format import ClipData, SampleError, open_clip
from datamodules.shards.reader import iter_samples
from datamodules.shards.writer import read_index, verify_index
from datamodules.views import draw_view_inputs, make_views
from gcut3r.errors import ConfigError, InputError, MissingFileError
from gcut3r.train.batch import ViewBatch


@dataclass
class DatasetSpec:
    """One dataset of the mix.

    Args:
        name: Dataset name (for logs).
        urls: A shard directory with ``index.json``, a brace pattern (``dir/x-{000000..000099}.tar``,
            ``s3://bucket/x-{...}.tar`` via ``pipe:aws s3 cp ... -``, ``gs://`` via ``pipe:gsutil cat ...``)
            or a list of those.
        samples_per_epoch: Samples of this dataset per epoch (paper: 10,000).
        weight: Extra sampling weight (the mix draws in proportion to samples_per_epoch x weight).
        max_stride: Largest gap k between time-consecutive views, in stored frames (the policy's
            ``max_interval``); null = the policy's, i.e. the clips' ``max_stride`` (the dataset's
            official maximum interval / the converter's frame_step).
        verify: Also compare every shard's SHA-256 with ``index.json`` at ``setup()`` (reads every
            byte once; sizes, names and presence are always checked).
        policy: Entry of ``datamodules.sampling.POLICIES`` to sample with (e.g. ``scannet``,
            ``synthetic`` for the single-stride demo sampler); null = the entry of the clips'
            ``dataset`` name, or the official defaults for names not in the table.
        video_prob: Override the probability of a video draw (views in time order; else
            block-shuffled), in [0, 1].
        fix_interval_prob: Override the probability that a video draw uses one interval for all gaps.
        block_shuffle: Override the block size of the shuffle of non-video draws (0 = the whole sequence).
        consecutive: Views s, s + 1, ..., s + n - 1 in order with s drawn per clip (for validation /
            test: the paper's Table 3 "four consecutive views" on held-out Waymo and ScanNet++);
            overrides the interval settings. Same as ``max_stride: 1`` with ``video_prob: 1``.
    """

    name: str
    urls: str | list[str]
    samples_per_epoch: int = 10_000
    weight: float = 1.0
    max_stride: int | None = None
    verify: bool = False
    policy: str | None = None
    video_prob: float | None = None
    fix_interval_prob: float | None = None
    block_shuffle: int | None = None
    consecutive: bool = False

    def sampling(self, dataset: str) -> ViewSampling:
        """The view-sampling policy of this spec's clips named ``dataset`` (table entry + overrides).

        Raises:
            ConfigError: an unknown ``policy`` or an override out of range (naming it).
        """
        out = policy_for(dataset, self.policy).replace(
            max_interval=self.max_stride,
            video_prob=self.video_prob,
            fix_interval_prob=self.fix_interval_prob,
            block_shuffle=self.block_shuffle,
        )
        return out.replace(method="consecutive") if self.consecutive else out


_HOW_TO_WRITE = (
    "write shards with `gcut3r shards convert`; for recipes/demo.yaml run `gcut3r demo` once "
    "or `gcut3r shards synthetic` (see the recipe's header)"
)


def resolve_urls(spec: DatasetSpec, key: str) -> list[str]:
    """Shard URLs of a spec; local paths must exist (the error names ``key``)."""
    items = [spec.urls] if isinstance(spec.urls, str) else list(spec.urls)
    out: list[str] = []
    for item in items:
        path = Path(item)
        if "://" not in item and not item.startswith("pipe:") and "{" not in item:
            if path.is_dir():
                index = read_index(path)
                if index is None:
                    raise MissingFileError(f"{key}: {item} has no index.json ({_HOW_TO_WRITE})")
                problems = verify_index(path, checksums=spec.verify)
                if problems:
                    raise InputError(
                        f"{key}: {item}: {problems[0]}"
                        + (f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else "")
                        + "; run `gcut3r shards info --verify` on it, rewrite the shards if needed"
                    )
                out += [str(path / s["file"]) for s in index["shards"]]
                continue
            if not path.is_file():
                raise MissingFileError(f"{key}: {item} does not exist ({_HOW_TO_WRITE})")
            out.append(item)
            continue
        expanded = list(braceexpand.braceexpand(item))
        for e in expanded:
            if "://" not in e and not e.startswith("pipe:") and not Path(e).is_file():
                raise MissingFileError(f"{key}: {e} does not exist")
        out += expanded
    if not out:
        raise MissingFileError(f"{key}: no shards")
    return out


def _seed(*parts: Any) -> int:
    return int.from_bytes(hashlib.blake2b(repr(parts).encode(), digest_size=8).digest(), "little")


class _Counter:
    """Skipped samples of one worker's stream, and the first few reasons (for the messages)."""

    def __init__(self) -> None:
        self.skipped = 0
        self.reasons: list[str] = []

    def skip(self, exn: BaseException) -> None:
        self.skipped += 1
        if len(self.reasons) < 3:
            self.reasons.append(f"{type(exn).__name__}: {exn}")


def _samples(urls: list[str], counter: _Counter) -> Iterator[dict[str, bytes]]:
    """Raw samples of the given shards in order (:func:`~datamodules.shards.reader.iter_samples`:
    compressed shards and oversized members are refused), skipping and counting unreadable parts."""
    for url in urls:
        yield from iter_samples(url, counter.skip)


def _decode(sample: dict[str, bytes], counter: _Counter) -> ClipData | None:
    """The clip of a sample with its frames decoded on access, or None (counted) when its header
    checks fail."""
    try:
        return open_clip(sample)
    except (SampleError, KeyError, ValueError, OSError) as err:
        counter.skip(err)
        return None


def views_from_clip(
    clip: ClipData,
    rng: np.random.Generator,
    num_views: int,
    resolution: tuple[int, int],
    aug_crop: int,
    jitter: bool,
    sampling: ViewSampling | None = None,
    ray_map_views: tuple[float, float, float] | None = None,
) -> list[dict[str, Any]]:
    """Training views of one clip at ``resolution`` (W, H); only the sampled frames are decoded.

    Args:
        sampling: The view-sampling policy (None: the table entry of ``clip.dataset``).
        ray_map_views: Probabilities of image only / ray map only / both for the views after the
            first (:func:`datamodules.views.draw_view_inputs`); None: images only.

    Raises:
        SampleError: a sampled frame does not decode (callers skip and count the clip).
    """
    draw = draw_views(clip, num_views, rng, sampling)
    idx = draw.indices
    params = JitterParams.draw(rng) if jitter else None
    images, depth, sky, Ks = [], [], [], []
    for i in idx:
        d0 = clip.depth[i]
        s = clip.sky[i] if clip.sky is not None else np.zeros(d0.shape, bool)
        enlarge = int(rng.integers(0, aug_crop)) if aug_crop > 0 else 0
        img, d, s2, K = crop_resize(clip.images[i], d0, s, clip.intrinsics[i], resolution, enlarge)
        images.append(params.apply(img) if params is not None else img)
        depth.append(d)
        sky.append(s2)
        Ks.append(K)
    return make_views(
        np.stack(images),
        np.stack(depth),
        np.stack(Ks),
        clip.c2w[idx],
        np.stack(sky),
        is_metric=clip.is_metric,
        is_video=draw.ordered,
        dataset=clip.dataset,
        label=clip.clip,
        instances=[clip.frame_ids[i] for i in idx],
        inputs=None if ray_map_views is None else draw_view_inputs(len(idx), clip.is_metric, ray_map_views, rng),
    )


#: Clips of one dataset in a row whose sampled frames fail to decode before training stops.
_MAX_BAD_CLIPS = 100


class _Policies:
    """``specs[d].sampling(dataset)``, built once per (d, dataset) name."""

    def __init__(self, specs: list[DatasetSpec]) -> None:
        self.specs, self.cache = specs, {}

    def __call__(self, d: int, dataset: str) -> ViewSampling:
        if (d, dataset) not in self.cache:
            self.cache[d, dataset] = self.specs[d].sampling(dataset)
        return self.cache[d, dataset]


def _with_stats(views: list[dict[str, Any]], worker: int, counter: _Counter) -> ViewBatch:
    return ViewBatch(views, torch.tensor([worker, counter.skipped]), list(counter.reasons))


class MixStream(IterableDataset):
    """Endless training batches of the weighted mix (see the module docstring)."""

    def __init__(
        self, specs: list[DatasetSpec], urls: list[list[str]], cfg: dict[str, Any], rank: int, world: int
    ) -> None:
        self.specs, self.urls, self.cfg = specs, urls, cfg
        self.rank, self.world = rank, world
        self.start = 0
        self.start_fn = None
        self.policies = _Policies(specs)
        weights = np.array([s.samples_per_epoch * s.weight for s in specs], dtype=np.float64)
        self.probs = weights / weights.sum()

    def __len__(self) -> int:
        total = sum(s.samples_per_epoch for s in self.specs)
        return max(1, total // (self.cfg["batch_size"] * self.world))

    def _dataset_iter(self, d: int, rng: random.Random, counter: _Counter) -> Iterator[ClipData]:
        buffer: list[ClipData] = []
        size = self.cfg["shuffle_buffer"]
        decoded, tried = 0, set()
        while True:
            url = rng.choice(self.urls[d])
            for sample in _samples([url], counter):
                clip = _decode(sample, counter)
                if clip is None:
                    continue
                decoded += 1
                buffer.append(clip)
                if len(buffer) >= size:
                    yield buffer.pop(rng.randrange(len(buffer)))
            tried.add(url)
            if not decoded and len(tried) == len(set(self.urls[d])):
                spec = self.specs[d]
                raise InputError(
                    f"dataset {spec.name!r} ({spec.urls}): no sample of its {len(tried)} shards decodes (first problems: "
                    f"{'; '.join(counter.reasons) or 'empty shards'}); rewrite the shards with `gcut3r shards convert`"
                )

    def __iter__(self) -> Iterator[ViewBatch]:
        info = get_worker_info()
        wid = info.id if info is not None else 0
        seed = _seed(self.cfg["seed"], self.rank, wid, self.start)
        nrng = np.random.default_rng(seed)
        counter = _Counter()
        streams = [self._dataset_iter(d, random.Random(_seed(seed, d)), counter) for d in range(len(self.specs))]
        resolutions = self.cfg["resolutions"]
        half = max(1, len(resolutions) // 2)
        res_w = (
            np.array([2.0 if i < half else 1.0 for i in range(len(resolutions))])
            if len(resolutions) > 1
            else np.ones(1)
        )
        res_w = res_w / res_w.sum()
        while True:
            res = tuple(resolutions[int(nrng.choice(len(resolutions), p=res_w))])
            items = []
            for _ in range(self.cfg["batch_size"]):
                d = int(nrng.choice(len(self.specs), p=self.probs))
                items.append(self._views(d, streams[d], nrng, res, counter))
            yield _with_stats(default_collate(items), wid, counter)

    def _views(
        self, d: int, stream: Iterator[ClipData], rng: np.random.Generator, res: tuple[int, int], counter: _Counter
    ) -> list[dict[str, Any]]:
        """The views of the next clip of dataset ``d`` whose sampled frames decode (others are counted)."""
        for _ in range(_MAX_BAD_CLIPS):
            clip = next(stream)
            try:
                return views_from_clip(
                    clip,
                    rng,
                    self.cfg["num_views"],
                    res,
                    self.cfg["aug_crop"],
                    self.cfg["color_jitter"],
                    self.policies(d, clip.dataset),
                    self.cfg["ray_map_views"],
                )
            except SampleError as err:
                counter.skip(err)
        spec = self.specs[d]
        raise InputError(
            f"dataset {spec.name!r} ({spec.urls}): the sampled frames of {_MAX_BAD_CLIPS} clips in a row do not decode "
            f"(first problems: {'; '.join(counter.reasons)}); rewrite the shards with `gcut3r shards convert`"
        )


class EvalStream(IterableDataset):
    """Every sample of the given shards exactly once across ranks x workers, in fixed-size batches."""

    def __init__(
        self, specs: list[DatasetSpec], urls: list[list[str]], cfg: dict[str, Any], rank: int, world: int
    ) -> None:
        self.specs, self.urls, self.cfg = specs, urls, cfg
        self.rank, self.world = rank, world

    def __iter__(self) -> Iterator[ViewBatch]:
        info = get_worker_info()
        wid, workers = (info.id, info.num_workers) if info is not None else (0, 1)
        slot, slots = self.rank * workers + wid, self.world * workers
        counter = _Counter()
        policies = _Policies(self.specs)
        items, running, reported = [], 0, 0
        for d in range(len(self.specs)):
            for sample in _samples(self.urls[d], counter):
                mine = running % slots == slot
                running += 1
                if not mine:
                    continue
                clip = _decode(sample, counter)
                if clip is None:
                    continue
                rng = np.random.default_rng(_seed(self.cfg["seed"], clip.clip))
                try:
                    items.append(
                        views_from_clip(
                            clip,
                            rng,
                            self.cfg["num_views"],
                            self.cfg["val_resolution"],
                            0,
                            False,
                            policies(d, clip.dataset),
                        )
                    )
                except SampleError as err:
                    counter.skip(err)
                    continue
                if len(items) == self.cfg["batch_size"]:
                    yield _with_stats(default_collate(items), wid, counter)
                    reported, items = counter.skipped, []
        if items:
            yield _with_stats(default_collate(items), wid, counter)
        elif counter.skipped > reported:
            yield _with_stats([], wid, counter)  # skips after the last batch still reach the counts


class _StreamLoader(DataLoader):
    """Re-reads the training stream's start position from the trainer when an iterator starts."""

    def __iter__(self):
        if getattr(self.dataset, "start_fn", None) is not None:
            self.dataset.start = self.dataset.start_fn()
        return super().__iter__()


class MixDataModule(pl.LightningDataModule):
    """The weighted mix of shard datasets (the paper: 12 datasets x 10k samples per epoch).

    Args:
        datasets: Training datasets (see :class:`DatasetSpec`).
        val_datasets: Validation datasets (each sample once per validation run), or None.
        test_datasets: Test datasets, or None.
        num_views: Views per sample (paper: 4).
        resolutions: Training (W, H) resolutions, one per batch (default: the official 512 list).
        val_resolution: (W, H) for validation and test (default: the first training resolution).
        aug_crop: Random enlargement (pixels) before the final crop (official 16).
        color_jitter: One brightness/contrast/saturation 0.5, hue 0.1 draw per sequence.
        batch_size: Samples per batch and rank.
        num_workers: DataLoader workers per rank.
        shuffle_buffer: Clips held per dataset and worker for shuffling.
        seed: Base seed of shard choice, mixing, view sampling and augmentation.
        ray_map_views: In training only, the probabilities (image only, ray map only, both) of
            each view after the first of a metric clip, as the official loaders draw them
            (``datamodules.views.OFFICIAL_RAY_MAP_VIEWS`` = (0.8, 0.15, 0.05)): a ray-map-only
            view is a query the model answers from its state. None: every view is an image
            (validation and test always are).
    """

    def __init__(
        self,
        datasets: list[DatasetSpec],
        val_datasets: list[DatasetSpec] | None = None,
        test_datasets: list[DatasetSpec] | None = None,
        num_views: int = 4,
        resolutions: list[tuple[int, int]] | None = None,
        val_resolution: tuple[int, int] | None = None,
        aug_crop: int = 16,
        color_jitter: bool = True,
        batch_size: int = 4,
        num_workers: int = 4,
        shuffle_buffer: int = 64,
        seed: int = 0,
        ray_map_views: tuple[float, float, float] | None = None,
    ) -> None:
        super().__init__()
        if not datasets:
            raise ConfigError("data.init_args.datasets is empty; list at least one shard dataset")
        self.specs = {"train": list(datasets), "val": list(val_datasets or []), "test": list(test_datasets or [])}
        for split, key in (("train", "datasets"), ("val", "val_datasets"), ("test", "test_datasets")):
            for i, spec in enumerate(self.specs[split]):
                try:
                    spec.sampling("")  # the overrides are checked now, not in a loader worker
                except ConfigError as err:
                    raise ConfigError(f"data.init_args.{key}[{i}] ({spec.name}): {err}") from None
        resolutions = [tuple(r) for r in (resolutions or RESOLUTIONS_512)]
        bad = [r for r in resolutions if r[0] % 16 or r[1] % 16]
        if bad:
            raise ConfigError(f"data.init_args.resolutions must be multiples of 16 (W, H), got {bad}")
        if ray_map_views is not None:
            p = tuple(float(x) for x in ray_map_views)
            if len(p) != 3 or not all(0 <= x <= 1 for x in p) or abs(sum(p) - 1) > 1e-6:
                raise ConfigError(
                    f"data.init_args.ray_map_views must be three probabilities (image only, ray map only, both) "
                    f"summing to 1, e.g. [0.8, 0.15, 0.05]; got {list(ray_map_views)}"
                )
            ray_map_views = p  # type: ignore[assignment]
        self.cfg = {
            "num_views": num_views,
            "resolutions": resolutions,
            "val_resolution": tuple(val_resolution or resolutions[0]),
            "aug_crop": aug_crop,
            "color_jitter": color_jitter,
            "batch_size": batch_size,
            "shuffle_buffer": shuffle_buffer,
            "seed": seed,
            "ray_map_views": ray_map_views,
        }
        self.num_workers = num_workers
        self.urls: dict[str, list[list[str]]] = {}

    def setup(self, stage: str | None = None) -> None:
        for split, key in (("train", "datasets"), ("val", "val_datasets"), ("test", "test_datasets")):
            self.urls[split] = [
                resolve_urls(s, f"data.init_args.{key}[{i}].urls ({s.name})") for i, s in enumerate(self.specs[split])
            ]

    def _rank(self) -> tuple[int, int]:
        t = self.trainer
        return (t.global_rank, t.world_size) if t is not None else (0, 1)

    def train_dataloader(self) -> DataLoader:
        if "train" not in self.urls:
            self.setup("fit")
        stream = MixStream(self.specs["train"], self.urls["train"], self.cfg, *self._rank())
        if self.trainer is not None:
            stream.start_fn = lambda: int(self.trainer.fit_loop.epoch_loop.batch_progress.total.ready)
        return _StreamLoader(stream, batch_size=None, num_workers=self.num_workers)

    def _eval(self, split: str) -> DataLoader:
        if split not in self.urls:
            self.setup(split)
        if not self.specs[split]:
            return DataLoader([])
        stream = EvalStream(self.specs[split], self.urls[split], self.cfg, *self._rank())
        return DataLoader(stream, batch_size=None, num_workers=self.num_workers)

    def val_dataloader(self) -> DataLoader:
        return self._eval("val")

    def test_dataloader(self) -> DataLoader:
        return self._eval("test")
