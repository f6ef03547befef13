"""The long-walk and planner benchmarks run end to end on tiny settings and write what their
tables say (subprocesses, as a user runs them)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600, check=False
    )


def test_bench_long_walk_tiny(tmp_path: Path) -> None:
    out = tmp_path / "walk.json"
    done = _run(
        "benchmarks/bench_long_walk.py", "--seeds", "2", "--lengths", "24", "--reset-every", "8",
        "--reset-overlap", "2", "--threads", "1", "--json", str(out),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    rows = {r["setting"]: r for r in json.loads(out.read_text())["rows"]}
    assert set(rows) == {"no motion", "plain", "reset 8", "reset 8 overlap 2", "ttt3r", "ttt3r + reset 8 overlap 2"}
    assert all(len(r["ate_percent"]) == 2 and r["mean"] > 0 for r in rows.values())
    assert rows["plain"]["verdict"] == "reference" and "| 24 | plain |" in done.stdout


def test_bench_plan_tiny(tmp_path: Path) -> None:
    out = tmp_path / "plan.json"
    done = _run(
        "benchmarks/bench_plan.py", "--presets", "cut3r_tiny_dpt", "--views", "3", "--size", "64x96",
        "--threads", "1", "--json", str(out),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    (row,) = json.loads(out.read_text())["rows"]
    assert row["views"] == 3 and row["tracked"] > 0 and row["resident"] > 0
    assert abs(row["predicted"] - row["tracked"]) <= 0.15 * row["tracked"]


def test_side_by_side_without_an_official_checkout_skips(tmp_path: Path) -> None:
    for script in ("benchmarks/bench_forward.py", "benchmarks/bench_train.py"):
        done = _run(script, "--official", str(tmp_path / "no-checkout"))
        assert done.returncode == 0, done.stderr[-3000:]
        assert "side-by-side skipped" in done.stdout and "src/dust3r/model.py" in done.stdout
    done = _run("benchmarks/bench_train.py", "--official", str(tmp_path), "--bf16")
    assert "side-by-side skipped" in done.stdout  # no checkout: skipped before the options are checked
    (tmp_path / "src" / "dust3r").mkdir(parents=True)
    (tmp_path / "src" / "dust3r" / "model.py").write_text("")
    done = _run("benchmarks/bench_train.py", "--official", str(tmp_path), "--bf16")
    assert done.returncode != 0 and "--official times the official fp32 CPU step" in done.stderr


def test_bench_train_peaks_each_variant_alone(tmp_path: Path) -> None:
    out = tmp_path / "train.json"
    args = ["--preset", "cut3r_tiny_dpt", "--size", "32x48", "--views", "2", "--repeats", "1", "--threads", "1"]
    done = _run("benchmarks/bench_train.py", *args, "--json", str(out))
    assert done.returncode == 0, done.stderr[-3000:]
    rows = {r["variant"]: r for r in json.loads(out.read_text())["rows"]}
    assert set(rows) == {"cut3r", "KPD"} and rows["KPD"]["trainable"] > rows["cut3r"]["trainable"]
    assert all(r["peak_rss_mb"] > 100 and r["s_per_step"] > 0 for r in rows.values())


def test_bench_ddp_tiny(tmp_path: Path) -> None:
    out = tmp_path / "ddp.json"
    done = _run(
        "benchmarks/bench_ddp.py", "--size", "32x48", "--views", "2", "--batch", "1", "--steps", "2",
        "--json", str(out),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["unused"] == [] and len(result["times"]["True"]) == len(result["times"]["False"]) == 2
    assert "| True / False |" in done.stdout


def test_gpu_check_planner_section_on_the_cpu(monkeypatch) -> None:
    """The GPU check's planner comparison, with the CUDA peak replaced by the CPU live-tensor
    measurement of the same step (no GPU here): the B = 1 fit predicts B = 2, V = 5."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import gpu_check

    from workflows.plan.planner import measure_step

    monkeypatch.setattr(gpu_check, "step_peak_cuda", lambda module, batch, device: measure_step(module, batch, "32"))
    row = gpu_check.planner("cpu", batch=2, views=5, preset="cut3r_tiny_dpt")
    assert row["measured"] > 0 and abs(row["ratio"] - 1) <= 0.15


