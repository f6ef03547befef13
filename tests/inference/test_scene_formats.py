"""Scenes for 3DGS / NeRF tools: COLMAP binary and text models and nerfstudio's transforms.json,
checked against an independent parse of the files and COLMAP's pixel convention; end to end
through ``reconstruct --scene-format`` and ``gcut3r export-scene``."""

from __future__ import annotations

import json
import os
import struct

import cv2
import numpy as np
import pytest

from gcut3r.geometry.rotations import quaternion_to_matrix_np
from gcut3r.inference.scene_formats import (
    SceneCamera,
    cameras_from_transforms,
    nerfstudio_transforms,
    read_colmap_binary,
    write_colmap_binary,
    write_colmap_text,
)
from tests.inference.conftest import write_capture
from workflows.cli import main


@pytest.fixture
def scene(capture):
    clip = capture["clip"]
    h, w = clip.images.shape[1:3]
    cams = []
    for i in range(4):
        c2w = clip.c2w[i].astype(np.float64)
        u, _, vt = np.linalg.svd(c2w[:3, :3])  # the float32 rotation made orthonormal in float64
        c2w[:3, :3] = u @ vt
        cams.append(SceneCamera(f"{i:04d}.png", w, h, clip.intrinsics[i].astype(np.float64), c2w))
    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 3))
    colors = rng.integers(0, 256, size=(50, 3)).astype(np.uint8)
    return cams, points, colors


def test_binary_model_round_trips(scene, tmp_path):
    cams, points, colors = scene
    write_colmap_binary(tmp_path, cams, points, colors)
    back, p, c = read_colmap_binary(tmp_path)
    assert [b.file for b in back] == [a.file for a in cams]
    for a, b in zip(cams, back, strict=True):
        assert (b.width, b.height) == (a.width, a.height)
        np.testing.assert_allclose(b.K, a.K, atol=1e-12)
        np.testing.assert_allclose(b.c2w, a.c2w, atol=1e-9)
    np.testing.assert_array_equal(p, points)
    np.testing.assert_array_equal(c, colors)
    # points3D.bin by hand: count, then 51-byte records (id, xyz, rgb, error, track length 0)
    raw = (tmp_path / "points3D.bin").read_bytes()
    assert len(raw) == 8 + 51 * len(points) and struct.unpack_from("<Q", raw)[0] == len(points)
    pid, x, y, z, r, g, b, err, track = struct.unpack_from("<Q3d3BdQ", raw, 8 + 51 * 7)
    assert (pid, track, err) == (8, 0, 0.0) and np.allclose((x, y, z), points[7]) and (r, g, b) == tuple(colors[7])


def _raw_first_camera(folder):
    """An independent parse of COLMAP's binary layout: first camera's params and first image's pose."""
    cam = (folder / "cameras.bin").read_bytes()
    cid, model, w, h = struct.unpack_from("<iiQQ", cam, 8)
    params = struct.unpack_from("<4d", cam, 8 + 24)
    img = (folder / "images.bin").read_bytes()
    _, qw, qx, qy, qz, tx, ty, tz, _ = struct.unpack_from("<i7di", img, 8)
    return (cid, model, w, h), np.array(params), np.array([qw, qx, qy, qz]), np.array([tx, ty, tz])


def test_points_project_to_their_pixels_in_colmaps_convention(scene, capture, tmp_path):
    """A ground-truth point seen at our integer pixel (u, v) projects with the file's PINHOLE
    camera and pose to (u + 0.5, v + 0.5): COLMAP's pixel centres."""
    cams, points, colors = scene
    write_colmap_binary(tmp_path, cams, points, colors)
    (cid, model, w, h), (fx, fy, cx, cy), q, t = _raw_first_camera(tmp_path)
    assert (cid, model, w, h) == (1, 1, cams[0].width, cams[0].height)
    clip = capture["clip"]
    depth = clip.depth[0].astype(np.float64)
    K, c2w = cams[0].K, cams[0].c2w
    vs, us = np.mgrid[0 : depth.shape[0] : 7, 0 : depth.shape[1] : 9]
    z = depth[vs, us]
    vs, us, z = vs[z > 0], us[z > 0], z[z > 0]  # pixels with a surface
    cam_pts = np.stack([(us - K[0, 2]) * z / K[0, 0], (vs - K[1, 2]) * z / K[1, 1], z], -1).reshape(-1, 3)
    world = cam_pts @ c2w[:3, :3].T + c2w[:3, 3]
    R = quaternion_to_matrix_np(q)
    x = world @ R.T + t
    u_c = fx * x[:, 0] / x[:, 2] + cx
    v_c = fy * x[:, 1] / x[:, 2] + cy
    assert np.abs(u_c - (us.ravel() + 0.5)).max() < 1e-4
    assert np.abs(v_c - (vs.ravel() + 0.5)).max() < 1e-4


