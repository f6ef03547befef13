"""Map-free relocalisation, processed by the official preprocessing plus the authors' released
COLMAP MVS depths and sky masks.

``ROOT/<scene>/dense{0,1}/{rgb/frame_NNNNN.jpg, depth/frame_NNNNN.npy (float32, metric),
cam/frame_NNNNN.npz (intrinsic, pose camera-to-world OpenCV), sky_mask/frame_NNNNN.jpg
(single-channel, >= 127: sky)}`` and ``ROOT/<scene>/metadata.pkl``. Metric video, official max
interval 30.

Depth rules, in the official loader's order (:func:`~datamodules.converters.rules.sky_then_percentile`):
sky -> sky, depth > 400 m -> invalid, non-finite -> invalid, then depths above the 98th
percentile of the remaining valid ones (sky excluded) -> invalid.

``metadata.pkl`` (the official loader's image groups with overlap scores) is a pickle and is never
opened: unpickling a downloaded file can run code. The converter gives the video sequences, which
hold every frame those groups draw from.
"""

from __future__ import annotations

from datamodules.converters.base import Converter, register
from datamodules.converters.rules import read_depth_array, read_official_mask, sky_then_percentile
from gcut3r.io.arrays import read_npz
from gcut3r.io.images import read_rgb

MAX_DEPTH = 400.0  # metres; farther MVS depth is invalid (official loader)
_MASKS = "download the authors' released Map-free depths and masks and rsync them into the root"


@register
class MapFree(Converter):
    name = "mapfree"
    is_metric = True
    max_interval = 30
    depth_format = "npy"

    def scenes(self) -> list[str]:
        """``<scene>/dense<k>`` sequences, sorted."""
        return sorted(f"{p.parent.name}/{p.name}" for p in self.root.glob("*/dense*") if (p / "rgb").is_dir())

    def frames(self, scene: str) -> list[str]:
        """``frame_NNNNN`` stems of a sequence, sorted."""
        return [p.stem for p in sorted((self.root / scene / "rgb").glob("*.jpg"))]

    def load_frame(self, scene: str, frame: str):
        """(rgb (H, W, 3) uint8, depth (H, W) float32 m (0 invalid, -1 sky), K (3, 3), c2w (4, 4) OpenCV)."""
        d = self.root / scene
        raw = read_depth_array(d / "depth" / f"{frame}.npy")
        sky = read_official_mask(d / "sky_mask" / f"{frame}.jpg", raw.shape, _MASKS)
        depth = sky_then_percentile(raw, sky=sky, max_depth=MAX_DEPTH)
        cam = read_npz(d / "cam" / f"{frame}.npz")
        return read_rgb(d / "rgb" / f"{frame}.jpg"), depth, cam["intrinsic"], cam["pose"]
