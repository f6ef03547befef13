"""MPI Sintel (training, final pass): the official relative-pose sequences, with GT depth and cameras.

Layout (``ROOT`` = e.g. ``data/sintel``)::

    ROOT/training/final/<seq>/frame_0001.png          1024 x 436 RGB
    ROOT/training/depth/<seq>/frame_0001.dpt          float32 depth (tag 202021.25, int32 W, H, data)
    ROOT/training/camdata_left/<seq>/frame_0001.cam   tag, 3x3 K (float64), 3x4 world-to-camera

``sequences`` None reads the 14 sequences of the official relative-pose protocol
(:data:`SINTEL_RELPOSE`, those present); ``"all"`` every sequence folder of ``training/final``
(the official video-depth protocol: the 23 training sequences). c2w = inverse of the padded
extrinsic. GT depth stays float32, as the official reader gives it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcut3r.eval.benchmarks.base import BenchmarkError, Frame, Sequence, SequenceChoice, require_dir

TAG = 202021.25
SINTEL_RELPOSE = (
    "alley_2", "ambush_4", "ambush_5", "ambush_6", "cave_2", "cave_4", "market_2",
    "market_5", "market_6", "shaman_3", "sleeping_1", "sleeping_2", "temple_2", "temple_3",
)  # fmt: skip


def read_dpt(path: Path) -> np.ndarray:
    """A Sintel .dpt file -> (H, W) float32 depth; <= 0 invalid (set to 0)."""
    with open(path, "rb") as f:
        tag = np.fromfile(f, np.float32, 1)
        if len(tag) != 1 or tag[0] != np.float32(TAG):
            raise BenchmarkError(f"{path} is not a Sintel .dpt file (tag {tag})")
        w, h = np.fromfile(f, np.int32, 2)
        d = np.fromfile(f, np.float32, int(w) * int(h)).reshape(int(h), int(w))
    d = d.copy()
    d[~np.isfinite(d) | (d <= 0)] = 0
    return d


def read_cam(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A Sintel .cam file -> (K (3, 3), c2w (4, 4))."""
    with open(path, "rb") as f:
        tag = np.fromfile(f, np.float32, 1)
        if len(tag) != 1 or tag[0] != np.float32(TAG):
            raise BenchmarkError(f"{path} is not a Sintel .cam file")
        K = np.fromfile(f, np.float64, 9).reshape(3, 3)
        N = np.fromfile(f, np.float64, 12).reshape(3, 4)
    w2c = np.eye(4)
    w2c[:3] = N
    return K, np.linalg.inv(w2c)


def write_dpt(path: Path, depth: np.ndarray) -> None:
    """Inverse of :func:`read_dpt` (for generated test trees)."""
    h, w = depth.shape
    with open(path, "wb") as f:
        np.array([TAG], np.float32).tofile(f)
        np.array([w, h], np.int32).tofile(f)
        depth.astype(np.float32).tofile(f)


def write_cam(path: Path, K: np.ndarray, c2w: np.ndarray) -> None:
    """Inverse of :func:`read_cam`."""
    with open(path, "wb") as f:
        np.array([TAG], np.float32).tofile(f)
        K.astype(np.float64).tofile(f)
        np.linalg.inv(c2w)[:3].astype(np.float64).tofile(f)


def read_sintel(root: str | Path, sequences: SequenceChoice = None) -> list[Sequence]:
    base = require_dir(Path(root) / "training", "Sintel")
    final = require_dir(base / "final", "Sintel")
    if sequences == "all":
        names = sorted(d.name for d in final.iterdir() if d.is_dir())
    else:
        names = list(sequences or [s for s in SINTEL_RELPOSE if (final / s).is_dir()])
    out = []
    for name in names:
        images = sorted(require_dir(final / name, f"Sintel {name}").glob("frame_*.png"))
        frames = []
        for im in images:
            cam = base / "camdata_left" / name / f"{im.stem}.cam"
            dpt = base / "depth" / name / f"{im.stem}.dpt"
            K, c2w = read_cam(cam) if cam.is_file() else (None, None)
            frames.append(
                Frame(
                    image=im,
                    timestamp=float(im.stem.split("_")[-1]),
                    depth=dpt if dpt.is_file() else None,
                    K=K,
                    c2w=c2w,
                )
            )
        out.append(Sequence("sintel", name, frames, read_depth=read_dpt, max_depth=70.0, post_clip=70.0))
    if not out:
        raise BenchmarkError(f"no Sintel sequences under {final}")
    return out