@pytest.mark.slow  # two model processes (about a minute)
def test_demo_base_diagnosis_trains_a_variant_and_probes_the_shipped_base(tmp_path: Path) -> None:
    common = ("--out", str(tmp_path), "--train-clips", "8", "--val-clips", "4")
    done = _run("benchmarks/demo_base_diagnosis.py", "--variants", "tiny", "--steps", "2", *common)
    assert done.returncode == 0, done.stderr[-3000:]
    (row,) = [line for line in done.stdout.splitlines() if line.startswith("| tiny |")]
    assert row.split("|")[2].strip() == "2"  # validated once, at the last step
    assert (tmp_path / "tiny_2").is_dir() and (tmp_path / "shards" / "val" / "index.json").is_file()
    done = _run("benchmarks/demo_base_diagnosis.py", "--probe", "workflows/demo/assets/cut3r_tiny_base.pth", *common)
    assert done.returncode == 0, done.stderr[-3000:]
    cells = [[c.strip() for c in line.split("|")[1:-1]] for line in done.stdout.splitlines() if line.startswith("| ")]
    means = {row[0]: float(row[1]) for row in cells if row[1][:1].isdigit()}
    # the shipped base is blind to camera motion (docs/demo.md): its pose head scores what "no motion" scores
    assert abs(means["pose head"] - means["ground-truth rotation (no-motion error)"]) < 1.0
    assert means["view 2 camera_pose"] < 0.05  # and view 2's pose hardly depends on view 1


@pytest.mark.slow  # one short fine-tune (about a minute)
def test_demo_prior_use_tabulates_validation_clips_from_the_rescaled_base(tmp_path: Path) -> None:
    common = ("--out", str(tmp_path), "--train-clips", "8", "--val-clips", "4", "--max-steps", "0")
    done = _run("benchmarks/demo_prior_use.py", "--variants", "rescaled_base", *common)
    assert done.returncode == 0, done.stderr[-3000:]
    cells = [[c.strip() for c in line.split("|")[1:-1]] for line in done.stdout.splitlines() if line.startswith("| ")]
    rows = {row[0]: row[1:] for row in cells if row[1][:1].isdigit() and len(row) == 5}
    assert len(rows) == 8  # every prior combination, from the validation clips
    assert len({tuple(v) for v in rows.values()}) == 1  # 0 steps: zero-initialised guidance, every row the same
    from gcut3r.backbone.heads.quaternion_norm import last_pose_layer, raw_quaternion_norm
    from gcut3r.checkpoint import load_model

    model = load_model(tmp_path / "base_unit_quaternion.pth")
    raw = last_pose_layer(model).bias.detach()
    assert float(raw_quaternion_norm(raw)) < 2  # the shipped base's |q| ~ 15, rescaled
    assert (tmp_path / "shards" / "val" / "index.json").is_file()


def test_shift_pairs_geometry_is_exact() -> None:
    """View 2 is view 1 shifted by s pixels, and the second camera sits where that shift says."""
    import numpy as np

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from shift_pairs import FOCAL, pair

    views, s = pair(np.random.default_rng(1), max_shift=20, quantum=1)
    assert s != 0
    a, b = views[0]["img"], views[1]["img"]  # (3, H, W)
    if s > 0:
        assert torch.equal(a[:, :, s:], b[:, :, :-s])
    else:
        assert torch.equal(a[:, :, :s], b[:, :, -s:])
    depth = float(views[0]["depthmap"][0, 0])
    assert abs(float(views[1]["camera_pose"][0, 3]) - s * depth / FOCAL) < 1e-5
    # a pixel of view 1 and its shifted twin in view 2 are the same world point
    u = 40
    torch.testing.assert_close(views[0]["pts3d"][10, u], views[1]["pts3d"][10, u - s], atol=1e-5, rtol=0)


@pytest.mark.slow  # a few training steps of the tiny model
def test_shift_pairs_trains_and_reports() -> None:
    done = _run("benchmarks/shift_pairs.py", "--steps", "3", "--eval-every", "3", "--batch", "2")
    assert done.returncode == 0, done.stderr[-3000:]
    rows = [line for line in done.stdout.splitlines() if line.startswith("| ") and line[2:3].isdigit()]
    assert [r.split("|")[1].strip() for r in rows] == ["0", "3"]
