"""Bonn RGB-D Dynamic, the 110-frame subsets of the official video-depth protocol.

Layout (``ROOT`` = e.g. ``data/bonn``)::

    ROOT/rgbd_bonn_dataset/rgbd_bonn_<seq>/rgb_110/*.png      640 x 480 RGB (frames 30..139)
    ROOT/rgbd_bonn_dataset/rgbd_bonn_<seq>/depth_110/*.png    uint16, metres x 5000
    ROOT/rgbd_bonn_dataset/rgbd_bonn_<seq>/groundtruth_110.txt   TUM rows 30..139 (row i = frame i)

Sequences: balloon2, crowd2, crowd3, person_tracking2, synchronous (those present when
``sequences`` is None; ``"all"``: every ``rgbd_bonn_*`` folder with an ``rgb_110`` subset). Frames
and depth are paired by sorted order. GT depth as the official video-depth reader gives it: float64
value / 5000, 0 = invalid. Intrinsics: the dataset's
calibration (fx 542.822841, fy 542.576870, cx 315.593520, cy 237.756098). The GT poses are the
dataset's motion-capture poses as prepared (used as pose priors only; video depth does not score
poses).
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
)
from gcut3r.io.tum import read_tum as read_trajectory

BONN_SEQUENCES = ("balloon2", "crowd2", "crowd3", "person_tracking2", "synchronous")
K_BONN = np.array([[542.822841, 0, 315.593520], [0, 542.576870, 237.756098], [0, 0, 1]])


def read_bonn(root: str | Path, sequences: SequenceChoice = None) -> list[Sequence]:
    base = require_dir(Path(root) / "rgbd_bonn_dataset", "Bonn")
    if sequences == "all":
        names = sorted(d.name.removeprefix("rgbd_bonn_") for d in base.glob("rgbd_bonn_*") if (d / "rgb_110").is_dir())
    else:
        names = list(sequences or [s for s in BONN_SEQUENCES if (base / f"rgbd_bonn_{s}").is_dir()])
    out = []
    for name in names:
        d = require_dir(base / f"rgbd_bonn_{name}", f"Bonn sequence {name}")
        images = sorted(require_dir(d / "rgb_110", f"Bonn {name}").glob("*.png"))
        depths = sorted(require_dir(d / "depth_110", f"Bonn {name}").glob("*.png"))
        if len(images) != len(depths):
            raise BenchmarkError(f"Bonn {name}: {len(images)} images but {len(depths)} depth maps")
        gt = d / "groundtruth_110.txt"
        poses = list(read_trajectory(gt)[1]) if gt.is_file() else [None] * len(images)
        if len(poses) != len(images):
            raise BenchmarkError(f"{gt}: {len(poses)} poses for {len(images)} frames")
        frames = [
            Frame(image=im, timestamp=float(i), depth=dp, K=K_BONN.copy(), c2w=T)
            for i, (im, dp, T) in enumerate(zip(images, depths, poses, strict=True))
        ]
        out.append(Sequence("bonn", name, frames, read_depth=official_png_depth(5000), max_depth=70.0))
    if not out:
        raise BenchmarkError(f"no Bonn sequences ({', '.join(BONN_SEQUENCES)}) under {base}")
    return out
