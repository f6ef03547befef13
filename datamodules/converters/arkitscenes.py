"""ARKitScenes, processed by the official preprocessing (``preprocess_arkitscenes.py`` then
``generate_set_arkitscenes.py``).

``ROOT/Training|Test/all_metadata.npz (scenes)``; ``ROOT/Training|Test/<scene>/{vga_wide/<stem>.jpg,
lowres_depth/<name> (uint16 mm PNG), new_scene_metadata.npz (images: ``<scene>_<timestamp>.png``
names sorted by name, trajectories (N, 4, 4) camera-to-world OpenCV, intrinsics (N, 6) =
[w, h, fx, fy, cx, cy])}``. Metric video, official max interval 8. Split ``train`` reads
``Training``, ``test`` (or ``val``) reads ``Test``.

Like the official loader, the scenes of ``<ROOT>_highres/Training`` (``Validation`` for the test
split) are left out when that folder is there: ARKitScenesHighRes serves them.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from datamodules.converters.base import Converter, register
from gcut3r.errors import ConfigError
from gcut3r.io.arrays import read_npz
from gcut3r.io.images import read_depth_png, read_rgb

FOLDERS = {"train": ("Training", "Training"), "test": ("Test", "Validation"), "val": ("Test", "Validation")}


@register
class ARKitScenes(Converter):
    name = "arkitscenes"
    is_metric = True
    max_interval = 8

    def _folders(self) -> tuple[str, str]:
        """(processed split folder, the split folder of the high-res tree)."""
        if self.split not in FOLDERS:
            raise ConfigError(f"--split {self.split!r} is not a split of arkitscenes; use train or test")
        return FOLDERS[self.split]

    @property
    def base(self) -> Path:
        return self.root / self._folders()[0]

    def highres(self) -> set[str]:
        """Scenes of the sibling ``<ROOT>_highres`` tree (left out), empty without that tree."""
        root = self.root.resolve()
        d = root.parent / f"{root.name}_highres" / self._folders()[1]
        return {p.name for p in d.iterdir()} if d.is_dir() else set()

    def scenes(self) -> list[str]:
        """Scene ids of ``all_metadata.npz`` without the high-res ones, sorted."""
        skip = self.highres()
        return sorted({str(s) for s in read_npz(self.base / "all_metadata.npz")["scenes"]} - skip)

    def frames(self, scene: str) -> list[str]:
        """Image names of a scene (``<scene>_<timestamp>.png``), in the metadata's order."""
        return list(self._meta(scene)[1])

    @functools.lru_cache(maxsize=4)  # noqa: B019 - a converter lives for one conversion
    def _meta(self, scene: str) -> tuple[dict, dict[str, int]]:
        meta = read_npz(self.base / scene / "new_scene_metadata.npz")
        return meta, {str(n): i for i, n in enumerate(meta["images"])}

    def load_frame(self, scene: str, frame: str):
        """(rgb (H, W, 3) uint8, depth (H, W) float32 m (0 invalid), K (3, 3), c2w (4, 4) OpenCV)."""
        d = self.base / scene
        meta, rows = self._meta(scene)
        i = rows[frame]
        _, _, fx, fy, cx, cy = meta["intrinsics"][i]
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], np.float32)
        return (
            read_rgb(d / "vga_wide" / frame.replace(".png", ".jpg")),
            read_depth_png(d / "lowres_depth" / frame, 1e-3),
            K,
            meta["trajectories"][i],
        )
