"""What a benchmark reader returns: sequences of frames with their ground truth, and the frame
selection a protocol applies to them.

Frames: c2w camera-to-world (4, 4), OpenCV axes, metres; K (3, 3) in the image's pixels (pixel
centres at integer coordinates); depth in metres along z, <= 0 = invalid. GT depth keeps the dtype
of the official reader of its benchmark (the video-depth numerics depend on it): Sintel ``.dpt``
float32, 16-bit PNGs of the video-depth / pose benchmarks (Bonn, KITTI, ScanNet, TUM) float64
``value / divisor``; the multi-view benchmarks (7-Scenes, NRGBD) float32.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from collections.abc import Sequence as Seq
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np

from gcut3r.errors import ConfigError, InputError
from gcut3r.io.images import read_depth_png

#: Which sequences to read: names, ``"all"`` (every sequence folder in the tree) or None (the
#: benchmark's official list where it has one -- Sintel's 14 pose sequences, Bonn's 5 -- else all).
SequenceChoice = Seq[str] | Literal["all"] | None


class BenchmarkError(InputError):
    """A benchmark tree that does not have the expected layout; the message names the path."""


@dataclass
class Frame:
    """One frame: its image, optional GT depth file, K and pose, and a timestamp (seconds or index)."""

    image: Path
    timestamp: float
    depth: Path | None = None
    K: np.ndarray | None = None
    c2w: np.ndarray | None = None


@dataclass
class Sequence:
    """A benchmark sequence.

    Attributes:
        dataset: Benchmark name (``7scenes``, ``nrgbd``, ``bonn``, ``scannet``, ``tum``, ``sintel``).
        name: Sequence name within it.
        frames: The frames the protocol uses, in order.
        read_depth: GT depth file -> (H, W) metres, <= 0 where invalid, in the official reader's
            dtype (see the module docstring).
        max_depth: Protocol depth cap for video depth (metres; None = none).
        post_clip: Clip aligned predictions at this depth (Sintel).
    """

    dataset: str
    name: str
    frames: list[Frame]
    read_depth: Callable[[Path], np.ndarray] | None = None
    max_depth: float | None = 70.0
    post_clip: float | None = None
    info: dict = field(default_factory=dict)

    def depth(self, i: int) -> np.ndarray | None:
        """GT depth of frame i (metres, <= 0 invalid) or None."""
        f = self.frames[i]
        if f.depth is None or self.read_depth is None:
            return None
        return self.read_depth(f.depth)


def png_depth(scale: float, **kw: Any) -> Callable[[Path], np.ndarray]:
    """The depth reader of a benchmark's 16-bit PNGs: metres = value x ``scale``; depths under
    1 mm are invalid, as in the official loaders (``kw``: ``invalid_value``, ``max_valid``)."""
    return partial(read_depth_png, scale=scale, min_valid=1e-3, **kw)


def official_png_depth(divisor: float) -> Callable[[Path], np.ndarray]:
    """The GT reader of the official video-depth evaluation for 16-bit PNGs: float64 metres =
    value / ``divisor`` (5000 Bonn / TUM, 256 KITTI, 1000 ScanNet), 0 (no measurement) = invalid;
    no other threshold."""
    return partial(_png_float64, divisor=float(divisor))


def _png_float64(path: Path, divisor: float) -> np.ndarray:
    raw = read_depth_png(path, scale=1.0)  # the uint16 values as float32 (exact), 0 where none
    return raw.astype(np.float64) / divisor


def wanted(name: str, sequences: SequenceChoice, *aliases: str) -> bool:
    """Whether sequence ``name`` (or one of its ``aliases``) is selected by ``sequences``."""
    if sequences is None or sequences == "all":
        return True
    return any(n in sequences for n in (name, *aliases))


@dataclass(frozen=True)
class FrameSelection:
    """Which frames of a sequence a protocol feeds the model: every ``stride``-th frame from the
    first, then the first ``first`` of those (None = all), e.g. ``FrameSelection(first=10)`` =
    frames 0..9, ``FrameSelection(stride=3, first=90)`` = frames 0, 3, ..., 267."""

    stride: int = 1
    first: int | None = None

    def __post_init__(self) -> None:
        if self.stride < 1:
            raise ConfigError(f"frame stride must be >= 1, got {self.stride} (--stride)")
        if self.first is not None and self.first < 1:
            raise ConfigError(f"the frame count must be >= 1, got {self.first} (--max-frames)")

    def indices(self, n: int) -> list[int]:
        """The kept indices of a sequence of ``n`` frames."""
        return list(range(0, n, self.stride))[: self.first]

    def apply(self, seq: Sequence) -> Sequence:
        """``seq`` with only the kept frames; ``info["frame_ids"]`` = their indices in the reader's
        sequence."""
        keep = self.indices(len(seq.frames))
        info = {**seq.info, "frame_ids": keep}
        return dataclasses.replace(seq, frames=[seq.frames[i] for i in keep], info=info)

    def label(self) -> str:
        """E.g. ``all frames``, ``first 10 frames``, ``every 3rd frame, first 90``."""
        parts = [] if self.stride == 1 else [f"every {self.stride}{_ordinal(self.stride)} frame"]
        if self.first is not None:
            parts.append(f"first {self.first}" + ("" if parts else " frames"))
        return ", ".join(parts) or "all frames"


def _ordinal(n: int) -> str:
    return "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")


def select_frames(seqs: Iterable[Sequence], frames: FrameSelection | None) -> list[Sequence]:
    """Apply ``frames`` to every sequence (None = keep all frames)."""
    return [frames.apply(s) if frames is not None else s for s in seqs]


def require_dir(path: Path, what: str) -> Path:
    if not path.is_dir():
        raise BenchmarkError(f"{what}: {path} is not a folder (see gcut3r/eval/benchmarks/README.md for the layouts)")
    return path
