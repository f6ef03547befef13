"""The gcut3r shard format, version 1 (specified in ``datamodules/FORMAT.md``).

One WebDataset sample = one clip of one scene. Letter legend: N frames, H x W pixels.
"""

from __future__ import annotations

import dataclasses
import io
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch

from gcut3r.errors import ConfigError, InputError
from gcut3r.geometry.validity import first_problem, intrinsics_problems, pose_problems
from gcut3r.io.images import check_encoded, encoded_size

FORMAT = "gcut3r-shards"
VERSION = 1
PNG16_MAX = 65535


@dataclass
class ClipData:
    """A clip in memory.

    Attributes:
        dataset, scene, clip: Names (``clip`` unique within the dataset).
        images: N RGB uint8 arrays (H, W, 3): a list, or :class:`LazyFrames` (decoded when indexed)
            for a clip read with :func:`open_clip`; the same holds for ``depth`` and ``sky``.
        depth: N float32 arrays (H, W): planar z-depth (metres if ``is_metric``), 0 = invalid.
        intrinsics: (N, 3, 3) float32 pinhole K in pixels (OpenCV; pixel (0, 0) = centre of the
            top-left pixel).
        c2w: (N, 4, 4) float32 camera-to-world, OpenCV camera axes.
        frame_ids: N frame names.
        is_metric: Depth and poses in metres.
        is_video: Frames are ordered in time (else an unordered set).
        sky: N bool arrays (H, W) or None.
        overlap: (N, N) float32 co-visibility scores of an unordered set, or None.
        max_stride: Largest gap (stored frames) between time-consecutive views of this clip: the
            dataset's official maximum interval / the converter's ``frame_step`` (the view
            sampler's k unless the dataset's policy sets one, ``datamodules/sampling.py``).
    """

    dataset: str
    scene: str
    clip: str
    images: Sequence[np.ndarray]
    depth: Sequence[np.ndarray]
    intrinsics: np.ndarray
    c2w: np.ndarray
    frame_ids: list[str]
    is_metric: bool
    is_video: bool
    sky: Sequence[np.ndarray] | None = None
    overlap: np.ndarray | None = None
    max_stride: int = 1
    extra: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.images)


class SampleError(ValueError):
    """A shard sample with missing, unreadable or inconsistent members (readers skip and count it)."""


def check_cameras(intrinsics: np.ndarray, c2w: np.ndarray, sizes: list[tuple[int, int]], where: str) -> None:
    """Every frame's K (N, 3, 3) and camera-to-world pose (N, 4, 4) obey the camera rules of
    :mod:`gcut3r.geometry.validity` (the rules the priors obey), for images of ``sizes`` [(H, W)].

    Raises:
        SampleError: naming ``where``, the frame, the field and the rule.
    """
    n = len(sizes)
    if intrinsics.shape != (n, 3, 3) or c2w.shape != (n, 4, 4):
        raise SampleError(f"{where}: intrinsics {intrinsics.shape} / c2w {c2w.shape} do not fit {n} frames")
    K, P = torch.from_numpy(np.asarray(intrinsics, np.float64)), torch.from_numpy(np.asarray(c2w, np.float64))
    flagged = torch.zeros(n, dtype=torch.bool)  # all frames at once (one call per image size) ...
    for bad, _ in pose_problems(P):
        flagged |= bad
    for size in set(sizes):
        rows = torch.tensor([i for i, s in enumerate(sizes) if s == size])
        for bad, _ in intrinsics_problems(K[rows], size):
            flagged[rows] |= bad
    for i in flagged.nonzero().flatten().tolist():  # ... then the first bad frame's first rule, by name
        for name, problems in (
            ("intrinsics", intrinsics_problems(K[i : i + 1], sizes[i])),
            ("c2w", pose_problems(P[i : i + 1])),
        ):
            found = first_problem(problems)
            if found is not None:
                raise SampleError(f"{where}: frame {i} {name} {found[0]}")


