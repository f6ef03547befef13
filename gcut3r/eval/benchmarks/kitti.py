"""KITTI depth (validation selection, cropped), as the official video-depth protocol reads it.

Layout (``ROOT`` = e.g. ``data/kitti``)::

    ROOT/depth_selection/val_selection_cropped/image_gathered/<seq>/*.png               1216 x 352 RGB
    ROOT/depth_selection/val_selection_cropped/groundtruth_depth_gathered/<seq>/*.png   uint16, metres x 256

(the ``*_gathered`` folders group the selection's frames by drive, as the community's preparation
script writes them). Images and depth maps are paired by sorted order within a sequence. GT depth
as the official reader gives it: float64 value / 256, 0 = invalid; no depth cap (``max_depth``
None). KITTI has no intrinsics or poses here, so only the ``none`` prior combination applies.
"""

from __future__ import annotations

from pathlib import Path

from gcut3r.eval.benchmarks.base import (
    BenchmarkError,
    Frame,
    Sequence,
    SequenceChoice,
    official_png_depth,
    require_dir,
    wanted,
)


def read_kitti(root: str | Path, sequences: SequenceChoice = None) -> list[Sequence]:
    base = require_dir(Path(root) / "depth_selection" / "val_selection_cropped", "KITTI")
    images_root = require_dir(base / "image_gathered", "KITTI")
    depth_root = require_dir(base / "groundtruth_depth_gathered", "KITTI")
    out = []
    for d in sorted(p for p in images_root.iterdir() if p.is_dir()):
        if not wanted(d.name, sequences):
            continue
        images = sorted(d.glob("*.png"))
        depths = sorted(require_dir(depth_root / d.name, f"KITTI sequence {d.name}").glob("*.png"))
        if len(images) != len(depths):
            raise BenchmarkError(f"KITTI {d.name}: {len(images)} images but {len(depths)} depth maps")
        frames = [Frame(image=im, timestamp=float(i), depth=dp) for i, (im, dp) in enumerate(zip(images, depths))]
        out.append(Sequence("kitti", d.name, frames, read_depth=official_png_depth(256), max_depth=None))
    if not out:
        raise BenchmarkError(f"no KITTI sequences under {images_root}")
    return out
