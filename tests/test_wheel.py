"""The built wheel works without the checkout: built, installed (no editable link) into a fresh
environment that reuses this environment's dependencies, and run from another folder."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_ships_the_recipes_and_runs_the_demo_from_any_folder(tmp_path):
    """~40 s: wheel (setuptools, no isolation), venv, `gcut3r demo` at toy size, `fit --config demo`."""
    # build from a copy of the packaged files: setuptools writes build/ and *.egg-info beside them
    source = tmp_path / "source"
    for name in ("gcut3r", "modalities", "datamodules", "workflows", "recipes"):
        shutil.copytree(ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, source / name)
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation", "-q", "-w", str(dist)],
        check=True,
        capture_output=True,
    )
    (wheel,) = dist.glob("gcut3r-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {str(p.relative_to(ROOT)) for p in (ROOT / "recipes").rglob("*.yaml")}
    assert shipped and shipped <= names
    assert "workflows/demo/assets/cut3r_tiny_base.pth" in names

    env_dir = tmp_path / "env"
    subprocess.run([sys.executable, "-m", "venv", str(env_dir)], check=True)
    python = env_dir / "bin" / "python"
    purelib = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    # the dependencies (torch, lightning, ...) from this environment; its editable gcut3r finder
    # is not activated through a path added this way, so only the wheel provides gcut3r
    Path(purelib, "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
        check=True,
        capture_output=True,
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"OMP_NUM_THREADS": "1"}
    where = subprocess.run(
        [str(python), "-c", "import gcut3r, recipes; print(gcut3r.__file__); print(recipes.__file__)"],
        cwd=elsewhere,
        env=env,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    assert all(w.startswith(purelib) for w in where), where
    gcut3r_cli = env_dir / "bin" / "gcut3r"
    args = ["demo", "--out", "toy", "--train-clips", "6", "--test-clips", "3", "--size", "32x48", "--max-steps", "2"]
    demo = subprocess.run(
        [str(gcut3r_cli), *args, "--no-progress"], cwd=elsewhere, env=env, capture_output=True, text=True
    )
    assert demo.returncode == 0, demo.stderr[-2000:]
    results = json.loads((elsewhere / "toy" / "results.json").read_text())
    assert results["meta"]["steps"] == 2 and len(results["results"]) == 9
    assert results["meta"]["configs"][0].startswith(purelib)  # the installed recipes/demo.yaml
    printed = subprocess.run(
        [str(gcut3r_cli), "fit", "--config", "demo", "--print_config"],
        cwd=elsewhere,
        env=env,
        capture_output=True,
        text=True,
    )
    assert printed.returncode == 0 and "cut3r_tiny_base.pth" in printed.stdout, printed.stderr[-2000:]
