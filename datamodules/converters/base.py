"""Converters: processed dataset layouts -> clips (``ClipData``), one small file per dataset.

A converter lists the clips of a dataset root cheaply (:meth:`Converter.clips`) and loads one clip
on demand (:meth:`Converter.load_clip`). Video datasets are cut into clips of ``clip_length``
frames taken every ``frame_step`` frames (default: an eighth of the dataset's official maximum
frame interval; clips default to max(24, 6 ``max_stride`` + 1) frames, room for 4 views at twice
the full per-gap reach); the view sampler then uses gaps of 1..``max_stride`` stored frames.
Image-collection datasets (MegaDepth sets, BlendedMVS scenes) give one unordered clip per set.

Depth convention of :meth:`Converter.load_frame`: planar z-depth, 0 = invalid, negative = sky.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from datamodules.shards.format import ClipData
from gcut3r.errors import ConfigError, MissingFileError

_REGISTRY: dict[str, type[Converter]] = {}


def register(cls: type[Converter]) -> type[Converter]:
    """Class decorator: make a converter available under ``cls.name``."""
    _REGISTRY[cls.name] = cls
    return cls


def get_converter(name: str) -> type[Converter]:
    from datamodules.converters import load_all

    load_all()
    if name not in _REGISTRY:
        raise ConfigError(f"unknown dataset {name!r}; converters: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name]


def list_converters() -> list[str]:
    from datamodules.converters import load_all

    load_all()
    return sorted(_REGISTRY)


_READS: list[set[str]] = []  # the sets being filled (innermost last)


def _audit(event: str, args: tuple) -> None:
    """Python's ``open`` audit event (``open()``, ``os.open``, ``Path.read_bytes``, ``np.load``...):
    files opened for reading go into the innermost set of :func:`recording`."""
    if event != "open" or not _READS or len(args) != 3:
        return
    path, mode, flags = args
    if not isinstance(path, (str, bytes, os.PathLike)):
        return
    reading = (flags & (os.O_WRONLY | os.O_RDWR)) == 0 if isinstance(flags, int) else "r" in str(mode)
    if reading and (mode is None or "+" not in str(mode)):
        _READS[-1].add(os.path.abspath(os.fsdecode(path)))


@contextmanager
def recording() -> Iterator[set[str]]:
    """The absolute paths of the files opened for reading meanwhile (Python's ``open`` audit event,
    and :func:`note_read` for files opened by C libraries, e.g. HDF5): the inputs of a clip that
    the conversion fingerprint records (``datamodules/convert.py``)."""
    if not getattr(_audit, "installed", False):
        sys.addaudithook(_audit)  # once per process; idle (one comparison) when nothing records
        _audit.installed = True
    found: set[str] = set()
    _READS.append(found)
    try:
        yield found
    finally:
        _READS.pop()


def note_read(path: str | Path) -> None:
    """Record a file that a C library opens (invisible to the audit event) in :func:`recording`."""
    if _READS:
        _READS[-1].add(os.path.abspath(os.fspath(path)))


@dataclass
class ClipRef:
    """A clip before loading: its scene, its frame identifiers and a dataset-unique name."""

    scene: str
    frames: list[str]
    clip: str


class Converter:
    """Base class. Subclasses set the class attributes and implement ``scenes``, ``frames`` and
    ``load_frame`` (video datasets) or override ``clips`` / ``load_clip`` (image sets).

    Args:
        root: The processed dataset root (the official preprocessing's output).
        split: ``train`` / ``test`` / ... where the layout has splits.
        clip_length: Stored frames per clip of video datasets (default: max(24, 6 max_stride + 1):
            room for 4 views at the full per-gap reach of 3 max_stride frames from every start in
            the first half of the clip, see ``datamodules/FORMAT.md``).
        frame_step: Keep every ``frame_step``-th frame (default: max(1, max_interval // 8)).
    """

    name: ClassVar[str] = ""
    is_metric: ClassVar[bool] = True
    is_video: ClassVar[bool] = True
    max_interval: ClassVar[int] = 8
    depth_format: ClassVar[str] = "png16"
    min_frames: ClassVar[int] = 4
    #: Its clips come from files under ``root`` (recorded for the conversion fingerprint).
    reads_files: ClassVar[bool] = True

    def __init__(
        self, root: str | Path, split: str = "train", clip_length: int | None = None, frame_step: int | None = None
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise MissingFileError(f"--root {str(self.root)!r} is not a directory (the processed {self.name} root)")
        self.split = split
        self.frame_step = frame_step or max(1, self.max_interval // 8)
        self.clip_length = clip_length or max(24, 2 * 3 * self.max_stride + 1)

    # ------------------------------------------------------------------ to implement
    def settings(self) -> dict[str, Any]:
        """What decides this converter's output besides the clip list (part of the resume
        fingerprint): the resolved root, split, clip length and frame step."""
        return {
            "root": str(self.root.resolve()),
            "split": self.split,
            "clip_length": self.clip_length,
            "frame_step": self.frame_step,
        }

    def scenes(self) -> list[str]:
        raise NotImplementedError

    def frames(self, scene: str) -> list[str]:
        raise NotImplementedError

    def load_frame(self, scene: str, frame: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(rgb uint8 (H, W, 3), depth float32 (H, W), K (3, 3), c2w (4, 4)) of one frame."""
        raise NotImplementedError

    # ------------------------------------------------------------------ provided
    @property
    def max_stride(self) -> int:
        """The official maximum interval in stored frames, ceil(max_interval / frame_step) >= 1
        (written into every clip; the view sampler's k, ``datamodules/sampling.py``)."""
        return max(1, math.ceil(self.max_interval / self.frame_step))

    def clips(self) -> list[ClipRef]:
        """Each scene's frames every ``frame_step``, cut into consecutive clips of ``clip_length``
        (a last clip under ``min_frames`` is dropped); named ``<scene>/<first original index>``."""
        out = []
        for scene in self.scenes():
            frames = self.frames(scene)[:: self.frame_step]
            for start in range(0, len(frames), self.clip_length):
                chunk = frames[start : start + self.clip_length]
                if len(chunk) >= self.min_frames:
                    out.append(ClipRef(scene, chunk, f"{scene}/{start * self.frame_step:06d}"))
        return out

    def load_clip(self, ref: ClipRef) -> ClipData:
        images, depth, Ks, poses, sky = [], [], [], [], []
        for frame in ref.frames:
            rgb, d, K, c2w = self.load_frame(ref.scene, frame)
            d = np.nan_to_num(np.asarray(d, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
            sky.append(d < 0)
            depth.append(np.where(d > 0, d, 0).astype(np.float32))
            images.append(rgb)
            Ks.append(np.asarray(K, np.float32))
            poses.append(np.asarray(c2w, np.float32))
        return ClipData(
            dataset=self.name,
            scene=ref.scene,
            clip=ref.clip,
            images=images,
            depth=depth,
            intrinsics=np.stack(Ks),
            c2w=np.stack(poses),
            frame_ids=[str(f) for f in ref.frames],
            is_metric=self.is_metric,
            is_video=self.is_video,
            sky=sky if any(s.any() for s in sky) else None,
            max_stride=self.max_stride,
        )
