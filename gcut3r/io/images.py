"""Low-level image readers: RGB images, 16-bit PNG / ``.npy`` / EXR depth maps, masks, and image
sizes read from file headers. Every reader raises :class:`gcut3r.errors.InputError` naming the file.

Depth is returned as (H, W) float32 metres along the camera z axis with 0 where invalid
(non-finite, <= 0, or outside the reader's validity range).

Before decoding, PNG and JPEG files are checked from their bytes: the header's size against
:data:`MAX_IMAGE_PIXELS` (a file that claims more is refused, not decoded: a small file can claim a
huge image), and the end of the file (a truncated PNG or JPEG would otherwise decode with grey
rows). JPEG pixels are decoded by :func:`decode_image`, which refuses a JPEG that libjpeg reports
as corrupt (damaged scan data behind an intact end marker decodes with grey or garbled blocks).
"""

from __future__ import annotations

import os
import struct
import sys
import tempfile
import threading
from pathlib import Path
from typing import IO

import cv2
import numpy as np

from gcut3r.errors import InputError, MissingFileError

#: File types :func:`read_depth` understands.
DEPTH_SUFFIXES = (".png", ".npy", ".exr")
#: The largest image (pixels) any reader decodes: 100 MP, e.g. 12000 x 8000.
MAX_IMAGE_PIXELS = 100_000_000
_PNG = b"\x89PNG\r\n\x1a\n"
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(W, H) from a JPEG's start-of-frame segment, or None when there is none."""
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        length = struct.unpack(">H", data[i + 2 : i + 4])[0]
        if marker in _JPEG_SOF:
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            return w, h
        i += 2 + length
    return None


def encoded_size(data: bytes) -> tuple[int, int] | None:
    """(W, H) of PNG or JPEG bytes from the header (None for other formats)."""
    if data[:8] == _PNG and len(data) >= 24:
        w, h = struct.unpack(">II", data[16:24])
        return w, h
    if data[:2] == b"\xff\xd8":
        return _jpeg_size(data)
    return None


def check_encoded(data: bytes, what: str) -> None:
    """Refuse PNG / JPEG bytes that claim more than :data:`MAX_IMAGE_PIXELS` or are cut short.

    Raises:
        InputError: naming ``what`` (a file or a shard member) and the limit or the damage.
    """
    size = encoded_size(data)
    if size is not None and size[0] * size[1] > MAX_IMAGE_PIXELS:
        raise InputError(
            f"{what} claims {size[0]}x{size[1]} pixels, more than the limit of {MAX_IMAGE_PIXELS:,}; "
            "downscale it (gcut3r resizes to 512 px anyway)"
        )
    if data[:8] == _PNG and b"IEND" not in data[-12:]:
        raise InputError(f"{what} is a truncated PNG (no IEND chunk at its end); the file is damaged")
    if data[:2] == b"\xff\xd8" and not data[-64:].rstrip(b"\x00\r\n ").endswith(b"\xff\xd9"):
        raise InputError(f"{what} is a truncated JPEG (no end-of-image marker); the file is damaged")


def _read_bytes(path: str | Path, what: str) -> bytes:
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError as err:
        raise MissingFileError(f"{what} {path} does not exist") from err
    except OSError as err:
        raise InputError(f"cannot read {what} {path}: {err}") from err
    check_encoded(data, f"{what} {path}")
    return data


#: What libjpeg prints (to the process's stderr) when it decodes a damaged file and goes on
#: (its "warnings": JWRN_HIT_MARKER, JWRN_EXTRANEOUS_DATA, JWRN_HUFF_BAD_CODE, JWRN_MUST_RESYNC,
#: JWRN_ARITH_BAD_CODE, JWRN_JPEG_EOF, JWRN_NOT_SEQUENTIAL, JWRN_BOGUS_PROGRESSION).
_LIBJPEG_CORRUPT = (
    b"Corrupt JPEG data",
    b"Premature end of JPEG file",
    b"Invalid SOS parameters",
    b"Inconsistent progression sequence",
)
_STDERR_LOCK = threading.Lock()
#: One reusable temporary file per process, by pid: a forked loader worker must not share its
#: parent's file (and so its offset) with its siblings.
_capture: dict[int, IO[bytes]] = {}
# no fork while descriptor 2 is redirected (the child would keep it so) or the lock is held
if hasattr(os, "register_at_fork"):
    os.register_at_fork(
        before=_STDERR_LOCK.acquire, after_in_parent=_STDERR_LOCK.release, after_in_child=_STDERR_LOCK.release
    )


