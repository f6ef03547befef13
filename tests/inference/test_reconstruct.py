"""``gcut3r reconstruct`` end to end on a rendered capture with a tiny model."""

from __future__ import annotations

import gc
import json
import tracemalloc
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import trimesh

import gcut3r
from gcut3r.backbone.pose_encoding import pose_encoding_to_c2w
from gcut3r.geometry import plan_transform, to_model_image
from gcut3r.inference import ReconstructOptions, Reconstructor
from gcut3r.io import FrameSource
from gcut3r.io.tum import c2w_to_tum_row as c2w_to_tum
from tests.inference.conftest import write_capture
from workflows.cli import main


def _run(*args: str) -> int:
    return main(["reconstruct", *map(str, args), "--no-progress"])


def test_outputs_and_consistency(capture, guided_ckpt, tmp_path: Path):
    root = capture["root"]
    clip = capture["clip"]
    # priors for some frames only: poses for frames 0, 2, 5 (TUM, index column), depth for 1 and 3;
    # the modalities' aliases (--intrinsics, --poses, --depth) and the generic --prior read the same
    rows = [[i, *c2w_to_tum(clip.c2w[i].astype(np.float64))] for i in (0, 2, 5)]
    np.savetxt(tmp_path / "poses_tum.txt", rows)
    (tmp_path / "depth").mkdir()
    for i in (1, 3):
        (tmp_path / "depth" / f"{i:04d}.png").write_bytes((root / "depth" / f"{i:04d}.png").read_bytes())
    out = tmp_path / "out"
    rc = _run(
        root / "images",
        "--ckpt",
        guided_ckpt,
        "--out",
        out,
        "--intrinsics",
        root / "K.txt",
        "--prior",
        f"pose={tmp_path / 'poses_tum.txt'}",
        "--depth",
        tmp_path / "depth",
        "--depth-scale",
        "0.001",
        "--size",
        "224",
    )
    assert rc == 0
    for f in (
        "points.ply",
        "scene.glb",
        "trajectory.txt",
        "cameras.json",
        "preview.png",
        "summary.json",
        "colmap/cameras.txt",
        "colmap/images.txt",
        "colmap/points3D.txt",
    ):
        assert (out / f).is_file(), f
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 8
    assert summary["priors"] == {"intrinsics": 8, "pose": 3, "depth": 2}
    assert summary["world_frame"] == "pose prior world"

    # the outputs are the model's: rerun the same views through model.step by hand
    model = gcut3r.load_model(guided_ckpt)
    t = plan_transform(128, 96, size=224)
    K = t.intrinsics(clip.intrinsics[0].astype(np.float64))
    state, depth0, c2w_rel = None, [], []
    for i in range(8):
        rgb = cv2.cvtColor(cv2.imread(str(root / "images" / f"{i:04d}.png")), cv2.COLOR_BGR2RGB)
        view = {
            "img": torch.from_numpy(to_model_image(t.image(rgb)))[None],
            "priors": {"intrinsics": {"camera_intrinsics": torch.tensor(K, dtype=torch.float32)[None]}},
        }
        if i in (0, 2, 5):
            view["priors"]["pose"] = {"camera_pose": torch.tensor(clip.c2w[i], dtype=torch.float32)[None]}
        if i in (1, 3):
            d = t.depth(
                cv2.imread(str(root / "depth" / f"{i:04d}.png"), cv2.IMREAD_UNCHANGED).astype(np.float32) / 1000
            )
            view["priors"]["depth"] = {
                "depthmap": torch.from_numpy(d)[None],
                "valid_mask": torch.from_numpy(d > 0)[None],
            }
        with torch.inference_mode():
            o, state = model.step(view, state)
        depth0.append(o["pts3d_in_self_view"][0, ..., 2].numpy())
        c2w_rel.append(pose_encoding_to_c2w(o["camera_pose"][0].double()).numpy())
    for i in range(8):
        np.testing.assert_allclose(np.load(out / "depth" / f"{i:04d}.npy"), depth0[i], rtol=1e-5, atol=1e-6)
        png = cv2.imread(str(out / "depth" / f"{i:04d}.png"), cv2.IMREAD_UNCHANGED)
        assert png.dtype == np.uint16 and png.shape == (224, 224)
        ok = png > 0
        np.testing.assert_allclose(png[ok] * 1e-3, depth0[i][ok], atol=0.5e-3 + 1e-6)

    cams = json.loads((out / "cameras.json").read_text())
    P0 = clip.c2w[0].astype(np.float64)
    for i, fr in enumerate(cams["frames"]):
        np.testing.assert_allclose(np.array(fr["c2w"]), P0 @ c2w_rel[i], atol=1e-5)  # world = P0 x first-camera
        np.testing.assert_allclose(np.array(fr["K"]), K, atol=1e-9)
        np.testing.assert_allclose(np.array(fr["K_input"]), clip.intrinsics[0], atol=1e-4)
        assert fr["K_source"] == "prior"

    # the trajectory reads in evo and equals cameras.json
    from evo.tools import file_interface

    traj = file_interface.read_tum_trajectory_file(str(out / "trajectory.txt"))
    np.testing.assert_allclose(np.stack(traj.poses_se3), np.array([f["c2w"] for f in cams["frames"]]), atol=1e-6)

    # point cloud: PLY and GLB hold the same coloured points
    ply = trimesh.load(out / "points.ply")
    assert len(ply.vertices) == summary["points_exported"] > 0
    glb = trimesh.load(out / "scene.glb")
    geom = next(iter(glb.geometry.values()))
    np.testing.assert_allclose(np.sort(np.asarray(geom.vertices)[:, 0]), np.sort(ply.vertices[:, 0]), atol=1e-5)

    # COLMAP images are world-to-camera
    line = (out / "colmap/images.txt").read_text().splitlines()[4].split()
    qw, qx, qy, qz, tx, ty, tz = map(float, line[1:8])
    R = trimesh.transformations.quaternion_matrix([qw, qx, qy, qz])[:3, :3]
    w2c = np.linalg.inv(np.array(cams["frames"][0]["c2w"]))
    np.testing.assert_allclose(R, w2c[:3, :3], atol=1e-6)
    np.testing.assert_allclose([tx, ty, tz], w2c[:3, 3], atol=1e-5)
    assert cv2.imread(str(out / "preview.png")).shape == (720, 960, 3)