def _pycolmap():
    """COLMAP's own reader (the dev extra installs it; CI must have it)."""
    try:
        import pycolmap
    except ImportError:
        if os.environ.get("CI"):
            raise
        pytest.skip("pycolmap is not installed (pip install -e '.[dev]')")
    return pycolmap


@pytest.mark.parametrize("kind", ["bin", "txt"])
def test_colmap_reads_the_model_back(scene, capture, tmp_path, kind):
    """pycolmap reads both models: the same cameras, poses, names, points and colours, and its
    own projection puts ground-truth surface points on their pixels + 0.5."""
    pycolmap = _pycolmap()
    cams, points, colors = scene
    (write_colmap_binary if kind == "bin" else write_colmap_text)(tmp_path, cams, points, colors)
    rec = pycolmap.Reconstruction(str(tmp_path))
    assert len(rec.images) == len(cams) and len(rec.points3D) == len(points)
    by_name = {im.name: im for im in rec.images.values()}
    assert sorted(by_name) == [c.file for c in cams]
    for c in cams:
        im = by_name[c.file]
        cam = rec.cameras[im.camera_id]
        assert cam.model_name == "PINHOLE" and (cam.width, cam.height) == (c.width, c.height)
        np.testing.assert_allclose(
            cam.calibration_matrix(), c.K + np.array([[0, 0, 0.5], [0, 0, 0.5], [0, 0, 0]]), atol=1e-9
        )
        w2c = np.vstack([im.cam_from_world().matrix(), [0, 0, 0, 1]])
        np.testing.assert_allclose(np.linalg.inv(w2c), c.c2w, atol=1e-9)
    got = sorted(rec.points3D.items())
    np.testing.assert_allclose(np.stack([p.xyz for _, p in got]), points, rtol=1e-8, atol=1e-12)
    np.testing.assert_array_equal(np.stack([p.color for _, p in got]), colors)
    # COLMAP's projection of the first camera's surface points
    clip, c = capture["clip"], cams[0]
    depth = clip.depth[0].astype(np.float64)
    vs, us = np.mgrid[0 : depth.shape[0] : 7, 0 : depth.shape[1] : 9]
    z = depth[vs, us]
    vs, us, z = vs[z > 0], us[z > 0], z[z > 0]
    K = c.K
    cam_pts = np.stack([(us - K[0, 2]) * z / K[0, 0], (vs - K[1, 2]) * z / K[1, 1], z], -1)
    world = cam_pts @ c.c2w[:3, :3].T + c.c2w[:3, 3]
    im = by_name[c.file]
    uv = np.stack([im.project_point(x) for x in world])
    assert np.abs(uv - np.stack([us + 0.5, vs + 0.5], -1)).max() < 1e-4


def test_text_model_matches_the_binary_one(scene, tmp_path):
    cams, points, colors = scene
    write_colmap_binary(tmp_path, cams, points, colors)
    write_colmap_text(tmp_path, cams, points, colors)
    _, params, q, t = _raw_first_camera(tmp_path)
    cam_line = (tmp_path / "cameras.txt").read_text().splitlines()[3].split()
    assert cam_line[1] == "PINHOLE" and np.allclose([float(v) for v in cam_line[4:]], params, rtol=1e-9)
    img_line = (tmp_path / "images.txt").read_text().splitlines()[4].split()
    np.testing.assert_allclose([float(v) for v in img_line[1:8]], [*q, *t], rtol=1e-9, atol=1e-12)
    assert img_line[9] == "0000.png"
    pts = np.loadtxt(tmp_path / "points3D.txt")
    np.testing.assert_allclose(pts[:, 1:4], points, rtol=1e-8)
    np.testing.assert_array_equal(pts[:, 4:7], colors)