def _imdecode_with_stderr(buf: np.ndarray, flags: int) -> tuple[np.ndarray | None, bytes]:
    """``cv2.imdecode`` with file descriptor 2 sent to a temporary file meanwhile: (image, what
    libjpeg printed). Whatever else was written to the descriptor then is passed on to stderr."""
    with _STDERR_LOCK:
        pid = os.getpid()
        if pid not in _capture:
            _capture.clear()  # a forked child drops its parent's (the parent keeps it open)
            _capture[pid] = tempfile.TemporaryFile()  # noqa: SIM115 (kept open, reused)
        tmp = _capture[pid]
        tmp.seek(0)
        tmp.truncate()
        sys.stderr.flush()
        saved = os.dup(2)
        try:
            os.dup2(tmp.fileno(), 2)
            try:
                img = cv2.imdecode(buf, flags)
            finally:
                os.dup2(saved, 2)
        finally:
            os.close(saved)
        tmp.seek(0)
        printed = tmp.read()
    other = b"".join(line for line in printed.splitlines(True) if not line.startswith(_LIBJPEG_CORRUPT))
    if other:
        os.write(2, other)
    return img, printed


def decode_image(data: bytes, flags: int, what: str) -> np.ndarray | None:
    """``cv2.imdecode`` of image bytes (None when they do not decode); a JPEG that libjpeg reports
    as corrupt while decoding is refused: libjpeg's warnings are read from the process's stderr
    (file descriptor 2), which is redirected for the call (a lock keeps threads apart).

    Raises:
        InputError: a corrupt JPEG, naming ``what`` and libjpeg's message.
    """
    buf = np.frombuffer(data, np.uint8)
    try:
        if data[:2] != b"\xff\xd8":
            return cv2.imdecode(buf, flags)
        try:
            img, printed = _imdecode_with_stderr(buf, flags)
        except OSError:  # no usable descriptor 2 (a closed stderr): decode unchecked
            return cv2.imdecode(buf, flags)
    except cv2.error:
        return None
    for line in printed.splitlines():
        if line.startswith(_LIBJPEG_CORRUPT):
            message = line.decode("utf-8", "replace").strip()
            raise InputError(f"{what} is a corrupt JPEG (libjpeg: {message}); the file is damaged")
    return img


