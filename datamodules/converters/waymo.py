"""Waymo Open, processed by the official preprocessing.

``ROOT/<segment>/{FFFFF_C.jpg, FFFFF_C.exr (float32 sparse LiDAR depth, m), FFFFF_C.npz
(intrinsics, cam2world camera-to-world OpenCV)}``, one folder per segment named after its
tfrecord (``segment-<context>_with_camera_labels.tfrecord``), cameras C = 1..5 (camera 5 is
skipped, as the official loader does). Each (segment, camera) is a video, scene
``segment-<context>/<C>`` (the folder name without its constant suffix, which would push the shard
member names past the 100 characters of a tar header); metric; official max interval 8 (4 for
camera 4).

``ROOT/invalid_files.h5`` (the authors' release) lists the frames the official loader skips (too
few LiDAR points): one HDF5 group per segment holding a string dataset ``invalid_pairs`` of
``"<camera>_<frame>"`` entries (e.g. ``"1_00042"`` = file ``00042_1.jpg``). Reading it needs the
optional extra ``gcut3r[h5]``; when the file is there and h5py is not, the conversion stops with
the install command (it never converts the invalid frames silently).

Splits: the processed tree has none (the official preprocessing reads one folder of Waymo
``training`` tfrecords and the official loader uses every segment). ``--split`` selects segments
with the official Waymo bucket names as lists (see :mod:`datamodules.converters.splits`):
``ROOT/splits/training.txt`` for ``train`` and ``ROOT/splits/validation.txt`` for ``val``, one
segment per line (the tfrecord / folder name, with or without ``_with_camera_labels.tfrecord``),
e.g. ``ls /waymo/validation > ROOT/splits/validation.txt`` when the validation tfrecords were
processed into ROOT too. Without lists, ``train`` is every segment (the official loader); with
only ``validation.txt``, ``train`` is every segment not in it; ``val`` needs its list.
"""

from __future__ import annotations

import warnings

from datamodules.converters.base import Converter, register
from datamodules.converters.h5 import as_str, open_h5
from datamodules.converters.splits import select_scenes
from gcut3r.errors import InputError
from gcut3r.io.arrays import read_npz
from gcut3r.io.exr import read_exr_depth
from gcut3r.io.images import read_rgb

INVALID = "invalid_files.h5"
SPLIT_LISTS = {"train": "splits/training.txt", "val": "splits/validation.txt"}


def short_segment(name: str) -> str:
    """``segment-<context>`` of a segment folder or tfrecord name (suffixes ``.tfrecord`` and
    ``_with_camera_labels`` dropped); list entries may carry them or not."""
    return name.removesuffix(".tfrecord").removesuffix("_with_camera_labels")


@register
class Waymo(Converter):
    name = "waymo"
    is_metric = True
    max_interval = 8
    depth_format = "npy"  # sparse LiDAR depth beyond 65 m: keep float32

    def _invalid(self) -> dict[str, set[tuple[str, str]]]:
        """segment -> {(camera, frame)} of ``invalid_files.h5`` (empty without the file, with a warning)."""
        path = self.root / INVALID
        if not path.is_file():
            warnings.warn(
                f"{path} is missing: the frames the official loader skips are converted; download the authors' "
                "invalid_files.h5 into the root (see the official preprocessing notes for Waymo)",
                RuntimeWarning,
                stacklevel=3,
            )
            return {}
        out: dict[str, set[tuple[str, str]]] = {}
        with open_h5(path, "the Waymo frames the official loader skips") as f:
            for seg in f:
                group = f[seg]
                if getattr(group, "keys", None) is None or "invalid_pairs" not in group:
                    raise InputError(
                        f"{path}: {seg!r} is not a group holding 'invalid_pairs' (the layout of the authors' "
                        "invalid_files.h5: one group per segment); download the file again"
                    )
                out[seg] = {tuple(as_str(p).split("_")) for p in group["invalid_pairs"][()]}
        return out

    def folders(self) -> dict[str, str]:
        """short segment name -> segment folder name, for every folder of the root (cached)."""
        if getattr(self, "_folders", None) is None:
            out: dict[str, str] = {}
            for name in sorted(p.name for p in self.root.iterdir() if p.is_dir()):
                short = short_segment(name)
                if short in out:
                    raise InputError(f"{self.root} holds both {out[short]!r} and {name!r}: the same segment twice")
                out[short] = name
            self._folders = out
        return self._folders

    def scenes(self) -> list[str]:
        """``<short segment>/<camera>`` names of the split, cameras 1..4, sorted by folder then camera."""
        out = []
        for short, folder in sorted(self.folders().items(), key=lambda kv: kv[1]):
            cams = sorted({p.stem.split("_")[1] for p in (self.root / folder).glob("*_*.jpg")})
            out += [f"{short}/{c}" for c in cams if c != "5"]
        return select_scenes(
            out,
            self.root,
            self.split,
            SPLIT_LISTS,
            "waymo",
            "list the segments of Waymo's validation bucket",
            key=lambda s: s.split("/")[0],
            normalise=short_segment,
        )

    def frames(self, scene: str) -> list[str]:
        """``FFFFF_C`` stems of one camera of a segment, sorted, without the invalid ones."""
        short, cam = scene.split("/")
        folder = self.folders()[short]
        bad = getattr(self, "_bad", None)
        if bad is None:
            bad = self._bad = self._invalid()
        skip = bad.get(folder, set())
        names = sorted(p.stem for p in (self.root / folder).glob(f"*_{cam}.jpg"))
        return [n for n in names if (cam, n.split("_")[0]) not in skip]

    def load_frame(self, scene: str, frame: str):
        """(rgb (H, W, 3) uint8, LiDAR depth (H, W) float32 m (0: no point), K (3, 3), c2w (4, 4) OpenCV)."""
        d = self.root / self.folders()[scene.split("/")[0]]
        cam = read_npz(d / f"{frame}.npz")
        return read_rgb(d / f"{frame}.jpg"), read_exr_depth(d / f"{frame}.exr"), cam["intrinsics"], cam["cam2world"]
