"""The gcut3r shard format, version 1 (specified in ``datamodules/FORMAT.md``).

One WebDataset sample = one clip of one scene. Letter legend: N frames, H x W pixels.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch

from gcut3r.errors import ConfigError, InputError
from gcut3r.geometry.validity import MAX_TRANSLATION, first_problem, intrinsics_problems, pose_problems
from gcut3r.io.images import check_encoded, decode_image, encoded_size

FORMAT = "gcut3r-shards"
VERSION = 1
PNG16_MAX = 65535
#: The largest ``meta.json`` (JSON becomes Python objects several times its size): 16 MiB, room
#: for the frame names of ~500,000 frames.
MAX_META_BYTES = 16 << 20
#: The largest depth (units of the clip) a shard holds: the camera-centre limit of the pose rules.
MAX_DEPTH = MAX_TRANSLATION
#: ``depth_scale`` (units per 16-bit PNG step) of a shard: from a nanometre step to MAX_DEPTH / 65535.
DEPTH_SCALE_RANGE = (1e-9, MAX_DEPTH / PNG16_MAX)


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
    """Units per PNG step: for metric clips 1 mm while the depth fits (<= 65.535 m), and for clips
    without any valid depth; otherwise (longer ranges, or SfM units of any size) the clip's maximum
    depth / 65535, at least the smallest step of :data:`DEPTH_SCALE_RANGE`."""
    top = max((float(d[d > 0].max()) if (d > 0).any() else 0.0) for d in depth)
    if top == 0 or (metric and top <= PNG16_MAX * 1e-3):
        return 1e-3
    return max(top / PNG16_MAX, DEPTH_SCALE_RANGE[0])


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
    where = f"{clip.dataset} clip {clip.clip}"
    depth = [np.nan_to_num(np.asarray(d, np.float32), nan=0.0, posinf=0.0, neginf=0.0) for d in clip.depth]
    scale = depth_scale_for(depth, clip.is_metric) if depth_format == "png16" else None
    if scale is not None:
        check_depth_scale(scale, f"{where} (its depths reach {scale * PNG16_MAX:.3g})")
    for i, d in enumerate(depth):
        check_depth_range(d, f"{where}: frame {i}")
    if clip.overlap is not None:
        check_overlap(clip.overlap, n, where)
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
        d = np.where(depth[i] > 0, depth[i], 0).astype(np.float32)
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


def _npy_header(f, what: str) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype from a ``.npy`` header (the array is not read); only numeric arrays of at
    most 8 bytes per element (no objects, strings or void records)."""
    try:
        version = np.lib.format.read_magic(f)
        read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, _, dtype = read(f)
    except (ValueError, OSError, EOFError) as err:
        raise SampleError(f"{what} is not a .npy array ({err})") from None
    if dtype.hasobject:
        raise SampleError(f"{what} holds Python objects (refused)")
    if dtype.kind not in "fiu" or dtype.itemsize > 8:
        raise SampleError(f"{what} has dtype {dtype}, not numbers")
    return tuple(shape), dtype


def _npy_shape(data: bytes, what: str) -> tuple[int, ...]:
    """The shape in a ``.npy`` header (the array is not read), refusing non-numeric arrays."""
    return _npy_header(io.BytesIO(data), what)[0]


def _header(data: bytes, what: str) -> tuple[int, int] | None:
    """(H, W) from the PNG / JPEG header after :func:`check_encoded` (None for other formats)."""
    try:
        check_encoded(data, what)
    except InputError as err:
        raise SampleError(str(err)) from None
    size = encoded_size(data)
    return None if size is None else (size[1], size[0])


def _imdecode(data: bytes, flags: int, what: str) -> np.ndarray | None:
    """Decoded pixels (None when they do not decode); a corrupt JPEG is a :class:`SampleError`."""
    try:
        return decode_image(data, flags, what)
    except InputError as err:
        raise SampleError(str(err)) from None


def check_depth_scale(value: object, where: str) -> float:
    """``value`` as a depth scale: a finite number within :data:`DEPTH_SCALE_RANGE`.

    Raises:
        SampleError: naming ``where`` and the range.
    """
    lo, hi = DEPTH_SCALE_RANGE
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or not math.isfinite(value) or not lo <= value <= hi:
        raise SampleError(
            f"{where}: depth_scale {value!r} is not a number in [{lo:g}, {hi:.4g}] (units per 16-bit depth step)"
        )
    return float(value)


def check_depth_range(depth: np.ndarray, where: str) -> None:
    """Finite depths must be <= :data:`MAX_DEPTH` (NaN, inf and values <= 0 mean "invalid")."""
    finite = depth[np.isfinite(depth)]
    top = float(finite.max()) if finite.size else 0.0
    if top > MAX_DEPTH:
        raise SampleError(f"{where} depth reaches {top:.3g}, beyond the limit of {MAX_DEPTH:.0e} units")