def read_rgb(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB of an image file (any format OpenCV reads; PNG and JPEG checked first)."""
    bgr = decode_image(_read_bytes(path, "image"), cv2.IMREAD_COLOR, f"image {path}")
    if bgr is None:
        raise InputError(f"cannot read image {path} (empty, damaged or not an image)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def read_alpha(path: str | Path, threshold: int = 128) -> np.ndarray | None:
    """(H, W) bool of a PNG's alpha channel, ``alpha >= threshold`` (opaque = True), or None for
    files without one: only the first 26 bytes (the PNG header's colour type) are read unless the
    file is an RGBA / grey-alpha PNG, which is then read and decoded again."""
    try:
        with open(path, "rb") as f:
            head = f.read(26)
    except OSError as err:
        raise InputError(f"cannot read image {path}: {err}") from err
    if head[:8] != _PNG or len(head) < 26 or head[25] not in (4, 6):
        return None
    raw = decode_image(_read_bytes(path, "image"), cv2.IMREAD_UNCHANGED, f"image {path}")
    if raw is None or raw.ndim != 3 or raw.shape[2] not in (2, 4):
        return None
    alpha = raw[..., -1]
    limit = threshold * 257 if alpha.dtype == np.uint16 else threshold
    return alpha >= limit


def read_mask(path: str | Path, threshold: int = 127) -> np.ndarray:
    """(H, W) bool of a grey-level mask image: pixel >= ``threshold``."""
    m = decode_image(_read_bytes(path, "mask"), cv2.IMREAD_GRAYSCALE, f"mask {path}")
    if m is None:
        raise InputError(f"cannot read mask {path}")
    return m >= threshold


def _valid_depth(depth: np.ndarray, min_valid: float, max_valid: float | None) -> np.ndarray:
    depth = depth.astype(np.float32, copy=False)
    bad = ~np.isfinite(depth) | (depth <= 0) | (depth < min_valid)
    if max_valid is not None:
        bad |= depth > max_valid
    depth[bad] = 0
    return depth


def read_depth_png(
    path: str | Path,
    scale: float,
    *,
    invalid_value: int | None = None,
    min_valid: float = 0.0,
    max_valid: float | None = None,
) -> np.ndarray:
    """A single-channel 16-bit PNG as metres: ``value * scale`` (e.g. 1e-3 for millimetres).

    Args:
        scale: Metres per unit.
        invalid_value: A raw value meaning "no measurement" (e.g. 65535), set to 0.
        min_valid, max_valid: Metres below / above which a pixel counts as invalid (0).
    """
    raw = decode_image(_read_bytes(path, "depth image"), cv2.IMREAD_UNCHANGED, f"depth image {path}")
    if raw is None:
        raise InputError(f"cannot read depth image {path}")
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise InputError(
            f"depth image {path} is {raw.dtype} with shape {raw.shape}; expected a single-channel 16-bit PNG "
            "(8-bit images and colour maps do not hold metric depth)"
        )
    if invalid_value is not None:
        raw = np.where(raw == invalid_value, 0, raw)
    return _valid_depth(raw.astype(np.float32) * np.float32(scale), min_valid, max_valid)


def read_depth(path: str | Path, scale: float = 1e-3) -> np.ndarray:
    """A depth map of any supported file type, as metres with 0 where invalid.

    * ``.png``: 16-bit, metres = value x ``scale``;
    * ``.npy``: float arrays are metres; integer arrays are scaled like PNG;
    * ``.exr``: float metres (first depth channel, see :func:`gcut3r.io.exr.read_exr_depth`).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".png":
        return read_depth_png(path, scale)
    if suffix == ".exr":
        from gcut3r.io.exr import read_exr_depth

        return _valid_depth(read_exr_depth(path), 0.0, None)
    if suffix == ".npy":
        try:
            raw = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as err:
            raise InputError(f"cannot read depth array {path}: {err}") from err
        if raw.ndim != 2:
            raise InputError(f"depth array {path} has shape {raw.shape}; expected (H, W)")
        if np.issubdtype(raw.dtype, np.floating):
            return _valid_depth(raw.astype(np.float32), 0.0, None)
        if np.issubdtype(raw.dtype, np.integer):
            return _valid_depth(raw.astype(np.float32) * np.float32(scale), 0.0, None)
        raise InputError(f"depth array {path} has dtype {raw.dtype}; expected float metres or integer units")
    raise InputError(f"depth file {path}: unsupported type {suffix!r}; use one of {', '.join(DEPTH_SUFFIXES)}")


def image_size(path: str | Path) -> tuple[int, int]:
    """(W, H) of a PNG image or an (H, W) ``.npy`` array from the file header, without decoding;
    other formats are decoded."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            shape = np.load(path, mmap_mode="r", allow_pickle=False).shape
        except (OSError, ValueError) as err:
            raise InputError(f"cannot read array {path}: {err}") from err
        if len(shape) != 2:
            raise InputError(f"array {path} has shape {shape}; expected (H, W)")
        return shape[1], shape[0]
    if suffix == ".png":
        try:
            with open(path, "rb") as f:
                head = f.read(24)
        except OSError as err:
            raise InputError(f"cannot read {path}: {err}") from err
        if head[:8] != b"\x89PNG\r\n\x1a\n" or len(head) < 24:
            raise InputError(f"{path} is not a PNG file")
        w, h = struct.unpack(">II", head[16:24])
        return w, h
    if suffix == ".exr":
        from gcut3r.io.exr import read_exr_depth

        d = read_exr_depth(path)
        return d.shape[1], d.shape[0]
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"cannot read image {path}")
    return img.shape[1], img.shape[0]
