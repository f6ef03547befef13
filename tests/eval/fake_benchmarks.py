"""Tiny fake benchmark trees in the official raw layouts, rendered from procedural scenes (so the
GT depth, intrinsics and poses are consistent). Frames the protocols skip are empty placeholder
files: the readers only count them."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from datamodules.synthetic.scenes import SceneConfig, render_clip
from gcut3r.eval.benchmarks.nrgbd import GL_TO_CV
from gcut3r.eval.benchmarks.sintel import write_cam, write_dpt
from gcut3r.geometry import scale_intrinsics_np
from gcut3r.io.tum import c2w_to_tum_row as c2w_to_tum


def _clip(seed: int, w: int, h: int, views: int, focal: float | None = None):
    fov = 2 * math.degrees(math.atan((w / 2) / focal)) if focal else 60.0
    cfg = SceneConfig(height=h, width=w, num_views=views, outdoor_probability=0.0, fov_range=(fov, fov))
    return render_clip(seed, cfg)


def _rgb(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


def _png16(path: Path, depth: np.ndarray, scale: float) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.round(depth / scale).clip(0, 65535).astype(np.uint16))


def make_7scenes(root: Path) -> None:
    for k, (scene, n) in enumerate((("chess", 401), ("fire", 201))):
        seq = root / "7scenes" / scene / "seq-01"
        seq.mkdir(parents=True)
        (root / "7scenes" / scene / "TestSplit.txt").write_text("sequence1\n")
        keys = list(range(0, n, 200))
        clip = _clip(10 + k, 640, 480, len(keys), focal=525.0)
        for i in range(n):
            stem = seq / f"frame-{i:06d}"
            if i in keys:
                j = keys.index(i)
                _rgb(Path(f"{stem}.color.png"), clip.images[j])
                _png16(Path(f"{stem}.depth.proj.png"), clip.depth[j], 1e-3)
                np.savetxt(f"{stem}.pose.txt", clip.c2w[j].astype(np.float64))
            else:
                Path(f"{stem}.color.png").touch()


def make_nrgbd(root: Path) -> None:
    scene = root / "neural_rgbd" / "kitchen"
    n, keys = 4, [0, 2]
    clip = _clip(20, 640, 480, len(keys), focal=554.2562584220408)
    blocks = []
    for i in range(n):
        if i in keys:
            j = keys.index(i)
            _rgb(scene / "images" / f"img{i}.png", clip.images[j])
            _png16(scene / "depth" / f"depth{i}.png", clip.depth[j], 1e-3)
            blocks.append(clip.c2w[j].astype(np.float64) @ GL_TO_CV)  # stored in OpenGL axes
        else:
            (scene / "images" / f"img{i}.png").touch()
            blocks.append(np.eye(4))
    np.savetxt(scene / "poses.txt", np.concatenate(blocks))


def make_bonn(root: Path, views: int = 6, size: tuple[int, int] = (640, 480)) -> None:
    d = root / "bonn" / "rgbd_bonn_dataset" / "rgbd_bonn_balloon2"
    clip = _clip(30, size[0], size[1], views, focal=542.7 * size[0] / 640)
    rows = []
    for i in range(views):
        ts = 1548266469.0 + 0.033 * i
        _rgb(d / "rgb_110" / f"{ts:.6f}.png", clip.images[i])
        _png16(d / "depth_110" / f"{ts + 0.002:.6f}.png", clip.depth[i], 1 / 5000)
        rows.append([ts, *c2w_to_tum(clip.c2w[i].astype(np.float64))])
    np.savetxt(d / "groundtruth_110.txt", rows, fmt="%.9f")


def make_scannet(root: Path, views: int = 6, with_intrinsics: bool = True, bad_pose: int | None = 3) -> None:
    scene = root / "scannetv2" / "scene0707_00"
    clip = _clip(40, 640, 480, views, focal=580.0)
    sx, sy = 1296 / 640, 968 / 480
    poses = []
    for i in range(views):
        color = cv2.resize(clip.images[i], (1296, 968), interpolation=cv2.INTER_LINEAR)
        _rgb(scene / "color_90" / f"frame_{i:04d}.jpg", color)
        _png16(scene / "depth_90" / f"frame_{i:04d}.png", clip.depth[i], 1e-3)
        T = clip.c2w[i].astype(np.float64)
        poses.append(np.full(16, -np.inf) if i == bad_pose else T.reshape(16))
    np.savetxt(scene / "pose_90.txt", poses)
    if with_intrinsics:
        K = scale_intrinsics_np(clip.intrinsics[0], sx, sy)
        K4 = np.eye(4)
        K4[:3, :3] = K
        (scene / "intrinsic").mkdir()
        np.savetxt(scene / "intrinsic" / "intrinsic_color.txt", K4)


def make_tum(root: Path, views: int = 6) -> None:
    d = root / "tum" / "rgbd_dataset_freiburg3_walking_xyz"
    clip = _clip(50, 640, 480, views, focal=537.0)
    rows = []
    for i in range(views):
        ts = 1341846313.0 + 0.1 * i
        _rgb(d / "rgb_90" / f"{ts:.6f}.png", clip.images[i])
        _png16(d / "depth" / f"{ts + 0.011:.6f}.png", clip.depth[i], 1 / 5000)
        rows.append([ts + 0.004, *c2w_to_tum(clip.c2w[i].astype(np.float64))])
    np.savetxt(d / "groundtruth_90.txt", rows, fmt="%.9f")


def make_sintel(root: Path, views: int = 5) -> None:
    base = root / "sintel" / "training"
    clip = _clip(60, 1024, 436, views, focal=700.0)
    for i in range(views):
        name = f"frame_{i + 1:04d}"
        _rgb(base / "final" / "alley_2" / f"{name}.png", clip.images[i])
        (base / "depth" / "alley_2").mkdir(parents=True, exist_ok=True)
        (base / "camdata_left" / "alley_2").mkdir(parents=True, exist_ok=True)
        write_dpt(base / "depth" / "alley_2" / f"{name}.dpt", clip.depth[i])
        write_cam(base / "camdata_left" / "alley_2" / f"{name}.cam", clip.intrinsics[i], clip.c2w[i].astype(np.float64))


def make_all(root: Path) -> Path:
    for make in (make_7scenes, make_nrgbd, make_bonn, make_scannet, make_tum, make_sintel):
        make(root)
    return root


def make_kitti(root: Path, views: int = 3, size: tuple[int, int] = (128, 40)) -> None:
    """One drive of the gathered KITTI selection (RGB + 16-bit depth x 256)."""
    base = root / "kitti" / "depth_selection" / "val_selection_cropped"
    clip = _clip(70, size[0], size[1], views, focal=0.6 * size[0])
    drive = "2011_09_26_drive_0002_sync_02"
    for i in range(views):
        _rgb(base / "image_gathered" / drive / f"{i:010d}.png", clip.images[i])
        _png16(base / "groundtruth_depth_gathered" / drive / f"{i:010d}.png", clip.depth[i], 1 / 256)


def make_frame_counting_tree(root: Path, n: int = 30) -> Path:
    """Benchmarks with ``n``-frame sequences of placeholder images (readers count frames without
    decoding them): Bonn (balloon2, crowd2 and a non-protocol folder), ScanNet (2 scenes), TUM
    (1 sequence), Sintel (alley_2 of the pose list and alley_1, which is not in it), KITTI (1
    drive), 7-Scenes (chess, 1000 frames) and NRGBD (kitchen, 1200 frames)."""
    for name in ("balloon2", "crowd2", "extra"):
        d = root / "bonn" / "rgbd_bonn_dataset" / f"rgbd_bonn_{name}"
        for sub in ("rgb_110", "depth_110"):
            (d / sub).mkdir(parents=True)
            for i in range(n):
                (d / sub / f"{1548266469.0 + 0.033 * i:.6f}.png").touch()
        np.savetxt(d / "groundtruth_110.txt", [[i, 0, 0, 0, 0, 0, 0, 1] for i in range(n)])
    for scene in ("scene0707_00", "scene0708_00"):
        d = root / "scannetv2" / scene
        (d / "color_90").mkdir(parents=True)
        for i in range(n):
            (d / "color_90" / f"frame_{i:04d}.jpg").touch()
        np.savetxt(d / "pose_90.txt", np.tile(np.eye(4).reshape(1, 16), (n, 1)))
    d = root / "tum" / "rgbd_dataset_freiburg3_walking_xyz"
    (d / "rgb_90").mkdir(parents=True)
    for i in range(n):
        (d / "rgb_90" / f"{1341846313.0 + 0.1 * i:.6f}.png").touch()
    np.savetxt(d / "groundtruth_90.txt", [[1341846313.0 + 0.1 * i, 0, 0, 0, 0, 0, 0, 1] for i in range(n)])
    for seq in ("alley_1", "alley_2"):
        (root / "sintel" / "training" / "final" / seq).mkdir(parents=True)
        for i in range(n):
            (root / "sintel" / "training" / "final" / seq / f"frame_{i + 1:04d}.png").touch()
    base = root / "kitti" / "depth_selection" / "val_selection_cropped"
    for sub in ("image_gathered", "groundtruth_depth_gathered"):
        (base / sub / "drive_a").mkdir(parents=True)
        for i in range(n):
            (base / sub / "drive_a" / f"{i:010d}.png").touch()
    seq = root / "7scenes" / "chess" / "seq-01"
    seq.mkdir(parents=True)
    (root / "7scenes" / "chess" / "TestSplit.txt").write_text("sequence1\n")
    for i in range(1000):
        (seq / f"frame-{i:06d}.color.png").touch()
        if i % 200 == 0:
            np.savetxt(seq / f"frame-{i:06d}.pose.txt", np.eye(4))
    scene = root / "neural_rgbd" / "kitchen"
    (scene / "images").mkdir(parents=True)
    for i in range(1200):
        (scene / "images" / f"img{i}.png").touch()
    np.savetxt(scene / "poses.txt", np.tile(np.eye(4), (1200, 1)))
    return root