def sample_key(dataset: str, clip: str) -> str:
    """A WebDataset key: no dots (WebDataset splits keys from extensions at the first dot)."""
    return f"{dataset}__{clip}".replace(".", "_").replace("/", "--")


def _png16(depth: np.ndarray, scale: float) -> bytes:
    q = np.where(depth > 0, np.round(depth / scale), 0)
    ok, buf = cv2.imencode(".png", np.clip(q, 0, PNG16_MAX).astype(np.uint16))
    assert ok
    return buf.tobytes()


def depth_scale_for(depth: list[np.ndarray], metric: bool = True) -> float:
    """Units per PNG step: for metric clips 1 mm while the depth fits (<= 65.535 m); otherwise
    (longer ranges, or SfM units of any size) the clip's maximum depth / 65535."""
    top = max((float(d[d > 0].max()) if (d > 0).any() else 0.0) for d in depth)
    if metric and top <= PNG16_MAX * 1e-3:
        return 1e-3
    return max(top, 1e-12) / PNG16_MAX


def encode_clip(clip: ClipData, depth_format: str = "png16", jpeg_quality: int = 95) -> dict[str, bytes | str]:
    """The members of one sample: ``meta.json``, ``cams.npz``, per frame ``fNNN.jpg``,
    ``fNNN.depth.png`` (uint16 x ``depth_scale``) or ``fNNN.depth.npy`` (float32), ``fNNN.sky.png``."""
    if depth_format not in ("png16", "npy"):
        raise ConfigError(f"depth_format must be 'png16' or 'npy', got {depth_format!r}")
    n = len(clip)
    if n < 1:
        raise SampleError(f"{clip.dataset} clip {clip.clip}: no frames")
    check_cameras(
        np.asarray(clip.intrinsics),
        np.asarray(clip.c2w),
        [d.shape[:2] for d in clip.depth],
        f"{clip.dataset} clip {clip.clip}",
    )
    scale = depth_scale_for(clip.depth, clip.is_metric) if depth_format == "png16" else None
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "dataset": clip.dataset,
        "scene": clip.scene,
        "clip": clip.clip,
        "frame_ids": list(clip.frame_ids),
        "num_frames": n,
        "is_metric": bool(clip.is_metric),
        "is_video": bool(clip.is_video),
        "depth_format": depth_format,
        "depth_scale": scale,
        "max_stride": int(clip.max_stride),
        **({"extra": clip.extra} if clip.extra else {}),
    }
    cams = io.BytesIO()
    arrays = {"intrinsics": np.asarray(clip.intrinsics, np.float32), "c2w": np.asarray(clip.c2w, np.float32)}
    if clip.overlap is not None:
        arrays["overlap"] = np.asarray(clip.overlap, np.float32)
    np.savez(cams, **arrays)
    out: dict[str, bytes | str] = {
        "__key__": sample_key(clip.dataset, clip.clip),
        "meta.json": json.dumps(meta).encode(),
        "cams.npz": cams.getvalue(),
    }
    for i in range(n):
        ok, jpg = cv2.imencode(
            ".jpg", cv2.cvtColor(clip.images[i], cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]
        )
        assert ok
        out[f"f{i:03d}.jpg"] = jpg.tobytes()
        d = np.nan_to_num(np.asarray(clip.depth[i], np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        d = np.where(d > 0, d, 0).astype(np.float32)
        if depth_format == "png16":
            out[f"f{i:03d}.depth.png"] = _png16(d, scale)
        else:
            buf = io.BytesIO()
            np.save(buf, d)
            out[f"f{i:03d}.depth.npy"] = buf.getvalue()
        if clip.sky is not None and np.asarray(clip.sky[i]).any():
            ok, png = cv2.imencode(".png", np.asarray(clip.sky[i], np.uint8) * 255)
            out[f"f{i:03d}.sky.png"] = png.tobytes()
    return out


class LazyFrames(Sequence[np.ndarray]):
    """N frames of one kind (images, depth maps or sky masks) of a sample, each decoded when it is
    indexed (not cached): training reads the few sampled frames of a long clip, not all of them."""

    def __init__(self, n: int, decode: Callable[[int], np.ndarray]) -> None:
        self._n, self._decode = n, decode

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, i):  # int -> array, slice -> list of arrays
        if isinstance(i, slice):
            return [self._decode(j) for j in range(*i.indices(self._n))]
        j = int(i) + (self._n if int(i) < 0 else 0)
        if not 0 <= j < self._n:
            raise IndexError(f"frame {i} of {self._n}")
        return self._decode(j)


def _npy_shape(data: bytes, what: str) -> tuple[int, ...]:
    """The shape in a ``.npy`` header (the array is not read), refusing object arrays."""
    buf = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(buf)
        read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, _, dtype = read(buf)
    except (ValueError, OSError) as err:
        raise SampleError(f"{what} is not a .npy array ({err})") from None
    if dtype.hasobject:
        raise SampleError(f"{what} holds Python objects (refused)")
    return tuple(shape)


def _header(data: bytes, what: str) -> tuple[int, int] | None:
    """(H, W) from the PNG / JPEG header after :func:`check_encoded` (None for other formats)."""
    try:
        check_encoded(data, what)
    except InputError as err:
        raise SampleError(str(err)) from None
    size = encoded_size(data)
    return None if size is None else (size[1], size[0])


def _imdecode(data: bytes, flags: int) -> np.ndarray | None:
    try:
        return cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    except cv2.error:
        return None


def open_clip(sample: dict[str, bytes]) -> ClipData:
    """A clip whose frames decode on access (:class:`LazyFrames`), with every check that needs no
    pixels done now: ``meta.json`` is a JSON object of this format, the arrays of ``cams.npz``
    (never unpickled) fit ``num_frames`` >= 1, every frame's image and depth members are there,
    PNG / JPEG members are within the pixel limit and not truncated, depth and sky masks have the
    image's size (from the headers) and every K and pose obeys the camera rules (:func:`check_cameras`).

    Indexing ``images`` / ``depth`` / ``sky`` decodes that frame and raises :class:`SampleError` when
    its pixels do not decode to the size of its header.

    Raises:
        SampleError: the first problem, naming the sample (readers skip and count it).
    """
    key = sample.get("__key__")
    try:
        meta = json.loads(sample["meta.json"])
        cams = np.load(io.BytesIO(sample["cams.npz"]), allow_pickle=False)
    except KeyError as err:
        raise SampleError(f"sample {key!r} lacks {err}") from None
    except (ValueError, OSError) as err:  # not JSON, not an npz (e.g. a pickle)
        raise SampleError(f"sample {key!r}: unreadable meta.json / cams.npz ({type(err).__name__}: {err})") from None
    if not isinstance(meta, dict):
        raise SampleError(f"sample {key!r}: meta.json is not a JSON object")
    if meta.get("format") != FORMAT or int(meta.get("version", -1)) > VERSION:
        raise SampleError(
            f"sample {key!r}: format {meta.get('format')} v{meta.get('version')} is not {FORMAT} <= v{VERSION}"
        )
    try:
        n = int(meta["num_frames"])
        frame_ids = list(meta["frame_ids"])
        intrinsics, c2w = cams["intrinsics"], cams["c2w"]
        png16 = meta["depth_format"] == "png16"
        scale = np.float32(meta["depth_scale"]) if png16 else None
    except (KeyError, TypeError, ValueError) as err:
        raise SampleError(f"sample {key!r}: meta.json / cams.npz lack {err}") from None
    if n < 1 or len(frame_ids) != n:
        raise SampleError(f"sample {key!r}: num_frames {n} with {len(frame_ids)} frame ids")
    overlap = cams["overlap"] if "overlap" in cams.files else None
    if overlap is not None and overlap.shape != (n, n):
        raise SampleError(f"sample {key!r}: overlap {overlap.shape} does not fit {n} frames")
    depth_member = "depth.png" if png16 else "depth.npy"
    sizes: list[tuple[int, int]] = []
    for i in range(n):
        where = f"sample {key!r}: frame {i}"
        try:
            jpg, dep = sample[f"f{i:03d}.jpg"], sample[f"f{i:03d}.{depth_member}"]
        except KeyError as err:
            raise SampleError(f"sample {key!r} lacks {err}") from None
        size = _header(jpg, f"sample {key!r} frame {i} image")
        if size is None:  # not PNG / JPEG: the size needs the pixels
            img = _imdecode(jpg, cv2.IMREAD_COLOR)
            if img is None:
                raise SampleError(f"{where} image does not decode")
            size = img.shape[:2]
        if png16:
            d_size = _header(dep, f"sample {key!r} frame {i} depth")
            if d_size is None or dep[24:26] != b"\x10\x00":  # IHDR bit depth 16, colour type 0 (grey)
                raise SampleError(f"{where} depth is not a 16-bit PNG")
        else:
            d_size = _npy_shape(dep, f"{where} depth")
        if tuple(d_size) != tuple(size):
            raise SampleError(f"{where} depth {tuple(d_size)} is not the image's {tuple(size)}")
        member = f"f{i:03d}.sky.png"
        if member in sample and _header(sample[member], f"sample {key!r} frame {i} sky") not in (size, None):
            raise SampleError(f"{where} sky mask does not have the image's size {tuple(size)}")
        sizes.append(tuple(size))
    check_cameras(intrinsics, c2w, sizes, f"sample {key!r}")

    def image(i: int) -> np.ndarray:
        img = _imdecode(sample[f"f{i:03d}.jpg"], cv2.IMREAD_COLOR)
        if img is None or img.shape[:2] != sizes[i]:
            raise SampleError(f"sample {key!r}: frame {i} image does not decode to its header's size {sizes[i]}")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def depth(i: int) -> np.ndarray:
        data = sample[f"f{i:03d}.{depth_member}"]
        if png16:
            raw = _imdecode(data, cv2.IMREAD_UNCHANGED)
            if raw is None or raw.dtype != np.uint16:
                raise SampleError(f"sample {key!r}: frame {i} depth is not a 16-bit PNG")
            d = raw.astype(np.float32) * scale
        else:
            try:
                d = np.load(io.BytesIO(data), allow_pickle=False).astype(np.float32)
            except (ValueError, OSError) as err:
                raise SampleError(f"sample {key!r}: frame {i} depth: {err}") from None
        if d.shape != sizes[i]:
            raise SampleError(f"sample {key!r}: frame {i} depth {d.shape} is not the image's {sizes[i]}")
        return d

    def sky(i: int) -> np.ndarray:
        member = f"f{i:03d}.sky.png"
        if member not in sample:
            return np.zeros(sizes[i], dtype=bool)
        mask = _imdecode(sample[member], cv2.IMREAD_GRAYSCALE)
        if mask is None or mask.shape != sizes[i]:
            raise SampleError(f"sample {key!r}: frame {i} sky mask does not decode to the image's size")
        return mask > 127

    any_sky = any(f"f{i:03d}.sky.png" in sample for i in range(n))
    return ClipData(
        dataset=meta["dataset"],
        scene=meta["scene"],
        clip=meta["clip"],
        images=LazyFrames(n, image),
        depth=LazyFrames(n, depth),
        intrinsics=intrinsics,
        c2w=c2w,
        frame_ids=frame_ids,
        is_metric=bool(meta["is_metric"]),
        is_video=bool(meta["is_video"]),
        sky=LazyFrames(n, sky) if any_sky else None,
        overlap=overlap,
        max_stride=int(meta.get("max_stride", 1)),
        extra=meta.get("extra", {}),
    )


def decode_clip(sample: dict[str, bytes]) -> ClipData:
    """Inverse of :func:`encode_clip`: :func:`open_clip` with every frame decoded now (depth from
    16-bit PNG bit-exactly with OpenCV), so every pixel is checked too.

    Raises:
        SampleError: the first problem, naming the sample (readers skip and count it).
    """
    clip = open_clip(sample)
    return dataclasses.replace(
        clip,
        images=list(clip.images),
        depth=list(clip.depth),
        sky=list(clip.sky) if clip.sky is not None else None,
    )
