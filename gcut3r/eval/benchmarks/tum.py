"""TUM RGB-D dynamic sequences (freiburg3), the 90-frame subsets of the official relative-pose protocol.

Layout (``ROOT`` = e.g. ``data/tum``)::

    ROOT/rgbd_dataset_freiburg3_<x>/rgb_90/<timestamp>.png    640 x 480 RGB
    ROOT/rgbd_dataset_freiburg3_<x>/groundtruth_90.txt        TUM rows, one per rgb_90 frame
    ROOT/rgbd_dataset_freiburg3_<x>/depth/<timestamp>.png     (optional) the original depth, x 5000,
                                                              matched to frames within 0.02 s

Frames are matched to GT rows by order (the subset files are written that way). Intrinsics: the
freiburg3 calibration (fx 535.4, fy 539.2, cx 320.1, cy 247.6). Depth (not scored by the official
protocols) as float64 value / 5000, like the official Bonn reader.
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
from gcut3r.io.tables import nearest_stamps
from gcut3r.io.tum import read_tum as read_trajectory

K_FR3 = np.array([[535.4, 0, 320.1], [0, 539.2, 247.6], [0, 0, 1]])


def read_tum(root: str | Path, sequences: SequenceChoice = None) -> list[Sequence]:
    root = require_dir(Path(root), "TUM RGB-D")
    out = []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        if not wanted(d.name, sequences, d.name.removeprefix("rgbd_dataset_")):
            continue
        images = sorted(require_dir(d / "rgb_90", f"TUM {d.name}").glob("*.png"), key=lambda p: float(p.stem))
        gt_stamps, gt_poses = read_trajectory(d / "groundtruth_90.txt")
        if len(gt_stamps) != len(images):
            raise BenchmarkError(f"{d / 'groundtruth_90.txt'}: {len(gt_stamps)} rows for {len(images)} rgb_90 frames")
        depth_files = sorted((d / "depth").glob("*.png"), key=lambda p: float(p.stem)) if (d / "depth").is_dir() else []
        stamps = [float(im.stem) for im in images]
        nearest = nearest_stamps(stamps, [float(p.stem) for p in depth_files], 0.02) if depth_files else []
        frames = []
        for k, im in enumerate(images):
            dp = depth_files[nearest[k]] if depth_files and nearest[k] >= 0 else None
            frames.append(Frame(image=im, timestamp=float(gt_stamps[k]), depth=dp, K=K_FR3.copy(), c2w=gt_poses[k]))
        out.append(Sequence("tum", d.name, frames, read_depth=official_png_depth(5000), max_depth=70.0))
    if not out:
        raise BenchmarkError(f"no TUM sequences under {root}")
    return out
