"""A reconstruction as the inputs of Gaussian-splatting and NeRF tools: COLMAP binary / text
models and nerfstudio's ``transforms.json``, written with numpy and struct (and read back here
too, for the round-trip tests and for tools of our own).

Letter legend: F frames, N points. Conventions:

* ours (``cameras.json``): c2w camera-to-world with OpenCV axes (x right, y down, z forward),
  K in input-image pixels with pixel centres at integer coordinates;
* COLMAP: world-to-camera (quaternion ``qw qx qy qz`` + translation), OpenCV axes, PINHOLE
  ``fx fy cx cy`` with pixel centres at +0.5 (the top-left pixel spans [0, 1]), so cx, cy = ours + 0.5;
* nerfstudio: camera-to-world with OpenGL axes (x right, y up, z backward), i.e. ours times
  diag(1, -1, -1, 1); ``fl_x fl_y cx cy w h`` with the same +0.5 pixel centres as COLMAP.

Layout of an export folder::

    images/<file>            the frames used, at the input resolution
    sparse/0/cameras.bin ... COLMAP model (binary and/or text): one PINHOLE camera per image
    transforms.json          nerfstudio, with ply_file_path = sparse_pc.ply (the point cloud)

Image names are plain file names (:func:`gcut3r.io.names.check_file_name`): the writers
refuse any other, so that no name can add a row to ``images.txt`` or point outside ``images/``.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcut3r.geometry.rotations import matrix_to_quaternion_np, quaternion_to_matrix_np
from gcut3r.io.names import check_file_name

#: COLMAP's camera model id of PINHOLE (fx, fy, cx, cy).
PINHOLE = 1
#: OpenCV camera axes -> OpenGL camera axes (right-multiplied onto a c2w).
OPENCV_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])
FORMATS = ("colmap-bin", "colmap-txt", "nerfstudio")


@dataclass
class SceneCamera:
    """One frame of an exported scene: file name, input size (w, h), K (3, 3) in input pixels
    (our convention: pixel centres at integers), c2w (4, 4) OpenCV axes."""

    file: str
    width: int
    height: int
    K: np.ndarray
    c2w: np.ndarray


def check_names(cams: Sequence[SceneCamera]) -> None:
    """Refuse (InputError) a camera whose file is not a plain file name."""
    for i, c in enumerate(cams):
        check_file_name(c.file, f"scene camera {i} file", "export frames with plain file names")


def colmap_pose(c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(qvec [qw, qx, qy, qz], tvec) of COLMAP's world-to-camera pose of a c2w (4, 4)."""
    w2c = np.linalg.inv(np.asarray(c2w, np.float64))
    return matrix_to_quaternion_np(w2c[:3, :3]), w2c[:3, 3].copy()


def colmap_params(K: np.ndarray) -> np.ndarray:
    """PINHOLE (fx, fy, cx, cy) of our K, in COLMAP's pixel convention (+0.5)."""
    return np.array([K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5], np.float64)


def write_colmap_binary(folder: Path, cams: Sequence[SceneCamera], points: np.ndarray, colors: np.ndarray) -> None:
    """``cameras.bin``, ``images.bin`` (no 2-D points) and ``points3D.bin`` (no tracks) in
    ``folder``. points (N, 3) world metres, colors (N, 3) uint8."""
    check_names(cams)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "cameras.bin", "wb") as f:
        f.write(struct.pack("<Q", len(cams)))
        for i, c in enumerate(cams, start=1):
            f.write(struct.pack("<iiQQ", i, PINHOLE, c.width, c.height))
            f.write(struct.pack("<4d", *colmap_params(c.K)))
    with open(folder / "images.bin", "wb") as f:
        f.write(struct.pack("<Q", len(cams)))
        for i, c in enumerate(cams, start=1):
            q, t = colmap_pose(c.c2w)
            f.write(struct.pack("<i7di", i, *q, *t, i))
            f.write(c.file.encode() + b"\x00")
            f.write(struct.pack("<Q", 0))
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    rec = np.zeros(
        len(pts), np.dtype([("id", "<u8"), ("xyz", "<f8", 3), ("rgb", "u1", 3), ("err", "<f8"), ("n", "<u8")])
    )
    rec["id"] = np.arange(1, len(pts) + 1)
    rec["xyz"] = pts
    rec["rgb"] = np.asarray(colors, np.uint8).reshape(-1, 3)
    with open(folder / "points3D.bin", "wb") as f:
        f.write(struct.pack("<Q", len(pts)))
        f.write(rec.tobytes())  # error 0, track length 0: no track entries follow


