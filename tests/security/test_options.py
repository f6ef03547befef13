"""Options and copies that must not surprise: ``ablate --reuse`` copies regular files only (never
through links), ``plan --json`` follows the writers' rules, option values out of range are one
line before anything is read, damaged frames do not leave a run that looks finished, and a pose
prior in UTM-like world coordinates works end to end."""

from __future__ import annotations

import json
import os
import time
import types
from pathlib import Path

import numpy as np
import pytest

from workflows.cli import main


def _rc(args, capsys):
    rc = main([str(a) for a in args])
    return rc, capsys.readouterr().err


# ----------------------------------------------------------------------------- ablate --reuse


def _cell_task(root: Path, fingerprint: str = "fp"):
    from workflows.ablate.cells import CellTask
    from workflows.ablate.plan import Cell

    cell = Cell(values=(("placement", "all"),), seed=0, root=root, configs=())
    measure = types.SimpleNamespace(commands=lambda ctx: [["gcut3r", "validate"]])
    return CellTask(cell, ("--config", "x.yaml"), "fit-fp", fingerprint, measure, overlay="trainer: {}\n")


def _finished_cell(tmp_path: Path) -> Path:
    """A source ablation with one finished cell holding a symlink loop, a link to an outside
    folder, a link to an outside file and a named pipe."""
    src = tmp_path / "other" / "cells" / "fusion=zeroconv" / "seed0"
    (src / "checkpoints").mkdir(parents=True)
    (src / "results.json").write_text(json.dumps({"fingerprint": "fp", "metrics": {"ate": 0.5}}))
    (src / "checkpoints" / "last.ckpt").write_bytes(b"ckpt")
    (src / "fit.log").write_text("log\n")
    outside = tmp_path / "secrets"
    outside.mkdir()
    (outside / "private.txt").write_text("not yours")
    (src / "loop").symlink_to(src)  # a loop: copytree followed it until the path was too long
    (src / "checkpoints" / "up").symlink_to("..")
    (src / "linked").symlink_to(outside)  # a linked folder: its contents were copied in
    (src / "key.txt").symlink_to(outside / "private.txt")
    os.mkfifo(src / "pipe")  # copytree blocks reading a pipe
    return src


def test_reuse_copies_regular_files_only_never_through_links(tmp_path, recwarn):
    import gcut3r.train.results  # noqa: F401  (imported here: the timing below is the copy's)
    from workflows.ablate.reuse import finished_cells, reuse

    src = _finished_cell(tmp_path)
    found = finished_cells([tmp_path / "other"])
    assert found == {"fp": src}
    dest = tmp_path / "mine" / "cells" / "placement=all" / "seed0"
    t0 = time.perf_counter()
    skipped = reuse(_cell_task(dest), src)
    assert time.perf_counter() - t0 < 5
    assert skipped == 5  # loop, up, linked, key.txt, pipe
    assert any("5 entries that are not regular files" in str(w.message) for w in recwarn)
    files = sorted(str(p.relative_to(dest)) for p in dest.rglob("*"))
    assert files == ["ablate.yaml", "cell.json", "checkpoints", "checkpoints/last.ckpt", "fit.log", "results.json"]
    assert not any(p.is_symlink() for p in dest.rglob("*"))
    assert "not yours" not in "".join(p.read_text(errors="replace") for p in dest.rglob("*") if p.is_file())
    assert (dest / "checkpoints" / "last.ckpt").read_bytes() == b"ckpt"
    results = json.loads((dest / "results.json").read_text())
    assert results["metrics"] == {"ate": 0.5} and results["reused_from"] == str(src)


def test_reuse_ignores_linked_cells_and_results(tmp_path):
    """A cell folder or a results.json that is a link is not a finished cell of that ablation."""
    from workflows.ablate.reuse import finished_cells

    elsewhere = tmp_path / "elsewhere" / "seed0"
    elsewhere.mkdir(parents=True)
    (elsewhere / "results.json").write_text(json.dumps({"fingerprint": "linked-cell"}))
    cells = tmp_path / "other" / "cells"
    (cells / "a").mkdir(parents=True)
    (cells / "a" / "seed0").symlink_to(elsewhere)
    (cells / "b").symlink_to(elsewhere.parent)
    (cells / "c" / "seed0").mkdir(parents=True)
    (cells / "c" / "seed0" / "results.json").symlink_to(elsewhere / "results.json")
    (cells / "d" / "seed0").mkdir(parents=True)
    (cells / "d" / "seed0" / "results.json").write_text(json.dumps({"fingerprint": "real"}))
    assert finished_cells([tmp_path / "other"]) == {"real": cells / "d" / "seed0"}


# ----------------------------------------------------------------------------- plan --json / --size


PLAN = ["plan", "--config", "recipes/demo.yaml", "--quick"]


