"""BlendedMVS, processed by the official preprocessing plus the authors' overlap set.

``ROOT/<scene>/<basename>.{jpg, exr (float32 rendered SfM depth), npz (intrinsics, R_cam2world,
t_cam2world: camera-to-world OpenCV)}`` and ``ROOT/new_overlap.h5``: one HDF5 group per scene with
``basenames`` (the images the official loader uses, in score-matrix order), ``indices`` (2, M),
``values`` (M,) and the attribute ``shape`` of a sparse co-visibility score matrix. Non-metric
unordered image sets; each scene is cut into clips of up to 64 images.

With ``new_overlap.h5`` (reading it needs the optional extra ``gcut3r[h5]``; the file is never
skipped silently), a scene's images are its ``basenames`` and the clip's ``overlap`` holds the
official loader's walk weights: max(score - 0.2, 0). Without the file, the scenes are the folders,
the images every ``.jpg``, and the co-visibility is estimated from the poses (viewing-direction
agreement times distance falloff).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datamodules.converters.base import ClipRef, Converter, register
from datamodules.converters.h5 import as_str, open_h5
from gcut3r.errors import InputError
from gcut3r.io.arrays import read_npz
from gcut3r.io.exr import read_exr_depth
from gcut3r.io.images import read_rgb

OVERLAP = "new_overlap.h5"
SCORE_THRESHOLD = 0.2  # the official loader's walk uses only scores above this, minus it


def pose_overlap(c2w: np.ndarray) -> np.ndarray:
    """(N, N) in [0, 1]: cosine of the angle between optical axes (clipped at 0) x exp(-d / median d)."""
    z = c2w[:, :3, 2]
    centres = c2w[:, :3, 3]
    cos = np.clip(z @ z.T, 0, 1)
    dist = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
    scale = np.median(dist[dist > 0]) if (dist > 0).any() else 1.0
    return (cos * np.exp(-dist / scale)).astype(np.float32)


def read_overlap(path: Path) -> dict[str, tuple[list[str], np.ndarray]]:
    """scene -> (basenames, (N, N) float32 walk weights max(score - 0.2, 0)) of ``new_overlap.h5``."""
    out = {}
    with open_h5(path, "the official BlendedMVS co-visibility scores") as f:
        for scene in f:
            g = f[scene]
            try:
                names = [as_str(b) for b in g["basenames"][()]]
                rows, cols = np.asarray(g["indices"][()], np.int64)
                values = np.asarray(g["values"][()], np.float32)
                shape = tuple(int(s) for s in g.attrs["shape"])
                scores = np.zeros(shape, np.float32)
                scores[rows, cols] = values
            except (KeyError, TypeError, ValueError, IndexError) as err:
                raise InputError(
                    f"{path}: scene {scene!r} is not a group with basenames, indices (2, M), values and a shape "
                    f"attribute ({err}); download the overlap set again"
                ) from err
            if shape != (len(names), len(names)):
                raise InputError(f"{path}: scene {scene!r} has {len(names)} basenames but a {shape} score matrix")
            out[scene] = (names, np.maximum(scores - np.float32(SCORE_THRESHOLD), 0).astype(np.float32))
    return out


@register
class BlendedMVS(Converter):
    name = "blendedmvs"
    is_metric = False
    is_video = False
    max_interval = 1
    max_frames = 64

    def _overlap(self) -> dict[str, tuple[list[str], np.ndarray]] | None:
        """The official scores (cached), or None without ``new_overlap.h5``."""
        if not hasattr(self, "_scores"):
            path = self.root / OVERLAP
            self._scores = read_overlap(path) if path.is_file() else None
        return self._scores

    def clips(self) -> list[ClipRef]:
        """Consecutive chunks of up to 64 images per scene (scenes sorted)."""
        scores = self._overlap()
        if scores is None:
            groups = {
                s: sorted(p.stem for p in (self.root / s).glob("*.jpg"))
                for s in sorted(p.name for p in self.root.iterdir() if p.is_dir())
            }
        else:
            groups = {s: scores[s][0] for s in sorted(scores)}
        out = []
        for scene, names in groups.items():
            for start in range(0, len(names), self.max_frames):
                chunk = names[start : start + self.max_frames]
                if len(chunk) >= self.min_frames:
                    out.append(ClipRef(scene, chunk, f"{scene}/{start:06d}"))
        return out

    def load_frame(self, scene: str, frame: str):
        """(rgb (H, W, 3) uint8, depth (H, W) float32 (0 invalid), K (3, 3), c2w (4, 4) OpenCV)."""
        d = self.root / scene
        cam = read_npz(d / f"{frame}.npz")
        c2w = np.eye(4, dtype=np.float32)
        c2w[:3, :3], c2w[:3, 3] = cam["R_cam2world"], cam["t_cam2world"]
        return read_rgb(d / f"{frame}.jpg"), read_exr_depth(d / f"{frame}.exr"), cam["intrinsics"], c2w

    def load_clip(self, ref: ClipRef):
        """The clip with its ``overlap`` (N, N): the official weights, or the pose estimate."""
        clip = super().load_clip(ref)
        scores = self._overlap()
        if scores is None:
            clip.overlap = pose_overlap(clip.c2w)
        else:
            names, weights = scores[ref.scene]
            row = {n: i for i, n in enumerate(names)}
            ids = [row[f] for f in ref.frames]
            clip.overlap = weights[np.ix_(ids, ids)]
        return clip