def test_priors_change_guided_outputs(capture, guided_ckpt, tmp_path: Path):
    root = capture["root"]
    args = ["--ckpt", guided_ckpt, "--size", "224", "--max-frames", "3"]
    assert _run(root / "images", "--out", tmp_path / "a", *args) == 0
    assert _run(root / "images", "--out", tmp_path / "b", *args, "--depth", root / "depth") == 0
    a, b = (np.load(tmp_path / x / "depth" / "0001.npy") for x in ("a", "b"))
    assert np.abs(a - b).max() > 1e-4
    cams = json.loads((tmp_path / "a" / "cameras.json").read_text())
    assert cams["world_frame"] == "first camera" and cams["frames"][0]["K_source"] == "estimated"


def test_video_input(capture, guided_ckpt, tmp_path: Path):
    clip = capture["clip"]
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (128, 96))
    for img in clip.images:
        writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    writer.release()
    out = tmp_path / "out"
    assert _run(path, "--ckpt", guided_ckpt, "--out", out, "--stride", "2", "--size", "224") == 0
    cams = json.loads((out / "cameras.json").read_text())
    assert [f["name"] for f in cams["frames"]] == [f"frame_{i:06d}" for i in (0, 2, 4, 6)]
    assert [f["timestamp"] for f in cams["frames"]] == pytest.approx([0.0, 0.2, 0.4, 0.6])