def test_plan_json_never_replaces_an_input_or_an_existing_file(tmp_path, capsys):
    recipe = tmp_path / "recipe.yaml"
    recipe.write_text(Path("recipes/demo.yaml").read_text())
    original = recipe.read_text()
    base = ["plan", "--config", recipe, "--quick"]
    for extra in ([], ["--overwrite"]):
        rc, err = _rc([*base, "--json", recipe, *extra], capsys)
        assert rc == 2 and "is the input" in err and "\n" not in err.strip(), err
    assert recipe.read_text() == original
    out = tmp_path / "plan.json"
    out.write_text("keep me")
    t0 = time.perf_counter()
    rc, err = _rc([*base, "--json", out], capsys)
    assert rc == 2 and "exists; pass --overwrite" in err and out.read_text() == "keep me"
    assert time.perf_counter() - t0 < 5  # refused before anything is measured
    rc, err = _rc([*base, "--json", tmp_path], capsys)
    assert rc == 2 and "is a folder" in err
    assert _rc([*base, "--json", out, "--overwrite"], capsys)[0] == 0
    assert json.loads(out.read_text())["setup"]["preset"] == "cut3r_tiny_dpt"


@pytest.mark.parametrize("size", ["0x0", "-16x32", "64x0", "65x96", "64x100", "64x96x2", "x64"])
def test_plan_bad_sizes_are_one_line(size, tmp_path, capsys):
    out = tmp_path / "plan.json"
    rc, err = _rc([*PLAN, f"--size={size}", "--json", out], capsys)
    assert rc == 2 and "--size" in err and "\n" not in err.strip(), err
    assert not out.exists()


def test_plan_size_must_fit_the_patch_size(capsys):
    rc, err = _rc([*PLAN, "--size", "65x96"], capsys)
    assert rc == 2 and "multiples of 16" in err, err


# ----------------------------------------------------------------------------- reconstruct options


@pytest.fixture(scope="module")
def small_capture(tmp_path_factory):
    from tests.inference.conftest import write_capture

    return write_capture(tmp_path_factory.mktemp("cap"), views=3, seed=4)["root"]


@pytest.fixture
def not_a_checkpoint(tmp_path):
    """A file that no loader reads: an option error must come before the checkpoint is read."""
    path = tmp_path / "garbage.pth"
    path.write_bytes(b"not a checkpoint")
    return path


def _refused_before_anything(small_capture, ckpt, tmp_path, capsys, *extra):
    out = tmp_path / "out"
    rc, err = _rc(["reconstruct", small_capture / "images", "--ckpt", ckpt, "--out", out, *extra], capsys)
    assert rc == 2 and "\n" not in err.strip(), err
    assert not out.exists()
    return err


@pytest.mark.parametrize(
    "option,value,valid",
    [
        ("--voxel-size", "nan", "> 0"),
        ("--voxel-size", "inf", "> 0"),
        ("--voxel-size", "0", "> 0"),
        ("--voxel-size", "-1", "> 0"),
        ("--depth-png-scale", "0", "> 0"),
        ("--depth-png-scale", "-1", "> 0"),
        ("--depth-png-scale", "nan", "> 0"),
        ("--depth-png-scale", "inf", "> 0"),
        ("--conf-threshold", "nan", "finite"),
        ("--conf-percentile", "nan", "[0, 100)"),
        ("--edge-depth-jump", "nan", "> 0"),
        ("--edge-normal-deg", "nan", "(0, 90)"),
    ],
)
def test_reconstruct_option_values_out_of_range_are_one_line(
    option, value, valid, small_capture, not_a_checkpoint, tmp_path, capsys
):
    err = _refused_before_anything(small_capture, not_a_checkpoint, tmp_path, capsys, f"{option}={value}")
    assert option in err and valid in err and "checkpoint" not in err, err


def test_api_options_are_checked_where_they_are_made():
    from gcut3r.errors import ConfigError
    from gcut3r.inference.filters import CloudFilter
    from gcut3r.inference.reconstruct import ReconstructOptions

    with pytest.raises(ConfigError, match=r"depth_png_scale \(--depth-png-scale\) must be a finite number > 0"):
        ReconstructOptions(depth_png_scale=float("nan"))
    with pytest.raises(ConfigError, match=r"voxel_size \(--voxel-size\) must be a finite number > 0 metres"):
        CloudFilter(voxel_size=float("nan"))
    assert CloudFilter(voxel_size=0.05).voxel_size == 0.05 and ReconstructOptions(depth_png_scale=1e-4)


