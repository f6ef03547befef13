"""Frames of a capture: a folder of images or a video file, read lazily one frame at a time.

Every frame has an ``index`` in the full input (before ``stride``), a ``name`` (the image's file
stem, or ``frame_000123`` for video) and, where the name parses as a number (TUM-style
``1305031102.175304.png``) or the video gives one, a ``timestamp`` in seconds.
"""

from __future__ import annotations

import re
import signal
import threading
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from gcut3r.errors import InputError
from gcut3r.io.images import check_encoded, read_rgb
from gcut3r.io.names import check_file_name

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")


@dataclass(frozen=True)
class FrameInfo:
    """Where a frame comes from. ``index`` counts all input frames (stride not applied)."""

    index: int
    name: str
    timestamp: float | None
    path: Path | None = None


@dataclass(frozen=True)
class FrameTable:
    """Every frame of a capture *before* ``stride`` / ``max_frames``, as prior files see them
    (row i of a per-frame file belongs to input frame i).

    Attributes:
        frames: The input frames (indices 0..F-1); empty for a video that does not report its
            frame count.
        size: (W, H) of the images in pixels.
        is_video: Video input (frames are matched by index, never by timestamp).
        kept: Indices of the frames that will be reconstructed (after stride / max_frames), or
            None when a video does not say.
    """

    frames: list[FrameInfo]
    size: tuple[int, int]
    is_video: bool = False
    kept: list[int] | None = None

    @property
    def count(self) -> int | None:
        """Number of input frames (None for a video that does not report it)."""
        return len(self.frames) if self.frames or not self.is_video else None

    @property
    def timed(self) -> bool:
        """Whether file rows can be matched by timestamp: image names that parse as seconds."""
        return not self.is_video and bool(self.frames) and all(f.timestamp is not None for f in self.frames)

    @property
    def first_kept(self) -> int | None:
        """Index of the first reconstructed frame."""
        return self.kept[0] if self.kept else (0 if self.frames or self.is_video else None)

    def by_name(self) -> dict[str, int]:
        """{frame name (file stem): index}."""
        return {f.name: f.index for f in self.frames}


def _head_and_tail(path: Path, head: int = 32, tail: int = 64) -> bytes:
    """The bytes :func:`gcut3r.io.images.check_encoded` looks at, without reading the file: a
    PNG's first ``head`` bytes (signature and size) or a JPEG's start marker, then the file's
    last ``tail`` bytes (a valid JPEG's tail holds no start-of-frame marker, so none is misread);
    the whole file when it is small."""
    try:
        with open(path, "rb") as f:
            start = f.read(head)
            size = f.seek(0, 2)
            if size <= head + tail:
                f.seek(0)
                return f.read()
            f.seek(size - tail)
            end = f.read(tail)
    except OSError as err:
        raise InputError(f"cannot read image {path}: {err}") from err
    return (start[:2] if start[:2] == b"\xff\xd8" else start) + end


def _natural_key(p: Path) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def _timestamp(stem: str) -> float | None:
    try:
        return float(stem)
    except ValueError:
        return None


#: Inputs read live through OpenCV: a camera index (``cam:0``) or a stream URL.
LIVE_PREFIXES = ("cam:", "rtsp://", "rtsps://", "rtmp://", "http://", "https://", "udp://", "tcp://")


def is_live(path: str | Path) -> bool:
    """Whether an input names a camera or a stream rather than a file or folder."""
    return str(path).startswith(LIVE_PREFIXES)


