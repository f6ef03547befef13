"""The guidance-overhead benchmark runs at tiny size and its in-pass timer measures the guidance.

Timings themselves are never asserted (they belong to the benchmark's tables); what is checked
is that the script runs end to end, writes its JSON, and that the in-pass share is zero for plain
CUT3R, near zero for G-CUT3R without priors (only the prior checks run) and clearly positive
where priors are given.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_bench_forward_priors_tiny(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "bench_forward.py"), "--presets", "cut3r_tiny_dpt"]
    cmd += ["--views", "2", "--threads", "1", "--priors", "cut3r", "none", "KPD", "--repeats", "1"]
    cmd += ["--json", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = {r["priors"]: r for r in json.loads(out.read_text())["rows"]}
    assert set(rows) == {"cut3r", "none", "KPD"}
    assert rows["cut3r"]["guidance_share"] == 0.0  # the plain model has no guidance module
    assert rows["none"]["guidance_share"] < 0.05  # only the prior checks run
    assert rows["KPD"]["guidance_share"] > rows["none"]["guidance_share"]
    assert rows["KPD"]["guidance_share"] > 0.05  # three prior ViTs on a tiny backbone: tens of %
    assert all(r["s_per_frame"] > 0 for r in rows.values())
    assert "| KPD |" in proc.stdout