def test_a_prior_option_given_twice_is_one_line(small_capture, not_a_checkpoint, tmp_path, capsys):
    poses = small_capture / "poses.txt"
    err = _refused_before_anything(
        small_capture,
        not_a_checkpoint,
        tmp_path,
        capsys,
        "--prior",
        f"pose={poses}:max_time_diff=0.1:max_time_diff=0.5",
    )
    assert "max_time_diff" in err and "twice" in err, err
    # an alias and a spec that disagree on a value: neither silently wins
    depth = small_capture / "depth"
    err = _refused_before_anything(
        small_capture, not_a_checkpoint, tmp_path, capsys, "--depth", depth, "--depth-scale", "0.001",
        "--prior", "depth=:scale=0.002",
    )  # fmt: skip
    assert "scale" in err and "twice" in err, err


@pytest.mark.parametrize("value", ["nan", "-1", "inf", "-inf", "abc"])
def test_max_time_diff_must_be_finite_and_not_negative(value, small_capture, not_a_checkpoint, tmp_path, capsys):
    poses = small_capture / "poses.txt"
    err = _refused_before_anything(
        small_capture, not_a_checkpoint, tmp_path, capsys, "--prior", f"pose={poses}:max_time_diff={value}"
    )
    assert "max_time_diff" in err and ">= 0" in err, err


def test_prior_options_in_range_still_work(small_capture):
    from gcut3r.inference.prior_files import PriorSpec, read_prior_files
    from gcut3r.io import FrameSource

    table = FrameSource(small_capture / "images").table()
    spec = PriorSpec.parse(f"pose={small_capture / 'poses.txt'}:max_time_diff=0")
    assert spec.options == {"max_time_diff": "0"}
    assert len(read_prior_files([spec], table)["pose"].items) == 3


# ----------------------------------------------------------------------------- UTM world frames

UTM = np.array([500000.0, 5000000.0, 100.0])


def _reconstruct_with_poses(images: Path, poses: np.ndarray, ckpt: Path, out: Path, capsys) -> dict:
    np.savetxt(out.parent / f"{out.name}.poses.txt", poses.reshape(len(poses), 16), fmt="%.17g")
    args = ["reconstruct", images, "--ckpt", ckpt, "--out", out, "--size", "224", "--no-progress"]
    rc, err = _rc([*args, "--prior", f"pose={out.parent / f'{out.name}.poses.txt'}"], capsys)
    assert rc == 0, err
    return json.loads((out / "cameras.json").read_text())


def test_a_utm_pose_prior_gives_the_outputs_of_the_same_trajectory_at_the_origin(
    small_capture, guided_ckpt, tmp_path, capsys
):
    import trimesh

    c2w = np.loadtxt(small_capture / "poses.txt").reshape(-1, 4, 4)
    shifted = c2w.copy()
    shifted[:, :3, 3] += UTM
    near = _reconstruct_with_poses(small_capture / "images", c2w, guided_ckpt, tmp_path / "near", capsys)
    far = _reconstruct_with_poses(small_capture / "images", shifted, guided_ckpt, tmp_path / "far", capsys)
    assert far["world_frame"] == near["world_frame"] == "pose prior world"
    for a, b in zip(near["frames"], far["frames"], strict=True):
        pa, pb = np.array(a["c2w"]), np.array(b["c2w"])
        assert np.abs(pb[:3, :3] - pa[:3, :3]).max() < 1e-6
        assert np.abs(pb[:3, 3] - UTM - pa[:3, 3]).max() < 1e-6  # metres
        assert np.abs(np.array(b["c2w_prior"])[:3, 3] - UTM - np.array(a["c2w_prior"])[:3, 3]).max() < 1e-6
    for name in ("0000", "0002"):
        da, db = (np.load(tmp_path / run / "depth" / f"{name}.npy") for run in ("near", "far"))
        assert np.abs(da - db).max() < 1e-5
    sa, sb = (json.loads((tmp_path / run / "summary.json").read_text()) for run in ("near", "far"))
    assert sa["points_exported"] == sb["points_exported"] > 0
    # points.ply stores float32 (trimesh): at 5e6 m one step is 0.5 m, so the cloud is compared
    # within that step; the streamed points (float32 relative to the first camera) lose nothing
    qa, qb = (np.asarray(trimesh.load(tmp_path / run / "points.ply").vertices) for run in ("near", "far"))
    step = float(np.spacing(np.float32(UTM.max())))
    assert np.abs(qb - UTM - qa).max() <= step
    # COLMAP's points3D.txt has 9 significant digits (1 cm at 5e6 m): the float32 points streamed
    # relative to the first camera keep that (streamed as world coordinates they were 0.5 m steps)
    ca, cb = (np.loadtxt(tmp_path / run / "colmap" / "points3D.txt", usecols=(1, 2, 3)) for run in ("near", "far"))
    assert len(ca) == len(cb) > 0 and np.abs(cb - UTM - ca).max() < 0.011
    assert not (tmp_path / "far" / ".points.bin").exists()


