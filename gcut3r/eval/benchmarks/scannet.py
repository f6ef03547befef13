"""ScanNet (v2) test scenes, the 90-frame subsets of the official relative-pose protocol (also
used for video depth, as in the G-CUT3R paper).

Layout (``ROOT`` = e.g. ``data/scannetv2``)::

    ROOT/<scene>/color_90/frame_0000.jpg     1296 x 968 RGB (frames 0, 3, ..., 267)
    ROOT/<scene>/depth_90/frame_0000.png     uint16 mm, 640 x 480 (depth camera; optional)
    ROOT/<scene>/pose_90.txt                 one flattened 4 x 4 camera-to-world per line
    ROOT/<scene>/intrinsic/intrinsic_color.txt   4 x 4 (optional: enables the K prior)

Frames with non-finite GT poses (ScanNet has a few) keep ``c2w = None``. Depth maps are at the
depth camera's resolution; the evaluation resizes them to the model input (their field of view
matches the colour image's to within a few pixels) and resizes predictions to them. They are read
as float64 value / 1000 (0 = invalid), the rule of the official Bonn / KITTI video-depth readers
(the official code has no ScanNet video depth).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcut3r.eval.benchmarks.base import (
    BenchmarkError,
    Frame,
    Sequence,
    SequenceChoice,
    official_png_depth,
    require_dir,
    wanted,
)
from gcut3r.io.tables import read_matrix


def read_scannet(root: str | Path, sequences: SequenceChoice = None) -> list[Sequence]:
    root = require_dir(Path(root), "ScanNet")
    out = []
    for scene in sorted(p for p in root.iterdir() if p.is_dir()):
        if not wanted(scene.name, sequences):
            continue
        images = sorted(require_dir(scene / "color_90", f"ScanNet scene {scene.name}").glob("*.jpg"))
        rows = read_matrix(scene / "pose_90.txt", (-1, 16))
        if rows.shape != (len(images), 16):
            raise BenchmarkError(f"{scene / 'pose_90.txt'}: shape {rows.shape}, expected ({len(images)}, 16)")
        kfile = scene / "intrinsic" / "intrinsic_color.txt"
        K = read_matrix(kfile, (4, 4))[:3, :3] if kfile.is_file() else None
        depth_dir = scene / "depth_90"
        frames = []
        for i, (im, r) in enumerate(zip(images, rows, strict=True)):
            T = r.reshape(4, 4)
            dp = depth_dir / f"{im.stem}.png"
            frames.append(
                Frame(
                    image=im,
                    timestamp=float(i),
                    depth=dp if dp.is_file() else None,
                    K=K,
                    c2w=T if np.isfinite(T).all() else None,
                )
            )
        out.append(Sequence("scannet", scene.name, frames, read_depth=official_png_depth(1000), max_depth=70.0))
    if not out:
        raise BenchmarkError(f"no ScanNet scenes under {root}")
    return out
