"""The long-walk and planner benchmarks run end to end on tiny settings and write what their
tables say (subprocesses, as a user runs them)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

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
