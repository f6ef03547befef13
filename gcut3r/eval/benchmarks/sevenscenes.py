"""7-Scenes (test split), as the official multi-view reconstruction protocol reads it.

Layout (``ROOT`` = e.g. ``data/7scenes``)::

    ROOT/<scene>/TestSplit.txt                    lines "sequence3" -> seq-03
    ROOT/<scene>/seq-XX/frame-000000.color.png    640 x 480 RGB
    ROOT/<scene>/seq-XX/frame-000000.depth.proj.png   uint16 mm, registered to the colour camera
                                                  (SimpleRecon's 7scenes_preprocessing.py makes it)
    ROOT/<scene>/seq-XX/frame-000000.pose.txt     4 x 4 camera-to-world, metres

Keyframes: every ``kf_every``-th frame (200) from frame 0. Intrinsics are fixed (fx = fy = 525,
cx = 320, cy = 240). Depth: 65535 -> invalid, /1000, > 10 m or < 1 mm -> invalid.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcut3r.eval.benchmarks.base import BenchmarkError, Frame, Sequence, SequenceChoice, png_depth, require_dir, wanted
from gcut3r.io.tables import read_matrix

K_7SCENES = np.array([[525.0, 0, 320.0], [0, 525.0, 240.0], [0, 0, 1]])


def read_7scenes(root: str | Path, kf_every: int = 200, sequences: SequenceChoice = None) -> list[Sequence]:
    """Every test sequence (``<scene>/seq-XX``), keyframes only; ``sequences`` filters by name."""
    root = require_dir(Path(root), "7-Scenes")
    out = []
    for scene in sorted(p for p in root.iterdir() if p.is_dir()):
        split = scene / "TestSplit.txt"
        if not split.is_file():
            raise BenchmarkError(f"7-Scenes scene {scene} has no TestSplit.txt")
        for line in split.read_text().split():
            digits = "".join(c for c in line if c.isdigit())
            name = f"{scene.name}/seq-{digits.zfill(2)}"
            if not wanted(name, sequences):
                continue
            seq_dir = require_dir(scene / f"seq-{digits.zfill(2)}", f"7-Scenes sequence {name}")
            n = len([f for f in seq_dir.iterdir() if "color" in f.name])
            frames = []
            for i in range(0, n, kf_every):
                stem = seq_dir / f"frame-{i:06d}"
                frames.append(
                    Frame(
                        image=Path(f"{stem}.color.png"),
                        timestamp=float(i),
                        depth=Path(f"{stem}.depth.proj.png"),
                        K=K_7SCENES.copy(),
                        c2w=read_matrix(f"{stem}.pose.txt", (4, 4)),
                    )
                )
            read = png_depth(1e-3, max_valid=10.0, invalid_value=65535)
            out.append(Sequence("7scenes", name, frames, read_depth=read, max_depth=None))
    if not out:
        raise BenchmarkError(f"no 7-Scenes test sequences under {root}")
    return out