def test_memory_is_flat_in_sequence_length(tmp_path: Path, guided_ckpt):
    """No per-frame tensor or array outlives its frame: the live tensors after frame 16 are those after
    frame 4, and traced Python/numpy memory grows by less than 0.3 MB from frame 10 to 16 (only the
    per-frame camera records, ~1 kB each, are kept; each frame's arrays are ~2.5 MB)."""
    cap = write_capture(tmp_path / "long", views=18, seed=5)
    model = gcut3r.load_model(guided_ckpt)
    rec = Reconstructor(model, tmp_path / "out", ReconstructOptions(size=224, progress=False, max_points=20_000))
    seen: dict[int, int] = {}
    grown: list[int] = []

    def probe(i: int) -> None:
        if i not in (4, 10, 16):
            return
        gc.collect()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # isinstance on every object touches deprecated torch aliases
            seen[i] = sum(1 for o in gc.get_objects() if isinstance(o, torch.Tensor))
        if i == 4:
            tracemalloc.start()
        else:  # both readings include the current frame's arrays
            grown.append(tracemalloc.get_traced_memory()[0])

    try:
        rec.run(FrameSource(cap["root"] / "images"), {}, on_frame=probe)
    finally:
        tracemalloc.stop()
    assert seen[16] == seen[4]
    growth = grown[1] - grown[0]
    assert growth < 300_000, f"traced memory grew by {growth / 1e6:.2f} MB over 6 frames"


def test_checkpoint_errors_and_early_rejection(capture, plain_ckpt, guided_ckpt, tmp_path: Path, capsys):
    root = capture["root"]
    assert _run(root / "images", "--out", tmp_path / "o") == 2
    err = capsys.readouterr().err
    assert "official CUT3R checkpoints" in err and "gcut3r.load_model" in err
    assert _run(root / "images", "--ckpt", tmp_path / "missing.pth", "--out", tmp_path / "o") == 2
    assert "does not exist" in capsys.readouterr().err
    # priors for a plain CUT3R checkpoint: refused before anything is written
    assert _run(root / "images", "--ckpt", plain_ckpt, "--out", tmp_path / "o", "--depth", root / "depth") == 2
    assert "plain CUT3R without guidance" in capsys.readouterr().err
    # 8 images, 5 poses
    np.savetxt(tmp_path / "p.txt", np.tile(np.eye(4).reshape(1, 16), (5, 1)))
    assert _run(root / "images", "--ckpt", guided_ckpt, "--out", tmp_path / "o", "--poses", tmp_path / "p.txt") == 2
    assert "5 poses but the input has 8 frames" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def _cloud(out: Path) -> np.ndarray:
    return np.asarray(trimesh.load(out / "points.ply").vertices)


def _rows(points: np.ndarray) -> set[tuple[float, ...]]:
    return {tuple(p) for p in np.round(points, 6)}


