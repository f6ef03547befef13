"""Real 2-process DDP on the CPU (gloo) through `gcut3r fit`, in a subprocess with a timeout
(Lightning's ddp launcher re-runs the command; inside a pytest session that can hang)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]


@pytest.mark.slow
def test_two_process_ddp_synchronises_and_splits_data(tmp_path):
    env = dict(
        os.environ, GCUT3R_PROBE_DIR=str(tmp_path / "probe"), PYTHONPATH=str(Path(__file__).parent), OMP_NUM_THREADS="1"
    )
    cmd = [
        sys.executable,
        "-m",
        "gcut3r.cli",
        "fit",
        "--config",
        str(ROOT / "tests" / "conf" / "tiny_fit.yaml"),
        "--trainer.strategy=ddp_find_unused_parameters_true",
        "--trainer.devices=2",
        "--trainer.max_steps=3",
        f"--trainer.default_root_dir={tmp_path}",
        "--trainer.callbacks+=ddp_probe.DDPProbe",
    ]
    proc = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=280)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ranks = [json.loads((tmp_path / "probe" / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert all(r["world"] == 2 and r["backend"] == "gloo" and r["global_step"] == 3 for r in ranks)
    assert ranks[0]["checksum"] == ranks[1]["checksum"]  # gradients were all-reduced: identical weights
    seen0, seen1 = ranks[0]["labels"], ranks[1]["labels"]
    assert len(seen0) == len(seen1) == 3 * 2  # steps x batch size
    assert set(seen0).isdisjoint(seen1)  # the ranks drew different clips (one pass over 16 clips)


@pytest.mark.slow
def test_ddp_on_shards_validates_every_sample_exactly_once(tmp_path):
    """The mix datamodule under real 2-process DDP with 2 workers per rank: training streams are
    disjoint and validation over 5 samples in uneven shards sees each once, without hanging."""
    from datamodules.synthetic.shards import write_synthetic_shards

    write_synthetic_shards(tmp_path / "train", 8, samples_per_shard=4, frames=4, height=32, width=48, progress=False)
    write_synthetic_shards(
        tmp_path / "val", 5, samples_per_shard=2, frames=4, height=32, width=48, split="val", progress=False
    )
    env = dict(
        os.environ, GCUT3R_PROBE_DIR=str(tmp_path / "probe"), PYTHONPATH=str(Path(__file__).parent), OMP_NUM_THREADS="1"
    )
    cmd = [
        sys.executable, "-m", "gcut3r.cli", "fit", "--config", str(ROOT / "tests" / "conf" / "tiny_fit.yaml"),
        "--trainer.strategy=ddp_find_unused_parameters_true", "--trainer.devices=2", "--trainer.max_steps=2",
        "--trainer.val_check_interval=2", "--trainer.limit_val_batches=1.0", f"--trainer.default_root_dir={tmp_path}",
        "--trainer.callbacks+=ddp_probe.DDPProbe", "--data=datamodules.mix.MixDataModule",
        f"--data.init_args.datasets=[{{name: t, urls: {tmp_path / 'train'}}}]",
        f"--data.init_args.val_datasets=[{{name: v, urls: {tmp_path / 'val'}}}]",
        "--data.init_args.resolutions=[[48, 32]]", "--data.init_args.num_views=3", "--data.init_args.batch_size=1",
        "--data.init_args.num_workers=2",
    ]  # fmt: skip
    proc = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=280)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ranks = [json.loads((tmp_path / "probe" / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert ranks[0]["checksum"] == ranks[1]["checksum"]
    val = ranks[0]["val_labels"] + ranks[1]["val_labels"]
    assert sorted(val) == sorted(set(val)) and len(val) == 5
    assert ranks[0]["labels"] != ranks[1]["labels"]


@pytest.mark.slow
def test_two_nodes_through_torchrun_on_loopback(tmp_path):
    """The recipe's multi-node launch line (``torchrun --nnodes 2 ... --rdzv-backend c10d
    --rdzv-endpoint HOST:PORT $(which gcut3r) fit ... --trainer.num_nodes 2``) as two "nodes" on
    this machine, one CPU process each (gloo): identical weights, disjoint training samples, every
    validation sample seen exactly once."""
    import socket

    from datamodules.synthetic.shards import write_synthetic_shards

    write_synthetic_shards(tmp_path / "train", 8, samples_per_shard=4, frames=3, height=32, width=48, progress=False)
    write_synthetic_shards(
        tmp_path / "val", 5, samples_per_shard=2, frames=3, height=32, width=48, split="val", progress=False
    )
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(
        os.environ, GCUT3R_PROBE_DIR=str(tmp_path / "probe"), PYTHONPATH=str(Path(__file__).parent), OMP_NUM_THREADS="1"
    )
    gcut3r = str(Path(sys.executable).parent / "gcut3r")
    fit = [
        gcut3r, "fit", "--config", str(ROOT / "tests" / "conf" / "tiny_fit.yaml"), "--trainer.num_nodes", "2",
        "--trainer.devices=1", "--trainer.strategy=ddp_find_unused_parameters_true", "--trainer.max_steps=2",
        "--trainer.val_check_interval=2", "--trainer.limit_val_batches=1.0", f"--trainer.default_root_dir={tmp_path}",
        "--trainer.callbacks+=ddp_probe.DDPProbe", "--data=datamodules.mix.MixDataModule",
        f"--data.init_args.datasets=[{{name: t, urls: {tmp_path / 'train'}}}]",
        f"--data.init_args.val_datasets=[{{name: v, urls: {tmp_path / 'val'}}}]",
        "--data.init_args.resolutions=[[48, 32]]", "--data.init_args.num_views=3", "--data.init_args.batch_size=1",
        "--data.init_args.num_workers=1",
    ]  # fmt: skip
    torchrun = [
        str(Path(sys.executable).parent / "torchrun"), "--nnodes", "2", "--nproc-per-node", "1",
        "--rdzv-backend", "c10d", "--rdzv-endpoint", f"127.0.0.1:{port}", "--rdzv-id", "gcut3r-test",
    ]  # fmt: skip
    nodes = [
        subprocess.Popen(
            [*torchrun, *fit], env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for _ in range(2)
    ]
    outs = [n.communicate(timeout=400) for n in nodes]
    for n, (_, err) in zip(nodes, outs, strict=True):
        assert n.returncode == 0, err[-3000:]
    ranks = [json.loads((tmp_path / "probe" / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert all(r["world"] == 2 and r["backend"] == "gloo" and r["global_step"] == 2 for r in ranks)
    assert ranks[0]["checksum"] == ranks[1]["checksum"]
    assert set(ranks[0]["labels"]).isdisjoint(ranks[1]["labels"])
    val = ranks[0]["val_labels"] + ranks[1]["val_labels"]
    assert sorted(val) == sorted(set(val)) and len(val) == 5
