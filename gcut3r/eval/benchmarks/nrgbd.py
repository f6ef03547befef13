"""Neural RGB-D (NRGBD) scenes, as the official multi-view reconstruction protocol reads them.

Layout (``ROOT`` = e.g. ``data/neural_rgbd``)::

    ROOT/<scene>/images/img{i}.png     640 x 480 RGB (not zero-padded)
    ROOT/<scene>/depth/depth{i}.png    uint16 mm (rendered GT depth)
    ROOT/<scene>/poses.txt             4N x 4: one camera-to-world block per frame, OpenGL axes

Keyframes: ``range(N)[::min(500, N // 2)]``. Intrinsics fixed: fx = fy = 554.2562584220408,
(320, 240). Poses go from OpenGL to OpenCV axes (y and z columns negated). Depth: /1000,
> 10 m or < 1 mm -> invalid.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcut3r.eval.benchmarks.base import BenchmarkError, Frame, Sequence, SequenceChoice, png_depth, require_dir, wanted

K_NRGBD = np.array([[554.2562584220408, 0, 320.0], [0, 554.2562584220408, 240.0], [0, 0, 1]])
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def read_nrgbd_poses(path: Path) -> list[np.ndarray | None]:
    """4x4 blocks; a block with NaN -> None."""
    rows = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    if len(rows) % 4:
        raise BenchmarkError(f"{path}: {len(rows)} rows is not a whole number of 4 x 4 blocks")
    out = []
    for i in range(0, len(rows), 4):
        block = np.array([[float(x) for x in r] for r in rows[i : i + 4]])
        out.append(None if np.isnan(block).any() else block @ GL_TO_CV)
    return out


def read_nrgbd(root: str | Path, kf_every: int = 500, sequences: SequenceChoice = None) -> list[Sequence]:
    root = require_dir(Path(root), "NRGBD")
    out = []
    for scene in sorted(p for p in root.iterdir() if p.is_dir()):
        if not wanted(scene.name, sequences):
            continue
        images = require_dir(scene / "images", f"NRGBD scene {scene.name}")
        n = len(list(images.iterdir()))
        poses = read_nrgbd_poses(scene / "poses.txt")
        step = max(1, min(kf_every, n // 2))
        frames = [
            Frame(
                image=images / f"img{i}.png",
                timestamp=float(i),
                depth=scene / "depth" / f"depth{i}.png",
                K=K_NRGBD.copy(),
                c2w=poses[i],
            )
            for i in range(0, n, step)
        ]
        read = png_depth(1e-3, max_valid=10.0)
        out.append(Sequence("nrgbd", scene.name, frames, read_depth=read, max_depth=None))
    if not out:
        raise BenchmarkError(f"no NRGBD scenes under {root}")
    return out