def test_cloud_filters_masks_alpha_percentile_and_voxels(capture, plain_ckpt, tmp_path: Path):
    """The export filters end to end: no point from a masked pixel (a masks folder, or the alpha
    channel of RGBA inputs: the same cloud), the percentile keeps its exact share, voxels hold
    one point each, and summary.json counts what each filter removed."""
    root = capture["root"]
    common = ["--ckpt", plain_ckpt, "--size", "224", "--max-frames", "3", "--conf-threshold", "1.0"]
    assert _run(root / "images", *common, "--out", tmp_path / "all") == 0
    everything = _cloud(tmp_path / "all")
    total = json.loads((tmp_path / "all" / "summary.json").read_text())["points_exported"]
    assert total == len(everything) > 0

    h, w = cv2.imread(str(root / "images" / "0000.png")).shape[:2]
    masks = tmp_path / "masks"
    masks.mkdir()
    rgba = tmp_path / "rgba"
    rgba.mkdir()
    keep = np.zeros((h, w), np.uint8)
    keep[:, : w // 2] = 255  # the left half is kept
    for i in range(3):
        cv2.imwrite(str(masks / f"{i:04d}.png"), keep)
        bgr = cv2.imread(str(root / "images" / f"{i:04d}.png"))
        cv2.imwrite(str(rgba / f"{i:04d}.png"), np.dstack([bgr, keep]))
    assert _run(root / "images", *common, "--out", tmp_path / "masked", "--masks", masks) == 0
    masked = _cloud(tmp_path / "masked")
    summary = json.loads((tmp_path / "masked" / "summary.json").read_text())
    assert 0 < len(masked) < total and summary["points_removed"]["masked"] == total - len(masked)
    assert _rows(masked) <= _rows(everything)  # the same model outputs, fewer pixels
    assert _run(rgba, *common, "--out", tmp_path / "alpha") == 0
    assert np.array_equal(_cloud(tmp_path / "alpha"), masked)
    black = tmp_path / "black"
    black.mkdir()
    for i in range(3):
        cv2.imwrite(str(black / f"{i:04d}.png"), np.zeros((h, w), np.uint8))
    assert _run(root / "images", *common, "--out", tmp_path / "none", "--masks", black) == 0
    assert json.loads((tmp_path / "none" / "summary.json").read_text())["points_exported"] == 0

    assert _run(root / "images", *common, "--out", tmp_path / "p30", "--conf-percentile", "30") == 0
    p30 = json.loads((tmp_path / "p30" / "summary.json").read_text())
    assert p30["points_exported"] == total - int(np.floor(total * 0.3))
    assert p30["points_removed"]["conf_percentile"] == int(np.floor(total * 0.3))

    voxel = 0.05 * float(np.ptp(everything, axis=0).max())
    assert _run(root / "images", *common, "--out", tmp_path / "vox", "--voxel-size", str(voxel)) == 0
    cells = np.floor(_cloud(tmp_path / "vox") / voxel).astype(np.int64)
    assert len(np.unique(cells, axis=0)) == len(cells) == len(np.unique(np.floor(everything / voxel), axis=0))

    # errors are one line naming the option and the file
    assert _run(root / "images", *common, "--out", tmp_path / "bad", "--masks", tmp_path / "nowhere") == 2
    (masks / "0001.png").unlink()
    assert _run(root / "images", *common, "--out", tmp_path / "bad2", "--masks", masks) == 2


def test_a_failure_keeps_what_the_frames_gave(capture, plain_ckpt, tmp_path: Path, monkeypatch):
    """The trajectory and the cameras are written as the frames stream: a run that fails after
    frame 3 leaves 4 poses and 4 camera records; a failing cloud export leaves cameras.json,
    trajectory.txt and summary.json complete; an empty cloud is a warning, not an error."""
    model = gcut3r.load_model(plain_ckpt)
    opts = ReconstructOptions(size=224, progress=False)

    def stop_after_3(frame):
        if frame.position == 3:
            raise KeyboardInterrupt  # as a user's Ctrl-C

    with pytest.raises(KeyboardInterrupt):
        Reconstructor(model, tmp_path / "cut", opts).run(FrameSource(capture["root"] / "images"), observer=stop_after_3)
    rows = np.loadtxt(tmp_path / "cut" / "trajectory.txt")
    assert rows.shape == (4, 8)
    records = [json.loads(line) for line in (tmp_path / "cut" / "cameras.partial.jsonl").read_text().splitlines()]
    assert [r["name"] for r in records] == ["0000", "0001", "0002", "0003"]
    np.testing.assert_allclose(rows[:, 1:4], [np.array(r["c2w"])[:3, 3] for r in records], rtol=1e-8)

    import gcut3r.inference.reconstruct as rec_module

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(rec_module, "write_point_cloud", broken)
    with pytest.raises(OSError, match="disk full"):
        Reconstructor(model, tmp_path / "late", opts).run(FrameSource(capture["root"] / "images"))
    meta = json.loads((tmp_path / "late" / "cameras.json").read_text())
    assert len(meta["frames"]) == 8 and not (tmp_path / "late" / "cameras.partial.jsonl").exists()
    assert json.loads((tmp_path / "late" / "summary.json").read_text())["frames"] == 8
    assert np.loadtxt(tmp_path / "late" / "trajectory.txt").shape == (8, 8)
    monkeypatch.undo()

    with pytest.warns(UserWarning, match="no point passed the filters"):
        s = Reconstructor(
            model, tmp_path / "empty", ReconstructOptions(size=224, progress=False, conf_threshold=1e9)
        ).run(FrameSource(capture["root"] / "images"))
    assert s.points_exported == 0 and (tmp_path / "empty" / "points.ply").is_file()


def _poses(out: Path) -> dict[str, np.ndarray]:
    """{frame name: (4, 4) c2w} of a reconstruction folder's cameras.json."""
    return {f["name"]: np.array(f["c2w"]) for f in json.loads((out / "cameras.json").read_text())["frames"]}


def _run_alone(model, capture, frames: list[int], root: Path) -> Path:
    """Reconstruct only ``frames`` of the capture (a fresh state on the first), into root/out."""
    folder = root / "images"
    folder.mkdir(parents=True)
    for j in frames:
        (folder / f"{j:04d}.png").write_bytes((capture["root"] / "images" / f"{j:04d}.png").read_bytes())
    Reconstructor(model, root / "out", ReconstructOptions(size=224, progress=False)).run(FrameSource(folder))
    return root / "out"


def test_reset_every_equals_independent_segments_chained(capture, plain_ckpt, tmp_path: Path):
    """``reset_every=3`` on 8 frames: segments [0 1 2], [2 3 4 5], [5 6 7] (the shared frame fed
    again first). Each frame's camera-frame outputs equal an independent run on its segment bit for
    bit; its pose is that run's, moved by the transform that puts the shared frame on its pose."""
    from gcut3r.inference.segments import segment_world

    model = gcut3r.load_model(plain_ckpt)
    opts = ReconstructOptions(size=224, progress=False, reset_every=3)
    s = Reconstructor(model, tmp_path / "chained", opts).run(FrameSource(capture["root"] / "images"))
    assert s.segments == 3 and s.frames == 8 and s.reset_every == 3
    chained = _poses(tmp_path / "chained")
    for seg in ([0, 1, 2], [2, 3, 4, 5], [5, 6, 7]):
        out = _run_alone(model, capture, seg, tmp_path / f"seg{seg[0]}")
        alone = _poses(out)
        shared = f"{seg[0]:04d}"
        world = segment_world(chained[shared], alone[shared]) if seg[0] else np.eye(4)
        for j in seg[1:] if seg[0] else seg:
            name = f"{j:04d}"
            a = np.load(tmp_path / "chained" / "depth" / f"{name}.npy")
            b = np.load(out / "depth" / f"{name}.npy")
            assert np.array_equal(a, b), name  # bit for bit
            np.testing.assert_allclose(chained[name], world @ alone[name], atol=1e-9)


def test_reset_overlap_fits_a_similarity_over_the_shared_frames(capture, plain_ckpt, tmp_path: Path):
    """``reset_every=3, reset_overlap=2`` on 8 frames: segments [0 1 2], [1 2 | 3 4 5], [4 5 | 6 7]
    (two frames re-read). Each new frame is its independent segment run moved by the Sim(3) that
    the re-read frames give: depths x s, poses through (T, s)."""
    from gcut3r.inference.segments import apply_chain, chain_segment

    model = gcut3r.load_model(plain_ckpt)
    opts = ReconstructOptions(size=224, progress=False, reset_every=3, reset_overlap=2)
    s = Reconstructor(model, tmp_path / "chained", opts).run(FrameSource(capture["root"] / "images"))
    assert s.segments == 3 and s.frames == 8 and s.reset_overlap == 2 and len(s.segment_scales) == 2
    chained = _poses(tmp_path / "chained")
    depth = lambda out, j: np.load(out / "depth" / f"{j:04d}.npy")  # noqa: E731
    for k, (read, start, seg) in enumerate(([1, 3, [1, 2, 3, 4, 5]], [4, 6, [4, 5, 6, 7]])):
        out = _run_alone(model, capture, seg, tmp_path / f"seg{read}")
        alone = _poses(out)
        shared = range(read, start)
        T, sc = chain_segment(
            [chained[f"{j:04d}"] for j in shared],
            [alone[f"{j:04d}"] for j in shared],
            [depth(tmp_path / "chained", j) for j in shared],
            [depth(out, j) for j in shared],
        )
        assert sc == pytest.approx(s.segment_scales[k], rel=1e-12) and sc > 0
        for j in seg[start - read :]:
            name = f"{j:04d}"
            np.testing.assert_allclose(depth(tmp_path / "chained", j), depth(out, j) * sc, rtol=1e-6)
            np.testing.assert_allclose(chained[name], apply_chain(alone[name], T, sc), atol=1e-9)


def test_chaining_ground_truth_poses_reproduces_them():
    """A perfect model on a long walk: each segment predicts poses relative to its first (shared)
    frame, in a frame of its own (an arbitrary rigid gauge); chaining through the shared frames
    gives back the walk (64 frames, resets every 8)."""
    from gcut3r.geometry.rotations import axis_angle_to_matrix_np
    from gcut3r.inference.segments import segment_world

    rng = np.random.default_rng(0)
    walk = [np.eye(4)]
    for _ in range(63):
        step = np.eye(4)
        axis = rng.normal(size=3)
        step[:3, :3] = axis_angle_to_matrix_np(axis / np.linalg.norm(axis), float(np.radians(rng.uniform(0, 5))))
        step[:3, 3] = rng.normal(scale=0.1, size=3)
        walk.append(walk[-1] @ step)

    def rigid() -> np.ndarray:
        T = np.eye(4)
        axis = rng.normal(size=3)
        T[:3, :3] = axis_angle_to_matrix_np(axis / np.linalg.norm(axis), float(rng.uniform(0, np.pi)))
        T[:3, 3] = rng.normal(size=3)
        return T

    got = {}
    world, start, gauge = np.eye(4), 0, np.eye(4)
    for i in range(64):
        if i and i % 8 == 0:  # shared frame i - 1 fed again; each segment has its own frame (gauge)
            start, gauge = i - 1, rigid()
            world = segment_world(got[start], gauge)  # the shared frame's prediction is the gauge
        got[i] = world @ gauge @ np.linalg.inv(walk[start]) @ walk[i]
    for i in range(64):
        np.testing.assert_allclose(got[i], walk[i], atol=1e-9)


def test_exported_records_are_read_in_chunks(tmp_path: Path):
    """The end-of-run read of the selected records from the streamed point file: the same records
    as indexing the whole file, across chunk boundaries, for empty, edge and random selections."""
    from gcut3r.inference.reconstruct import _POINT_RECORD, read_records

    rng = np.random.default_rng(0)
    records = np.zeros(10_001, _POINT_RECORD)
    records["xyz"] = rng.normal(size=(len(records), 3))
    records["rgb"] = rng.integers(0, 256, size=(len(records), 3))
    records["conf"] = rng.uniform(1, 3, size=len(records))
    path = tmp_path / "points.bin"
    records.tofile(path)
    for idx in ([], [0, 999, 1000, 1001, 10_000], np.sort(rng.choice(len(records), 500, replace=False))):
        idx = np.asarray(idx, np.int64)
        assert np.array_equal(read_records(path, idx, chunk=1000), records[idx])


def test_compile_flag_compiles_the_model(capture, plain_ckpt, tmp_path: Path, monkeypatch):
    """``reconstruct --compile`` hands the model to ``compile_blocks`` before streaming (recorded
    here, not compiled: that takes minutes on the CPU; tests/backbone/test_compile.py compiles)."""
    from gcut3r.backbone.model import CUT3R

    compiled = []
    monkeypatch.setattr(CUT3R, "compile_blocks", lambda self, *a, **k: compiled.append(type(self).__name__) or self)
    assert _run(capture["root"] / "images", "--ckpt", plain_ckpt, "--out", tmp_path / "out", "--compile") == 0
    assert compiled == ["CUT3R"] and (tmp_path / "out" / "cameras.json").is_file()