def test_transforms_json_is_opengl_and_converts_back(scene):
    cams, _, _ = scene
    doc = nerfstudio_transforms(cams)
    for cam, fr in zip(cams, doc["frames"], strict=True):
        T = np.array(fr["transform_matrix"])
        np.testing.assert_allclose(T[:3, 3], cam.c2w[:3, 3])  # same centre
        np.testing.assert_allclose(T[:3, 2], -cam.c2w[:3, 2])  # OpenGL looks down -z
        np.testing.assert_allclose(T[:3, 1], -cam.c2w[:3, 1])  # and has y up
        assert fr["cx"] == pytest.approx(cam.K[0, 2] + 0.5) and (fr["w"], fr["h"]) == (cam.width, cam.height)
    for a, b in zip(cams, cameras_from_transforms(doc), strict=True):
        np.testing.assert_allclose(b.c2w, a.c2w, atol=1e-12)
        np.testing.assert_allclose(b.K, a.K, atol=1e-12)
    assert doc["ply_file_path"] == "sparse_pc.ply"


def test_reconstruct_scene_format_and_export_scene(tmp_path, guided_ckpt, capsys):
    cap = write_capture(tmp_path / "cap", views=4)
    out = tmp_path / "out"
    args = ["reconstruct", str(cap["root"] / "images"), "--ckpt", str(guided_ckpt), "--out", str(out), "--size", "224"]
    args += ["--no-progress", "--conf-threshold", "1.0", "--scene-format", "colmap-bin,colmap-txt,nerfstudio"]
    assert main(args) == 0
    scene = out / "scene"
    for name in (
        "sparse/0/cameras.bin",
        "sparse/0/images.bin",
        "sparse/0/points3D.txt",
        "transforms.json",
        "sparse_pc.ply",
    ):
        assert (scene / name).is_file(), name
    for i in range(4):  # the frames used, byte for byte
        assert (scene / "images" / f"{i:04d}.png").read_bytes() == (
            cap["root"] / "images" / f"{i:04d}.png"
        ).read_bytes()
    cams = json.loads((out / "cameras.json").read_text())["frames"]
    back, pts, _ = read_colmap_binary(scene / "sparse" / "0")
    for fr, b in zip(cams, back, strict=True):
        np.testing.assert_allclose(b.c2w, fr["c2w"], atol=1e-9)
        np.testing.assert_allclose(b.K, fr["K_input"], atol=1e-9)
    assert len(pts) > 0
    for fr, b in zip(cams, cameras_from_transforms(json.loads((scene / "transforms.json").read_text())), strict=True):
        np.testing.assert_allclose(b.c2w, fr["c2w"], atol=1e-12)
    # post hoc, another folder, one format; never into a non-empty folder unasked; typos are one line
    assert main(["export-scene", str(out), "--to", str(tmp_path / "ns"), "--formats", "nerfstudio"]) == 0
    assert sorted(p.name for p in (tmp_path / "ns").iterdir()) == ["images", "sparse_pc.ply", "transforms.json"]
    assert main(["export-scene", str(out), "--to", str(tmp_path / "ns")]) == 2
    assert "not empty" in capsys.readouterr().err
    assert main(["export-scene", str(out), "--to", str(tmp_path / "x"), "--formats", "colmap"]) == 2
    assert "unknown; choose from" in capsys.readouterr().err


def test_export_scene_from_a_video_decodes_the_frames_used(tmp_path, guided_ckpt):
    cap = write_capture(tmp_path / "cap", views=6)
    video = tmp_path / "walk.avi"
    frames = [cv2.imread(str(cap["root"] / "images" / f"{i:04d}.png")) for i in range(6)]
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    for f in frames:
        writer.write(f)
    writer.release()
    out = tmp_path / "out"
    args = ["reconstruct", str(video), "--ckpt", str(guided_ckpt), "--out", str(out), "--size", "224", "--stride", "2"]
    assert main([*args, "--no-progress", "--scene-format", "nerfstudio"]) == 0
    doc = json.loads((out / "scene" / "transforms.json").read_text())
    files = [fr["file_path"] for fr in doc["frames"]]
    assert len(files) == 3
    for fr in doc["frames"]:
        img = cv2.imread(str(out / "scene" / fr["file_path"]))
        assert img is not None and img.shape[:2] == (fr["h"], fr["w"]) == (h, w)
