"""MegaDepth, processed by the official preprocessing with the authors' 64-image sets.

``ROOT/megadepth_sets_64.npz`` (scenes: ``"<scene> <subscene>"`` strings, images: the COLMAP image
names, e.g. ``1000557903_87fa96b8a4_o.jpg``, sets (K, 65) = [scene id, 64 image ids]) and
``ROOT/<scene>/<subscene>/<image name>.{jpg, exr (float32 SfM depth), npz (intrinsics, cam2world
camera-to-world OpenCV)}``: the preprocessing appends the suffix to the full image name, so the
files are ``1000557903_87fa96b8a4_o.jpg.jpg`` and so on. Non-metric unordered sets, one clip per
set; split ``train`` drops the scenes starting with 0015 and 0022, ``val`` keeps only them
(official).
"""

from __future__ import annotations

from datamodules.converters.base import ClipRef, Converter, register
from gcut3r.errors import ConfigError
from gcut3r.io.arrays import read_npz
from gcut3r.io.exr import read_exr_depth
from gcut3r.io.images import read_rgb

HELD_OUT = ("0015", "0022")  # scene prefixes of the official val split
SET_SIZE = 64


@register
class MegaDepth(Converter):
    name = "megadepth"
    is_metric = False
    is_video = False
    max_interval = 1

    def clips(self) -> list[ClipRef]:
        """One clip per set of the split: scene ``"<scene> <subscene>"``, frames = image names."""
        if self.split not in ("train", "val"):
            raise ConfigError(f"--split {self.split!r} is not a split of megadepth; use train or val")
        meta = read_npz(self.root / "megadepth_sets_64.npz")
        scenes, images, sets = [str(s) for s in meta["scenes"]], [str(s) for s in meta["images"]], meta["sets"]
        out = []
        for k, row in enumerate(sets):
            scene = scenes[int(row[0])]
            if scene.startswith(HELD_OUT) != (self.split == "val"):
                continue
            names = [images[int(i)] for i in row[1 : 1 + SET_SIZE]]
            out.append(ClipRef(scene, names, f"{scene.replace(' ', '_')}/set{k:05d}"))
        return out

    def load_frame(self, scene: str, frame: str):
        """(rgb (H, W, 3) uint8, SfM depth (H, W) float32 (0 invalid), K (3, 3), c2w (4, 4) OpenCV)."""
        d = self.root.joinpath(*scene.split())
        cam = read_npz(d / f"{frame}.npz")
        return read_rgb(d / f"{frame}.jpg"), read_exr_depth(d / f"{frame}.exr"), cam["intrinsics"], cam["cam2world"]
