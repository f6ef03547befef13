"""TartanAir, processed by the official preprocessing.

``ROOT/<env>/Easy|Hard/<Pxxx>/{NNNNNN_rgb.png, NNNNNN_depth.npy (float32 m, >= 1000: sky),
NNNNNN_cam.npz (camera_pose camera-to-world OpenCV, camera_intrinsics)}``. Metric video, official max
interval 20. Depth rules in the official order: depth >= 1000 m -> sky, non-finite -> invalid,
then depths above the 98th percentile of the valid ones (sky excluded) -> invalid.
"""

from __future__ import annotations

from datamodules.converters.base import Converter, register
from datamodules.converters.rules import read_depth_array, sky_then_percentile
from gcut3r.io.arrays import read_npz
from gcut3r.io.images import read_rgb

SKY_DEPTH = 1000.0  # metres; TartanAir renders the sky at (or beyond) this depth


@register
class TartanAir(Converter):
    name = "tartanair"
    is_metric = True
    max_interval = 20
    depth_format = "npy"

    def scenes(self) -> list[str]:
        """``<env>/<Easy|Hard>/<Pxxx>`` trajectories, sorted."""
        return sorted(str(p.relative_to(self.root)) for p in self.root.glob("*/*/P*") if p.is_dir())

    def frames(self, scene: str) -> list[str]:
        """``NNNNNN`` frame ids of a trajectory, sorted."""
        return [p.name.split("_")[0] for p in sorted((self.root / scene).glob("*_rgb.png"))]

    def load_frame(self, scene: str, frame: str):
        """(rgb (H, W, 3) uint8, depth (H, W) float32 m (0 invalid, -1 sky), K (3, 3), c2w (4, 4) OpenCV)."""
        d = self.root / scene
        raw = read_depth_array(d / f"{frame}_depth.npy")
        depth = sky_then_percentile(raw, sky=raw >= SKY_DEPTH)
        cam = read_npz(d / f"{frame}_cam.npz")
        return read_rgb(d / f"{frame}_rgb.png"), depth, cam["camera_intrinsics"], cam["camera_pose"]