def read_colmap_binary(folder: Path) -> tuple[list[SceneCamera], np.ndarray, np.ndarray]:
    """The cameras (back in our conventions), points (N, 3) and colours (N, 3) of a binary model
    with PINHOLE cameras."""
    data = (folder / "cameras.bin").read_bytes()
    (n,) = struct.unpack_from("<Q", data, 0)
    off, intr = 8, {}
    for _ in range(n):
        cid, model, w, h = struct.unpack_from("<iiQQ", data, off)
        off += 24
        if model != PINHOLE:
            raise ValueError(f"camera {cid}: model {model}, only PINHOLE ({PINHOLE}) is read")
        fx, fy, cx, cy = struct.unpack_from("<4d", data, off)
        off += 32
        intr[cid] = (w, h, np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1]]))
    data = (folder / "images.bin").read_bytes()
    (n,) = struct.unpack_from("<Q", data, 0)
    off, cams = 8, []
    for _ in range(n):
        _, *qt, cid = struct.unpack_from("<i7di", data, off)
        off += 4 + 56 + 4
        end = data.index(b"\x00", off)
        name = data[off:end].decode()
        off = end + 1
        (n2d,) = struct.unpack_from("<Q", data, off)
        off += 8 + 24 * n2d
        w2c = np.eye(4)
        w2c[:3, :3] = quaternion_to_matrix_np(np.array(qt[:4]))
        w2c[:3, 3] = qt[4:]
        w, h, K = intr[cid]
        cams.append(SceneCamera(name, int(w), int(h), K, np.linalg.inv(w2c)))
    data = (folder / "points3D.bin").read_bytes()
    (n,) = struct.unpack_from("<Q", data, 0)
    off, xyz, rgb = 8, [], []
    for _ in range(n):
        _, x, y, z, r, g, b, _, track = struct.unpack_from("<Q3d3BdQ", data, off)
        off += 8 + 24 + 3 + 8 + 8 + 8 * track
        xyz.append((x, y, z))
        rgb.append((r, g, b))
    return cams, np.array(xyz, np.float64).reshape(-1, 3), np.array(rgb, np.uint8).reshape(-1, 3)


def write_colmap_text(folder: Path, cams: Sequence[SceneCamera], points: np.ndarray, colors: np.ndarray) -> None:
    """The same model as :func:`write_colmap_binary` in COLMAP's text format."""
    check_names(cams)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "cameras.txt", "w") as f:
        f.write("# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n")
        f.write(f"# Number of cameras: {len(cams)}\n")
        for i, c in enumerate(cams, start=1):
            f.write(f"{i} PINHOLE {c.width} {c.height} " + " ".join(f"{p:.9g}" for p in colmap_params(c.K)) + "\n")
    with open(folder / "images.txt", "w") as f:
        f.write("# Image list with two lines of data per image:\n")
        f.write("#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n")
        f.write(f"# Number of images: {len(cams)}\n")
        for i, c in enumerate(cams, start=1):
            q, t = colmap_pose(c.c2w)
            f.write(f"{i} " + " ".join(f"{x:.12g}" for x in (*q, *t)) + f" {i} {c.file}\n\n")
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    cols = np.asarray(colors, np.uint8).reshape(-1, 3)
    with open(folder / "points3D.txt", "w") as f:
        f.write("# 3D point list with one line of data per point:\n")
        f.write("#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n")
        f.write(f"# Number of points: {len(pts)}\n")
        for s in range(0, len(pts), 50_000):  # one %-format per chunk
            rows = np.column_stack(
                [np.arange(s + 1, s + 1 + len(pts[s : s + 50_000])), pts[s : s + 50_000], cols[s : s + 50_000]]
            )
            f.write(("%d %.9g %.9g %.9g %d %d %d 0\n" * len(rows)) % tuple(rows.ravel().tolist()))


def nerfstudio_transforms(cams: Sequence[SceneCamera], ply_file: str | None = "sparse_pc.ply") -> dict:
    """nerfstudio's ``transforms.json`` (per-frame intrinsics, OpenGL camera-to-world)."""
    check_names(cams)
    frames = []
    for c in cams:
        fx, fy, cx, cy = colmap_params(c.K)
        frames.append(
            {
                "file_path": f"images/{c.file}",
                "transform_matrix": (np.asarray(c.c2w, np.float64) @ OPENCV_TO_OPENGL).tolist(),
                "fl_x": fx,
                "fl_y": fy,
                "cx": cx,
                "cy": cy,
                "w": c.width,
                "h": c.height,
            }
        )
    out: dict = {"camera_model": "OPENCV", "frames": frames}
    if ply_file is not None:
        out["ply_file_path"] = ply_file
    return out


def cameras_from_transforms(doc: dict) -> list[SceneCamera]:
    """:func:`nerfstudio_transforms` back to our conventions (for round trips)."""
    cams = []
    for fr in doc["frames"]:
        K = np.array([[fr["fl_x"], 0, fr["cx"] - 0.5], [0, fr["fl_y"], fr["cy"] - 0.5], [0, 0, 1]])
        c2w = np.asarray(fr["transform_matrix"], np.float64) @ OPENCV_TO_OPENGL  # its own inverse
        cams.append(SceneCamera(Path(fr["file_path"]).name, int(fr["w"]), int(fr["h"]), K, c2w))
    return cams


def write_nerfstudio(folder: Path, cams: Sequence[SceneCamera], ply_file: str | None = "sparse_pc.ply") -> None:
    """``transforms.json`` in ``folder`` (``ply_file``: the point cloud beside it, or None)."""
    (folder / "transforms.json").write_text(json.dumps(nerfstudio_transforms(cams, ply_file), indent=1))
