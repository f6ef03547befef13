"""Per-frame rules of the official dataset loaders that several converters share: masks read as
the official loaders read them, and the sky / invalid / 98th-percentile depth cut in the official
order.

Depth convention (as :meth:`Converter.load_frame` returns it): (H, W) float32 planar z-depth in
the dataset's units (metres for metric datasets), 0 = invalid, negative = sky.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from gcut3r.errors import InputError, MissingFileError
from gcut3r.io.arrays import read_array
from gcut3r.io.images import check_encoded

#: Mask pixels >= this value are set (the official loaders' threshold on 8-bit masks).
MASK_THRESHOLD = 127


def read_depth_array(path: str | Path) -> np.ndarray:
    """(H, W) float depth of a ``.npy`` file as stored (no validity rule applied yet).

    Raises:
        MissingFileError / InputError: missing, unreadable, not 2-D or not floating point.
    """
    a = read_array(path)
    if a.ndim != 2 or not np.issubdtype(a.dtype, np.floating):
        raise InputError(f"depth array {path} is {a.dtype} with shape {a.shape}; expected (H, W) floating point")
    return a


def read_official_mask(path: str | Path, shape: tuple[int, int], fix: str) -> np.ndarray:
    """(H, W) bool of a single-channel mask image, ``value >= 127``, decoded unchanged (no grey
    conversion, no rescaling of 16-bit values), as the official loaders read sky and outlier masks.

    A 3-channel file is accepted only when its channels are equal (then it is the same image).

    Args:
        path: The mask file (PNG or JPEG).
        shape: (H, W) of the depth map the mask belongs to.
        fix: What to do when the file is missing (names the release that holds it).

    Raises:
        MissingFileError: the file does not exist (the message ends with ``fix``).
        InputError: the file cannot be decoded, has several different channels or another size.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError as err:
        raise MissingFileError(f"mask {path} does not exist; {fix}") from err
    except OSError as err:
        raise InputError(f"cannot read mask {path}: {err}") from err
    check_encoded(data, f"mask {path}")
    try:
        m = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        m = None
    if m is None:
        raise InputError(f"cannot decode mask {path} (empty, damaged or not an image)")
    if m.ndim == 3:
        if not (m == m[..., :1]).all():
            raise InputError(
                f"mask {path} has {m.shape[2]} different channels; the official loaders read masks as "
                "single-channel images (>= 127: set): save it as a greyscale image"
            )
        m = m[..., 0]
    if m.shape != tuple(shape):
        raise InputError(f"mask {path} is {m.shape[1]}x{m.shape[0]} (WxH) but its depth map is {shape[1]}x{shape[0]}")
    return m >= MASK_THRESHOLD


def sky_then_percentile(
    depth: np.ndarray,
    sky: np.ndarray | None = None,
    invalid: np.ndarray | None = None,
    max_depth: float | None = None,
    q: float = 98.0,
) -> np.ndarray:
    """The official order of the sky and outlier rules (Map-free, DL3DV, TartanAir loaders).

    1. sky pixels -> -1;
    2. ``invalid`` pixels (e.g. DL3DV's outlier mask) -> 0, also where they are sky;
    3. depth > ``max_depth`` -> 0 (sky stays -1);
    4. NaN / +-inf -> 0;
    5. depth above the q-th percentile of the positive depths (sky excluded, it is negative) -> 0.

    Args:
        depth: (H, W) depth as stored (any float dtype; not modified).
        sky, invalid: (H, W) bool masks or None.
        max_depth: Far limit in the depth's units, or None.
        q: Percentile of the outlier cut.

    Returns:
        (H, W) float32 depth: > 0 valid, 0 invalid, -1 sky.
    """
    d = np.array(depth, dtype=np.float32, copy=True)
    if sky is not None:
        d[sky] = -1.0
    if invalid is not None:
        d[invalid] = 0.0
    if max_depth is not None:
        d[d > max_depth] = 0.0
    d = np.nan_to_num(d, nan=0.0, posinf=0.0, neginf=0.0)
    positive = d[d > 0]
    if positive.size:
        d[d > np.percentile(positive, q)] = 0.0
    return d