class FrameSource:
    """The frames of ``path`` (folder of images, video, camera or stream), after ``stride`` and
    ``max_frames``.

    Args:
        path: A folder with images (sorted by natural order of the file names), a video file, a
            camera (``cam:0``) or a stream URL (``rtsp://...``, ``http://...``). Cameras and streams
            run until they end, ``max_frames``, or Ctrl-C (which ends the stream, not the run).
        stride: Keep every ``stride``-th input frame (1 = all).
        max_frames: Stop after this many kept frames (None = all).

    Raises:
        InputError: Missing path, no images, unreadable video.
    """

    def __init__(self, path: str | Path, stride: int = 1, max_frames: int | None = None) -> None:
        self.name = str(path)
        self.live = is_live(path)
        self.path = Path(path)
        if stride < 1:
            raise InputError(f"--stride must be >= 1, got {stride}")
        if max_frames is not None and max_frames < 1:
            raise InputError(f"--max-frames must be >= 1, got {max_frames}")
        self.stride, self.max_frames = stride, max_frames
        if self.live:
            cap = self._open()
            self.fps = float(cap.get(cv2.CAP_PROP_FPS)) or None
            cap.release()
            self.is_video, self._infos, self._all, self._count = True, None, [], None
            self._size = None
            self.frames_missing = 0
            self.frames_decoded = None
            return
        if not self.path.exists():
            raise InputError(f"input {self.path} does not exist (give a folder of images or a video file)")
        self.is_video = self.path.is_file()
        if self.is_video:
            if self.path.suffix.lower() not in VIDEO_SUFFIXES:
                raise InputError(
                    f"input {self.path} is a file but not a video ({', '.join(VIDEO_SUFFIXES)}); "
                    "for images give their folder"
                )
            cap = cv2.VideoCapture(str(self.path))
            if not cap.isOpened():
                raise InputError(f"OpenCV cannot open the video {self.path} (codec missing?); extract frames first")
            self.fps = float(cap.get(cv2.CAP_PROP_FPS)) or None
            count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            cap.release()
            self._infos = None
            self._all: list[FrameInfo] = []
            self._count = count if count > 0 else None
        else:
            files = sorted(
                (p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")),
                key=_natural_key,
            )
            if not files:
                raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {self.path}")
            if (self.path / "summary.json").is_file() and (self.path / "cameras.json").is_file():
                raise InputError(
                    f"{self.path} holds a gcut3r reconstruction (summary.json, cameras.json), not a capture; give the "
                    "folder of the input images"
                )
            self.fps = None
            self._all = [FrameInfo(i, p.stem, _timestamp(p.stem), p) for i, p in enumerate(files)]
            self._infos = self._select(self._all)
            self._count = len(self._all)
        self._size: tuple[int, int] | None = None
        #: Video frames that the container announced but that did not decode (after iterating).
        self.frames_missing = 0
        self.frames_decoded: int | None = None

    def _open(self) -> cv2.VideoCapture:
        """An opened OpenCV capture of the camera or stream."""
        if self.name.startswith("cam:"):
            try:
                index = int(self.name[4:])
            except ValueError:
                raise InputError(f"input {self.name!r}: a camera is cam:N with N its index (e.g. cam:0)") from None
            cap = cv2.VideoCapture(index)
        else:
            cap = cv2.VideoCapture(self.name)
        if not cap.isOpened():
            raise InputError(f"OpenCV cannot open {self.name} (no such camera, or the stream is unreachable)")
        return cap

    def _select(self, infos: list[FrameInfo]) -> list[FrameInfo]:
        kept = infos[:: self.stride]
        return kept[: self.max_frames] if self.max_frames is not None else kept

    @property
    def num_input_frames(self) -> int | None:
        """Frames in the input before stride (None when a video does not say)."""
        return self._count

    def infos(self) -> list[FrameInfo] | None:
        """The kept frames of an image folder (known without decoding); None for video."""
        return list(self._infos) if self._infos is not None else None

    def kept_infos(self) -> list[FrameInfo]:
        """The kept frames; for a video named ``frame_<index>`` without timestamps."""
        if self._infos is not None:
            return list(self._infos)
        return [FrameInfo(i * self.stride, f"frame_{i * self.stride:06d}", None) for i in range(len(self))]

    def table(self) -> FrameTable:
        """Every input frame before stride (see :class:`FrameTable`); decodes the first frame."""
        size = self.first_size()
        if self._infos is not None:
            return FrameTable(list(self._all), size, False, [f.index for f in self._infos])
        n = self._count or 0
        frames = [FrameInfo(i, f"frame_{i:06d}", i / self.fps if self.fps else None) for i in range(n)]
        kept = [f.index for f in self.kept_infos()] if self._count is not None else None
        return FrameTable(frames, size, True, kept)

    def check_files(self) -> None:
        """Refuse, before anything is decoded, a folder's image whose name is not a plain file
        name (a newline or other control character: the name is written into ``cameras.json``
        and the scene exports) or that is cut short or claims too many pixels: the checks of
        :func:`gcut3r.io.images.check_encoded` on each file's first and last bytes (two small
        reads per frame, not a decode). Damage that only decoding finds (garbled pixel data behind
        an intact end) is found when the frame is read. Videos and live inputs: nothing to check."""
        for info in self._infos or []:
            if info.path is not None:
                check_file_name(info.path.name, f"image {info.path!r}", "rename the file")
                check_encoded(_head_and_tail(info.path), f"image {info.path}")

    def __len__(self) -> int:
        if self._infos is not None:
            return len(self._infos)
        if self._count is None:
            raise InputError(f"the video {self.path} does not report its frame count")
        n = (self._count + self.stride - 1) // self.stride
        return min(n, self.max_frames) if self.max_frames is not None else n

    def first_size(self) -> tuple[int, int]:
        """(W, H) of the first frame (decodes it)."""
        for _, rgb in self:
            return rgb.shape[1], rgb.shape[0]
        raise InputError(f"{self.path} has no decodable frames")

    def __iter__(self) -> Iterator[tuple[FrameInfo, np.ndarray]]:
        """Yield (info, rgb) with rgb (H, W, 3) uint8; every frame must have the first frame's size."""
        size = None
        for info, rgb in self._frames():
            if size is None:
                size = rgb.shape[:2]
            elif rgb.shape[:2] != size:
                raise InputError(
                    f"frame {info.name} is {rgb.shape[1]}x{rgb.shape[0]} but the first frame is {size[1]}x{size[0]}; "
                    "all frames of a capture must have one size"
                )
            yield info, rgb

    def _frames(self) -> Iterator[tuple[FrameInfo, np.ndarray]]:
        if self._infos is not None:
            for info in self._infos:
                yield info, read_rgb(info.path)  # damaged files are refused, naming them
            return
        cap = self._open() if self.live else cv2.VideoCapture(str(self.path))
        kept, index = 0, 0
        # Ctrl-C ends a camera or stream at the next frame (what came so far is reconstructed and
        # written); a second Ctrl-C interrupts as usual
        stopped = [False]
        previous = None

        def stop(signum, frame) -> None:
            if stopped[0]:
                raise KeyboardInterrupt
            stopped[0] = True

        if self.live and threading.current_thread() is threading.main_thread():
            previous = signal.signal(signal.SIGINT, stop)
        try:
            while self.max_frames is None or kept < self.max_frames:
                if stopped[0]:
                    break
                ok, bgr = cap.read()
                if not ok:
                    break
                if index % self.stride == 0:
                    t = index / self.fps if self.fps else None
                    yield FrameInfo(index, f"frame_{index:06d}", t), cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                    kept += 1
                index += 1
        finally:
            cap.release()
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
        self.frames_decoded = index
        if self.max_frames is None and self._count is not None and index < self._count:
            self.frames_missing = self._count - index
            warnings.warn(
                f"{self.path}: the video reports {self._count} frames but only {index} decode (damaged or cut short); "
                f"the {self.frames_missing} missing frames are skipped",
                UserWarning,
                stacklevel=2,
            )