def _meta_fields(meta: object, key: object) -> dict:
    """The fields of ``meta.json``, each checked for its type and range.

    Raises:
        SampleError: the first bad field, by name.
    """
    if not isinstance(meta, dict):
        raise SampleError(f"sample {key!r}: meta.json is not a JSON object")
    version = meta.get("version", -1)
    if meta.get("format") != FORMAT or not _is_int(version) or version > VERSION:
        raise SampleError(f"sample {key!r}: format {meta.get('format')} v{version} is not {FORMAT} <= v{VERSION}")
    where = f"sample {key!r}: meta.json"
    out = {"extra": meta.get("extra", {}), "max_stride": meta.get("max_stride", 1)}
    for name, ok, rule in (
        ("num_frames", lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
        ("dataset", lambda v: isinstance(v, str), "a string"),
        ("scene", lambda v: isinstance(v, str), "a string"),
        ("clip", lambda v: isinstance(v, str), "a string"),
        ("frame_ids", lambda v: isinstance(v, list) and all(isinstance(f, str) for f in v), "a list of strings"),
        ("is_metric", lambda v: isinstance(v, bool), "true or false"),
        ("is_video", lambda v: isinstance(v, bool), "true or false"),
        ("depth_format", lambda v: v in ("png16", "npy"), "'png16' or 'npy'"),
        ("max_stride", lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
        ("extra", lambda v: isinstance(v, dict), "a JSON object"),
    ):
        if name not in meta and name not in out:
            raise SampleError(f"{where} lacks {name!r}")
        value = meta.get(name, out.get(name))
        if not ok(value):
            raise SampleError(f"{where} field {name} is {value!r}, not {rule}")
        out[name] = value
    if len(out["frame_ids"]) != out["num_frames"]:
        raise SampleError(f"{where}: num_frames {out['num_frames']} with {len(out['frame_ids'])} frame ids")
    if out["depth_format"] == "png16":
        out["depth_scale"] = check_depth_scale(meta.get("depth_scale"), where)
    return out


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _read_cams(data: bytes, n: int, key: object) -> dict[str, np.ndarray]:
    """``cams.npz``'s arrays (never unpickled): intrinsics (n, 3, 3), c2w (n, 4, 4) and an optional
    overlap (n, n) of finite scores >= 0. Every member's ``.npy`` header is checked before
    its array is read, so a small file cannot inflate past this layout.

    Raises:
        SampleError: naming the member and what is wrong.
    """
    shapes = {"intrinsics": (n, 3, 3), "c2w": (n, 4, 4), "overlap": (n, n)}
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            names = set(z.namelist())
            out = {}
            for name, shape in shapes.items():
                member = f"{name}.npy"
                if member not in names:
                    if name == "overlap":
                        continue
                    raise SampleError(f"sample {key!r}: cams.npz lacks {name!r}")
                what = f"sample {key!r}: cams.npz member {member}"
                with z.open(member) as f:
                    found, _ = _npy_header(f, what)
                if found != shape:
                    raise SampleError(f"{what} has shape {found}, not {shape} ({n} frames)")
                with z.open(member) as f:
                    out[name] = np.lib.format.read_array(f, allow_pickle=False)
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as err:
        raise SampleError(f"sample {key!r}: unreadable cams.npz ({type(err).__name__}: {err})") from None
    if "overlap" in out:
        check_overlap(out["overlap"], n, f"sample {key!r}: cams.npz")
    return out


def check_overlap(overlap: np.ndarray, n: int, where: str) -> None:
    """Co-visibility scores: an (n, n) array of finite numbers >= 0 (the view sampler's walk
    weights, normalised per row there; no upper bound, as a dataset's scores need not be fractions).

    Raises:
        SampleError: naming ``where``.
    """
    overlap = np.asarray(overlap)
    if overlap.shape != (n, n) or overlap.dtype.kind not in "fiu":
        raise SampleError(f"{where} overlap {overlap.shape} {overlap.dtype} is not ({n}, {n}) numbers")
    if not (np.isfinite(overlap).all() and (overlap >= 0).all()):
        raise SampleError(f"{where} overlap has values that are not finite scores >= 0")


def _frame_sizes(sample: dict[str, bytes], key: object, n: int, png16: bool) -> list[tuple[int, int]]:
    """Every frame's (H, W) from its image header, with its depth (and sky) members checked
    against it; no pixels are decoded (but for images that are neither PNG nor JPEG)."""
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
            img = _imdecode(jpg, cv2.IMREAD_COLOR, f"{where} image")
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
    return sizes


def open_clip(sample: dict[str, bytes]) -> ClipData:
    """A clip whose frames decode on access (:class:`LazyFrames`), with every check that needs no
    pixels done now: ``meta.json`` is a JSON object of this format whose every field has its type
    and range (:func:`_meta_fields`: names are strings, ``frame_ids`` a list of ``num_frames`` >= 1
    strings, flags booleans, ``depth_scale`` within :data:`DEPTH_SCALE_RANGE`, ``max_stride`` an
    integer >= 1), the arrays of ``cams.npz`` (never unpickled, headers checked before reading) fit
    ``num_frames`` and the overlap scores are finite and >= 0, every frame's image and depth
    members are there, PNG / JPEG members are within the pixel limit and not truncated, depth and
    sky masks have the image's size (from the headers) and every K and pose obeys the camera rules
    (:func:`check_cameras`). Nothing of a sample reaches the view sampler unchecked.

    Indexing ``images`` / ``depth`` / ``sky`` decodes that frame and raises :class:`SampleError` when
    its pixels do not decode to the size of its header, a JPEG is corrupt (libjpeg's warnings) or
    a depth exceeds :data:`MAX_DEPTH`.

    Raises:
        SampleError: the first problem, naming the sample (readers skip and count it).
    """
    key = sample.get("__key__")
    try:
        if len(sample["meta.json"]) > MAX_META_BYTES:
            raise SampleError(f"sample {key!r}: meta.json has more than {MAX_META_BYTES:,} bytes")
        meta = json.loads(sample["meta.json"])
        cams_bytes = sample["cams.npz"]
    except KeyError as err:
        raise SampleError(f"sample {key!r} lacks {err}") from None
    except (ValueError, TypeError) as err:  # not JSON (e.g. a pickle)
        raise SampleError(f"sample {key!r}: unreadable meta.json ({type(err).__name__}: {err})") from None
    m = _meta_fields(meta, key)
    n, png16 = m["num_frames"], m["depth_format"] == "png16"
    sizes = _frame_sizes(sample, key, n, png16)
    cams = _read_cams(cams_bytes, n, key)
    check_cameras(cams["intrinsics"], cams["c2w"], sizes, f"sample {key!r}")
    any_sky = any(f"f{i:03d}.sky.png" in sample for i in range(n))
    frames = _LazyDecoders(sample, key, sizes, np.float32(m["depth_scale"]) if png16 else None)
    return ClipData(
        dataset=m["dataset"],
        scene=m["scene"],
        clip=m["clip"],
        images=LazyFrames(n, frames.image),
        depth=LazyFrames(n, frames.depth),
        intrinsics=cams["intrinsics"],
        c2w=cams["c2w"],
        frame_ids=list(m["frame_ids"]),
        is_metric=m["is_metric"],
        is_video=m["is_video"],
        sky=LazyFrames(n, frames.sky) if any_sky else None,
        overlap=cams.get("overlap"),
        max_stride=m["max_stride"],
        extra=m["extra"],
    )


class _LazyDecoders:
    """The per-frame decoders of one opened sample (each checks the pixels against the header)."""

    def __init__(self, sample: dict[str, bytes], key: object, sizes: list[tuple[int, int]], scale) -> None:
        self.sample, self.key, self.sizes, self.scale = sample, key, sizes, scale

    def image(self, i: int) -> np.ndarray:
        where = f"sample {self.key!r}: frame {i} image"
        img = _imdecode(self.sample[f"f{i:03d}.jpg"], cv2.IMREAD_COLOR, where)
        if img is None or img.shape[:2] != self.sizes[i]:
            raise SampleError(f"{where} does not decode to its header's size {self.sizes[i]}")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def depth(self, i: int) -> np.ndarray:
        where = f"sample {self.key!r}: frame {i}"
        if self.scale is not None:
            raw = _imdecode(self.sample[f"f{i:03d}.depth.png"], cv2.IMREAD_UNCHANGED, f"{where} depth")
            if raw is None or raw.dtype != np.uint16:
                raise SampleError(f"{where} depth is not a 16-bit PNG")
            d = raw.astype(np.float32) * self.scale
        else:
            try:
                d = np.load(io.BytesIO(self.sample[f"f{i:03d}.depth.npy"]), allow_pickle=False).astype(np.float32)
            except (ValueError, OSError) as err:
                raise SampleError(f"{where} depth: {err}") from None
            check_depth_range(d, where)
        if d.shape != self.sizes[i]:
            raise SampleError(f"{where} depth {d.shape} is not the image's {self.sizes[i]}")
        return d

    def sky(self, i: int) -> np.ndarray:
        member = f"f{i:03d}.sky.png"
        if member not in self.sample:
            return np.zeros(self.sizes[i], dtype=bool)
        where = f"sample {self.key!r}: frame {i} sky mask"
        mask = _imdecode(self.sample[member], cv2.IMREAD_GRAYSCALE, where)
        if mask is None or mask.shape != self.sizes[i]:
            raise SampleError(f"{where} does not decode to the image's size")
        return mask > 127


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
