"""DL3DV, the CUT3R authors' processed release (RGB and cameras, plus their depths and masks).

``ROOT/<scene>/<subscene>/dense/{rgb/<name>.png, depth/<name>.npy (float32 MVS depth, SfM
units), cam/<name>.npz (intrinsic, pose camera-to-world OpenCV), sky_mask/<name>.png and
outlier_mask/<name>.png (single-channel, >= 127: set)}``. Non-metric video, official max
interval 20.

Depth rules, in the official loader's order (:func:`~datamodules.converters.rules.sky_then_percentile`):
sky -> sky, outlier -> invalid (also where it is sky), non-finite -> invalid, then depths above
the 98th percentile of the remaining valid ones (sky excluded) -> invalid.
"""

from __future__ import annotations

from datamodules.converters.base import Converter, register
from datamodules.converters.rules import read_depth_array, read_official_mask, sky_then_percentile
from gcut3r.io.arrays import read_npz
from gcut3r.io.images import read_rgb

_MASKS = "download the authors' released DL3DV depths and masks and merge them into the root (merge_dl3dv.py)"


@register
class DL3DV(Converter):
    name = "dl3dv"
    is_metric = False
    max_interval = 20
    depth_format = "npy"

    def scenes(self) -> list[str]:
        """``<scene>/<subscene>`` sequences with a ``dense/rgb`` folder, sorted."""
        return sorted(f"{p.parent.name}/{p.name}" for p in self.root.glob("*/*") if (p / "dense" / "rgb").is_dir())

    def frames(self, scene: str) -> list[str]:
        """Image stems of a sequence, sorted."""
        return [p.stem for p in sorted((self.root / scene / "dense" / "rgb").glob("*.png"))]

    def load_frame(self, scene: str, frame: str):
        """(rgb (H, W, 3) uint8, depth (H, W) float32 (0 invalid, -1 sky), K (3, 3), c2w (4, 4) OpenCV)."""
        d = self.root / scene / "dense"
        raw = read_depth_array(d / "depth" / f"{frame}.npy")
        sky = read_official_mask(d / "sky_mask" / f"{frame}.png", raw.shape, _MASKS)
        outlier = read_official_mask(d / "outlier_mask" / f"{frame}.png", raw.shape, _MASKS)
        depth = sky_then_percentile(raw, sky=sky, invalid=outlier)
        cam = read_npz(d / "cam" / f"{frame}.npz")
        return read_rgb(d / "rgb" / f"{frame}.png"), depth, cam["intrinsic"], cam["pose"]
