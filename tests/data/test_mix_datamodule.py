"""The mix datamodule: one resolution per batch, weighted mixing, rank/worker splits, exactly-once
evaluation, robustness to broken shards, and start-up errors naming the flag."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from datamodules.mix import DatasetSpec, EvalStream, MixDataModule, MixStream
from datamodules.shards.format import encode_clip
from datamodules.shards.writer import write_index, write_shard
from datamodules.synthetic.shards import write_synthetic_shards
from gcut3r.errors import InputError


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    root = tmp_path_factory.mktemp("shards")
    write_synthetic_shards(root / "a", 12, samples_per_shard=4, frames=6, height=48, width=64, seed=1, progress=False)
    write_synthetic_shards(
        root / "b", 5, samples_per_shard=2, frames=6, height=48, width=64, seed=2, split="val", progress=False
    )
    return root


def _dm(shards, **kw):
    kw.setdefault("resolutions", [(64, 48), (48, 64)])
    kw.setdefault("batch_size", 2)
    kw.setdefault("num_workers", 0)
    kw.setdefault("shuffle_buffer", 4)
    kw.setdefault("num_views", 3)
    dm = MixDataModule(
        [DatasetSpec("a", str(shards / "a"), samples_per_epoch=40)],
        val_datasets=[DatasetSpec("b", str(shards / "b"))],
        **kw,
    )
    dm.setup("fit")
    return dm


def _take(loader, n):
    """The views of the first n batches (a shard stream yields ViewBatch: views + statistics)."""
    it = iter(loader)
    return [next(it).views for _ in range(n)]


def test_batches_have_one_resolution_and_valid_views(shards):
    dm = _dm(shards)
    sizes = set()
    for batch in _take(dm.train_dataloader(), 6):
        assert len(batch) == 3
        shape = batch[0]["img"].shape
        assert all(v["img"].shape == shape for v in batch)  # all views of a batch at one resolution
        sizes.add(tuple(shape[-2:]))
        v = batch[1]
        assert v["depthmap"].shape == shape[:1] + shape[2:] and bool(v["is_metric"].all())
        assert torch.isfinite(v["pts3d"]).all() and v["valid_mask"].any()
    assert sizes <= {(48, 64), (64, 48)}
    assert len(dm.train_dataloader()) == 40 // 2


def test_streams_differ_by_rank_and_are_seeded(shards):
    dm = _dm(shards)

    def labels(rank):
        stream = MixStream(dm.specs["train"], dm.urls["train"], dm.cfg, rank, 2)
        return [tuple(b[0]["label"]) for b in _take(DataLoader(stream, batch_size=None), 4)]

    assert labels(0) == labels(0)
    assert labels(0) != labels(1)


def test_mixing_follows_the_weights(tmp_path, shards):
    specs = [
        DatasetSpec("a", str(shards / "a"), samples_per_epoch=300),
        DatasetSpec("b", str(shards / "b"), samples_per_epoch=100),
    ]
    dm = MixDataModule(specs, resolutions=[(64, 48)], batch_size=4, num_workers=0, shuffle_buffer=2, num_views=2)
    dm.setup("fit")
    counts = Counter(lbl.split("/")[0] for b in _take(dm.train_dataloader(), 50) for lbl in b[0]["label"])
    assert abs(counts["train"] / 200 - 0.75) < 0.1  # dataset a's clips are labelled train/..., b's val/...


def test_evaluation_sees_every_sample_once_across_2_ranks_x_2_workers(shards):
    dm = _dm(shards)
    seen = []
    for rank in range(2):
        stream = EvalStream(dm.specs["val"], dm.urls["val"], dm.cfg, rank, 2)
        for batch in DataLoader(stream, batch_size=None, num_workers=2):
            seen += list(batch.views[0]["label"])
    assert len(seen) == 5 and len(set(seen)) == 5  # 5 samples in 3 uneven shards (2, 2, 1)
    one = [
        lbl
        for b in DataLoader(EvalStream(dm.specs["val"], dm.urls["val"], dm.cfg, 0, 1), batch_size=None)
        for lbl in b.views[0]["label"]
    ]
    assert sorted(one) == sorted(seen)


def test_broken_shards_and_samples_are_skipped_and_counted(tmp_path, shards):
    bad = tmp_path / "bad"
    write_synthetic_shards(bad, 4, samples_per_shard=2, frames=4, height=48, width=64, seed=3, progress=False)
    tar = sorted(bad.glob("*.tar"))[0]  # problems early: the counts ride along with later batches
    tar.write_bytes(tar.read_bytes()[: len(tar.read_bytes()) // 2])  # truncated shard
    from datamodules.synthetic.shards import SyntheticScenes

    conv = SyntheticScenes(1, frames=4, height=48, width=64, seed=9)
    sample = encode_clip(conv.load_clip(conv.clips()[0]))
    del sample["f002.depth.png"]  # a sample with a missing field
    entry = write_shard(bad / "a-missing.tar", [sample])  # sorts first: read before the good shards
    index = (bad / "index.json").read_text()
    import json

    data = json.loads(index)
    write_index(bad, "bad", [*data["shards"], entry])
    refused = MixDataModule([DatasetSpec("bad", str(bad))], resolutions=[(64, 48)], num_workers=0)
    with pytest.raises(InputError, match=r"synthetic-train-000000.tar has \d+ bytes, the index says"):
        refused.setup("fit")  # the index records the sizes: a damaged shard is named at setup
    urls = [str(p) for p in sorted(bad.glob("*.tar"))]  # shards given one by one: no index to check
    dm = MixDataModule(
        [DatasetSpec("bad", urls)],
        val_datasets=[DatasetSpec("bad", urls)],
        resolutions=[(64, 48)],
        batch_size=1,
        num_workers=0,
        num_views=2,
    )
    dm.setup("fit")
    batches = list(dm.val_dataloader())
    assert 1 <= len(batches) < 5
    assert int(batches[-1].stream[1]) >= 2  # both problems were counted, beside the views
    assert all("stream_stats" not in v for b in batches for v in b.views)
    assert next(iter(dm.train_dataloader())).views[0]["img"].shape[-2:] == (48, 64)  # training keeps going


def test_missing_root_fails_at_setup_naming_the_flag(tmp_path):
    dm = MixDataModule([DatasetSpec("scannet", str(tmp_path / "nowhere"))])
    with pytest.raises(
        FileNotFoundError, match=r"data\.init_args\.datasets\[0\]\.urls \(scannet\): .*nowhere does not exist"
    ):
        dm.setup("fit")
    with pytest.raises(ValueError, match="multiples of 16"):
        MixDataModule([DatasetSpec("x", "y")], resolutions=[(100, 64)])


def test_fit_runs_on_the_mix(tmp_path, shards):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parents[1] / "train"))
    from fit_helpers import fit

    cli = fit(
        tmp_path,
        "--trainer.max_steps=2",
        "--data=datamodules.mix.MixDataModule",
        f"--data.init_args.datasets=[{{name: a, urls: {shards / 'a'}}}]",
        "--data.init_args.resolutions=[[64, 48]]",
        "--data.init_args.num_views=3",
        "--data.init_args.batch_size=2",
        "--data.init_args.num_workers=0",
    )
    assert cli.trainer.global_step == 2 and cli.model.stream_skipped == {0: 0}
    assert np.isfinite(float(cli.trainer.logged_metrics["train/loss"]))


def test_clips_whose_sampled_frames_do_not_decode_are_skipped_and_counted(tmp_path):
    from datamodules.synthetic.shards import SyntheticScenes

    conv = SyntheticScenes(2, frames=4, height=48, width=64, seed=4)
    good, bad = (encode_clip(conv.load_clip(ref)) for ref in conv.clips())
    for i in range(4):  # valid headers, scrambled image data: found only when a frame is decoded
        data = bytearray(bad[f"f{i:03d}.depth.png"])
        data[41:-12] = bytes(b ^ 0x5A for b in data[41:-12])
        bad[f"f{i:03d}.depth.png"] = bytes(data)
    write_index(tmp_path, "mixed", [write_shard(tmp_path / "x-000000.tar", [bad, good])])
    dm = MixDataModule(
        [DatasetSpec("mixed", str(tmp_path), samples_per_epoch=4)],
        val_datasets=[DatasetSpec("mixed", str(tmp_path))],
        resolutions=[(64, 48)],
        batch_size=1,
        num_workers=0,
        num_views=2,
        shuffle_buffer=1,
    )
    dm.setup("fit")
    val = list(dm.val_dataloader())
    assert [b.views[0]["label"] for b in val] == [["train/000000"]] and int(val[-1].stream[1]) == 1
    assert "depth is not a 16-bit PNG" in val[-1].notes[0]
    batches = _take(dm.train_dataloader(), 4)  # every training batch comes from the good clip
    assert all(b[0]["label"] == ["train/000000"] for b in batches)


def test_view_inputs_are_drawn_as_the_official_loaders_draw_them():
    from datamodules.views import OFFICIAL_RAY_MAP_VIEWS, draw_view_inputs

    rng = np.random.default_rng(0)
    draws = [draw_view_inputs(4, True, OFFICIAL_RAY_MAP_VIEWS, rng) for _ in range(4000)]
    assert all(d[0] == (True, False) for d in draws)  # the first view is always an image
    later = Counter(x for d in draws for x in d[1:])
    n = sum(later.values())
    assert abs(later[True, False] / n - 0.8) < 0.02 and abs(later[False, True] / n - 0.15) < 0.02
    assert abs(later[True, True] / n - 0.05) < 0.01
    assert all(x == (True, False) for x in draw_view_inputs(4, False, OFFICIAL_RAY_MAP_VIEWS, rng))  # not metric
    state = rng.bit_generator.state
    assert draw_view_inputs(3, True, None, rng) == [(True, False)] * 3 and rng.bit_generator.state == state


def test_ray_map_views_in_training_only_and_the_model_trains_on_them(shards):
    from gcut3r.backbone.factory import create_model
    from gcut3r.train.loss import CUT3RLoss

    plain = _take(_dm(shards).train_dataloader(), 1)[0]
    assert all("ray_map" not in v and not bool(v["ray_mask"].any()) for v in plain)  # the default: images only
    dm = _dm(shards, ray_map_views=(0.0, 1.0, 0.0), resolutions=[(64, 48)])
    views = _take(dm.train_dataloader(), 1)[0]
    assert bool(views[0]["img_mask"].all()) and not bool(views[0]["ray_mask"].any())
    assert all(not bool(v["img_mask"].any()) and bool(v["ray_mask"].all()) for v in views[1:])
    np.testing.assert_allclose(views[0]["ray_map"][..., :3].numpy(), 0, atol=1e-6)  # relative to the first view
    rel = torch.linalg.inv(views[0]["camera_pose"].double()) @ views[2]["camera_pose"].double()
    np.testing.assert_allclose(views[2]["ray_map"][:, 0, 0, :3].numpy(), rel[:, :3, 3].numpy(), atol=1e-4)
    val = next(iter(dm.val_dataloader())).views
    assert all("ray_map" not in v for v in val)
    torch.manual_seed(0)
    model = create_model("cut3r_tiny_dpt")
    preds = model(views)
    loss, _ = CUT3RLoss()(views, preds)
    loss.backward()
    grads = model.patch_embed_ray_map.proj.weight.grad
    assert torch.isfinite(loss) and grads is not None and float(grads.abs().sum()) > 0  # the ray encoder learns


@pytest.mark.parametrize("bad", [(0.8, 0.2), (0.8, 0.3, 0.05), (1.2, -0.2, 0.0), (float("nan"), 0.5, 0.5)])
def test_bad_ray_map_probabilities_name_the_key(shards, bad):
    from gcut3r.errors import ConfigError

    with pytest.raises(ConfigError, match="ray_map_views"):
        _dm(shards, ray_map_views=bad)
