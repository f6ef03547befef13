"""ScanNet++, processed by the official preprocessing (``preprocess_scannetpp.py`` then
``generate_set_scannetpp.py``).

``ROOT/all_metadata.npz (scenes)``; ``ROOT/<scene>/{images/<stem>.jpg, depth/<stem>.png (uint16
mm), new_scene_metadata.npz (images: stems such as ``DSC01234`` / ``frame_000120`` sorted by name,
trajectories (N, 4, 4) camera-to-world OpenCV, intrinsics (N, 3, 3), and pickled collections that
are never unpickled)}`` (``scene_metadata.npz``, the unsorted file before ``generate_set``, is read
when the new one is missing). DSLR (``DSC*``) and iPhone (``frame*``) images are separate
sequences; images listed but not on disk are skipped, as the official loader does. Metric,
official max interval 3.

Splits (the official loader trains on every scene of ``all_metadata.npz``): ``--split`` selects
scenes with ScanNet++'s official lists, copied from the ScanNet++ download's ``splits/`` folder
into the root: ``ROOT/splits/nvs_sem_train.txt`` for ``train`` and ``ROOT/splits/nvs_sem_val.txt``
for ``val`` (held out). Without lists, ``train`` is every scene; with only the val list, ``train``
is every scene not in it; ``val`` needs its list (see :mod:`datamodules.converters.splits`).
"""

from __future__ import annotations

import functools

from datamodules.converters.base import ClipRef, Converter, register
from datamodules.converters.splits import select_scenes
from gcut3r.io.arrays import read_npz
from gcut3r.io.images import read_depth_png, read_rgb

SPLIT_LISTS = {"train": "splits/nvs_sem_train.txt", "val": "splits/nvs_sem_val.txt"}
#: (name prefix, clip tag) of the two sequences of a scene
KINDS = (("DSC", "dsc"), ("frame", "frame"))


@register
class ScanNetPP(Converter):
    name = "scannetpp"
    is_metric = True
    max_interval = 3

    @functools.lru_cache(maxsize=4)  # noqa: B019 - a converter lives for one conversion
    def _meta(self, scene: str) -> tuple[dict, dict[str, int]]:
        """(arrays of the scene metadata, image stem -> row)."""
        d = self.root / scene
        path = d / "new_scene_metadata.npz" if (d / "new_scene_metadata.npz").is_file() else d / "scene_metadata.npz"
        meta = read_npz(path)
        return meta, {str(n): i for i, n in enumerate(meta["images"])}

    def scenes(self) -> list[str]:
        """Scene ids of ``all_metadata.npz`` in the split, in the file's order."""
        scenes = [str(s) for s in read_npz(self.root / "all_metadata.npz")["scenes"]]
        return select_scenes(
            scenes,
            self.root,
            self.split,
            SPLIT_LISTS,
            "scannetpp",
            "copy splits/nvs_sem_val.txt from the ScanNet++ download into the root",
        )

    def sequence(self, scene: str, prefix: str) -> list[str]:
        """Sorted image stems of one camera (``prefix`` ``DSC`` or ``frame``) that are on disk."""
        on_disk = {p.stem for p in (self.root / scene / "images").glob("*.jpg")}
        return sorted(n for n in self._meta(scene)[1] if n.startswith(prefix) and n in on_disk)

    def clips(self) -> list[ClipRef]:
        out = []
        for scene in self.scenes():
            for prefix, tag in KINDS:
                group = self.sequence(scene, prefix)[:: self.frame_step]
                for start in range(0, len(group), self.clip_length):
                    chunk = group[start : start + self.clip_length]
                    if len(chunk) >= self.min_frames:
                        out.append(ClipRef(scene, chunk, f"{scene}/{tag}_{start:06d}"))
        return out

    def load_frame(self, scene: str, frame: str):
        """(rgb (H, W, 3) uint8, depth (H, W) float32 m (0 invalid), K (3, 3), c2w (4, 4) OpenCV)."""
        meta, rows = self._meta(scene)
        i = rows[frame]
        d = self.root / scene
        return (
            read_rgb(d / "images" / f"{frame}.jpg"),
            read_depth_png(d / "depth" / f"{frame}.png", 1e-3),
            meta["intrinsics"][i],
            meta["trajectories"][i],
        )