def test_utm_poses_in_float64_pass_the_pose_rules_float32_keep_the_tighter_limit():
    import torch

    from gcut3r.guidance import PriorError
    from modalities.pose import check_pose

    c2w = torch.eye(4, dtype=torch.float64)[None].clone()
    c2w[0, :3, 3] = torch.tensor([500000.0, 9_999_999.0, 100.0])
    check_pose(c2w, torch.tensor([True]), "prior")  # a UTM northing in the southern hemisphere
    with pytest.raises(PriorError, match=r"more than 1e\+06 m from the world origin \(float64 poses may lie up to 1e8"):
        check_pose(c2w.float(), torch.tensor([True]), "prior")
    c2w[0, 1, 3] = 2e8
    with pytest.raises(PriorError, match=r"more than 1e\+08 m"):
        check_pose(c2w, torch.tensor([True]), "prior")
    c2w[0, 1, 3] = float("nan")
    with pytest.raises(PriorError, match="NaN"):
        check_pose(c2w, torch.tensor([True]), "prior")


# ----------------------------------------------------------------------------- damaged frames


def _capture_copy(small_capture: Path, tmp_path: Path) -> Path:
    import shutil

    images = tmp_path / "images"
    shutil.copytree(small_capture / "images", images)
    return images


def test_a_truncated_frame_is_refused_before_anything_is_written(small_capture, guided_ckpt, tmp_path, capsys):
    images = _capture_copy(small_capture, tmp_path)
    last = images / "0002.png"
    data = last.read_bytes()
    last.write_bytes(data[: len(data) * 2 // 3])  # the header intact, the end (and IEND) cut off
    out = tmp_path / "out"
    rc, err = _rc(["reconstruct", images, "--ckpt", guided_ckpt, "--out", out, "--size", "224"], capsys)
    assert rc == 2 and "0002.png is a truncated PNG" in err and "\n" not in err.strip(), err
    assert not out.exists()


def test_a_capture_file_name_with_a_newline_is_refused_before_anything_is_written(
    small_capture, guided_ckpt, tmp_path, capsys
):
    """A frame's name is written into cameras.json and the COLMAP / nerfstudio exports: a name
    with a control character (legal on Linux) is refused up front, naming the file."""
    images = _capture_copy(small_capture, tmp_path)
    (images / "0001.png").rename(images / "00\n01.png")
    out = tmp_path / "out"
    rc, err = _rc(["reconstruct", images, "--ckpt", guided_ckpt, "--out", out, "--size", "224"], capsys)
    assert rc == 2 and "is not a plain file name (holds a control character)" in err, err
    assert "rename the file" in err and not out.exists()


def test_a_frame_that_fails_to_decode_leaves_a_run_marked_incomplete(small_capture, guided_ckpt, tmp_path, capsys):
    """Damage only decoding finds (scan data garbled behind an intact end): the frames before it
    stay, summary.json says ``"complete": false`` with the error, nothing looks finished."""
    images = _capture_copy(small_capture, tmp_path)
    last = images / "0002.png"
    data = bytearray(last.read_bytes())
    data[200:-40] = bytes(len(data) - 240)  # zeros over the compressed pixels; IEND kept
    last.write_bytes(bytes(data))
    out = tmp_path / "out"
    rc, err = _rc(["reconstruct", images, "--ckpt", guided_ckpt, "--out", out, "--size", "224"], capsys)
    assert rc == 2 and "0002.png" in err and "\n" not in err.strip(), err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and "0002.png" in summary["error"] and summary["frames"] == 2
    assert not (out / ".points.bin").exists() and not (out / "cameras.json").exists()
    assert not (out / "points.ply").exists()
    assert len((out / "cameras.partial.jsonl").read_text().splitlines()) == 2  # kept, named partial
    assert len((out / "trajectory.txt").read_text().splitlines()) == 3  # the header, 2 poses
    # a finished run says so
    good = tmp_path / "good"
    assert (
        _rc(["reconstruct", small_capture / "images", "--ckpt", guided_ckpt, "--out", good, "--size", "224"], capsys)[0]
        == 0
    )
    assert json.loads((good / "summary.json").read_text())["complete"] is True


def test_a_failing_export_keeps_the_cameras_and_is_marked_incomplete(
    small_capture, guided_ckpt, tmp_path, capsys, monkeypatch
):
    import gcut3r.inference.reconstruct as reconstruct

    def full_disk(path, points, colors):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(reconstruct, "write_point_cloud", full_disk)
    out = tmp_path / "out"
    with pytest.raises(OSError, match="No space left"):
        main([str(a) for a in ["reconstruct", small_capture / "images", "--ckpt", guided_ckpt, "--out", out]])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and "No space left" in summary["error"] and summary["frames"] == 3
    assert (out / "cameras.json").is_file() and len((out / "trajectory.txt").read_text().splitlines()) == 4
    assert not (out / ".points.bin").exists()
