"""A reconstruction folder: the per-frame files that ``gcut3r reconstruct`` and ``gcut3r demo``
write and ``gcut3r view`` reads.

Letter legend: F frames, H x W pixels at the model resolution. Frames: world = the folder's
output frame (``cameras.json`` ``world_frame``: the first camera's, or the world of a pose-giving
prior); c2w = camera-to-world (4, 4), OpenCV axes (x right, y down, z forward); metres.

Layout (besides the exports of :mod:`gcut3r.inference.exports`)::

    cameras.json             per frame: name, K (model pixels), c2w, c2w_prior (or null)
    images/<name>.jpg        the model-input RGB (H, W, 3)
    pointmaps/<name>.npz     cross (H, W, 3) float16: the model's points of this frame in its own
                             camera (world = c2w . cross); cross_conf (H, W) float32 (>= 1);
                             self (H, W, 3) float16: the self-view points (camera frame)
    confidence/<name>.npy    (H, W) float32 confidence of ``self``

Points are stored in each frame's camera so that float16 loses nothing of a far-away world
origin (relative precision 1e-3 of the distance to the camera); a frame with a camera-frame
coordinate beyond float16's range (6.5e4, e.g. depth in millimetres) is stored in float32.
Confidences stay float32, so thresholds cut exactly where the exports do. A folder of several
scenes (the demo's no priors / all priors / ground truth) holds ``scenes/<label>/`` folders and
``scenes/index.json`` with their order.

A folder may come from someone else, so it is read as untrusted input: every frame name, frame
file and scene label is a plain file name (:func:`gcut3r.io.names.check_file_name`), every path built from one
stays inside its folder (:func:`gcut3r.io.names.path_inside`, links that lead out are refused), and the numbers
of ``cameras.json`` have their shapes and are finite. Every verb that reads such folders
(``view``, ``export-scene``) reads them through :class:`SceneFolder` and :func:`find_scenes`.
"""

from __future__ import annotations

import json
import re
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import cv2
import numpy as np

from gcut3r.errors import InputError
from gcut3r.geometry.rigid import apply_rigid_np
from gcut3r.io.frames import IMAGE_SUFFIXES
from gcut3r.io.images import MAX_IMAGE_PIXELS, read_rgb
from gcut3r.io.names import FIX as _FIX
from gcut3r.io.names import check_file_name, path_inside, short_repr

CAMERAS = "cameras.json"
IMAGES = "images"
POINTMAPS = "pointmaps"
CONFIDENCE = "confidence"
SCENES = "scenes"
INDEX = "index.json"
#: Confidence written for ground-truth pixels, which have none (they pass any threshold).
GT_CONFIDENCE = 1e4
#: Camera-frame coordinates up to this are stored as float16 (its largest value is 65504).
_F16_LIMIT = 6.0e4

PointSource = Literal["cross", "depth"]
#: The point sources of a folder, for option choices and checks.
POINT_SOURCES: tuple[str, ...] = get_args(PointSource)
#: What a scene label (a folder of ``scenes/``) and the shown ``world_frame`` text may hold: the
#: viewer shows them as they are.
SCENE_LABEL = re.compile(r"[A-Za-z0-9_.+-]+")
_PLAIN_TEXT = re.compile(r"[\w .+-]{0,100}")
#: Largest ``cameras.json`` / ``scenes/index.json`` read (about 100 000 frames' worth).
MAX_JSON_BYTES = 256 * 2**20


def check_scene_label(value: object, where: str, fix: str) -> str:
    """``value`` when it is a scene label: a plain file name of letters, digits and ``_ . + -``
    (what ``gcut3r demo`` and ``gcut3r eval --save-scenes`` write); else an InputError."""
    label = check_file_name(value, where, fix)
    if not SCENE_LABEL.fullmatch(label):
        raise InputError(f"{where} = {short_repr(value)} is not a scene label (letters, digits, _ . + -); {fix}")
    return label


def write_frame_maps(
    out: Path,
    name: str,
    image: np.ndarray,
    c2w: np.ndarray,
    cross_world: np.ndarray,
    cross_conf: np.ndarray,
    points_self: np.ndarray,
) -> None:
    """Write one frame's image and point maps into ``out`` (``images/``, ``pointmaps/``).

    Args:
        image: (H, W, 3) uint8 RGB at the model resolution.
        c2w: (4, 4) camera-to-world of the frame.
        cross_world: (H, W, 3) the model's cross-view points in the world (NaN = none).
        cross_conf: (H, W) their confidence (>= 1).
        points_self: (H, W, 3) self-view points in the frame's camera.
    """
    check_file_name(name, "frame name", "name frames with plain file names")
    (out / IMAGES).mkdir(parents=True, exist_ok=True)
    (out / POINTMAPS).mkdir(parents=True, exist_ok=True)
    cv2.imwrite(
        str(out / IMAGES / f"{name}.jpg"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 92]
    )
    cam = apply_rigid_np(np.linalg.inv(np.asarray(c2w, np.float64)), np.asarray(cross_world, np.float64))
    own = np.asarray(points_self, np.float64)
    big = max(float(np.nanmax(np.abs(a), initial=0.0)) for a in (cam, own))
    dtype = np.float16 if big <= _F16_LIMIT else np.float32
    np.savez(
        out / POINTMAPS / f"{name}.npz",
        cross=cam.astype(dtype),
        cross_conf=np.asarray(cross_conf, np.float32),
        self=own.astype(dtype),
    )


@dataclass
class FramePoints:
    """One frame's points, optionally subsampled by a pixel step (every ``step``-th row and column).

    Attributes:
        xyz: (h, w, 3) float32 world points (NaN = none).
        rgb: (h, w, 3) uint8 colours.
        conf: (h, w) float32 confidence (>= 1).
    """

    xyz: np.ndarray
    rgb: np.ndarray
    conf: np.ndarray


@dataclass
class CaptureFrame:
    """One frame as the capture holds it (what ``export-scene`` writes): ``index`` its position
    in the input (before stride), ``file`` its file name, (width, height) the input size, K (3, 3)
    in input pixels, c2w (4, 4)."""

    index: int
    file: str
    width: int
    height: int
    K: np.ndarray
    c2w: np.ndarray


def _array(frame: dict, field: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    """A finite float64 array of ``shape`` from ``frame[field]``, or an InputError."""
    value = frame.get(field)
    try:
        arr = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != shape or not np.isfinite(arr).all():
        raise InputError(
            f"{where}.{field} = {short_repr(value)} is not a finite {'x'.join(map(str, shape))} array; {_FIX}"
        )
    return arr


def _count(frame: dict, field: str, where: str, low: int = 1) -> int:
    value = frame.get(field)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise InputError(f"{where}.{field} = {short_repr(value)} is not an integer >= {low}; {_FIX}")
    return value


def _size(frame: dict, fields: tuple[str, str], where: str) -> tuple[int, int]:
    w, h = (_count(frame, f, where) for f in fields)
    if w * h > MAX_IMAGE_PIXELS:
        raise InputError(f"{where}: {w} x {h} pixels is more than {MAX_IMAGE_PIXELS:,}; {_FIX}")
    return w, h


def _read_json(path: Path, fix: str, not_json: str) -> Any:
    """The JSON document of ``path``, refused (one line) above ``MAX_JSON_BYTES`` or when it does not
    parse; ``not_json`` is the message after the path, ``{}`` the parser's reason."""
    if path.stat().st_size > MAX_JSON_BYTES:
        raise InputError(f"{path} is larger than {MAX_JSON_BYTES >> 20} MiB; {fix}")
    try:
        return json.loads(path.read_text())
    except ValueError as e:
        raise InputError(f"{path} {not_json.replace('{}', str(e))}") from e


def _read_cameras(path: Path) -> dict:
    """The JSON object of ``path/cameras.json`` with a non-empty list of frame objects."""
    cameras = path_inside(path, CAMERAS)
    if not cameras.is_file():
        raise InputError(f"{path} has no {CAMERAS}; give a folder written by gcut3r reconstruct or gcut3r demo")
    meta = _read_json(cameras, _FIX, "is not a cameras.json of gcut3r ({}); re-run the verb that wrote it")
    frames = meta.get("frames") if isinstance(meta, dict) else None
    if not isinstance(frames, list) or not all(isinstance(f, dict) for f in frames):
        raise InputError(
            f"{cameras} is not a cameras.json of gcut3r (no list of frame objects 'frames'); re-run the verb that wrote it"
        )
    if not frames:
        raise InputError(f"{cameras} lists no frames")
    return meta


def _npy_shape(fp) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) from the header of an open ``.npy`` stream (nothing else is read)."""
    version = np.lib.format.read_magic(fp)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    shape, _, dtype = read(fp)
    return shape, dtype


def _read_map(path: Path, key: str | None, shape: tuple[int, ...]) -> np.ndarray:
    """The float array ``key`` of an ``.npz`` (None: the array of an ``.npy``), refused unless its
    header says ``shape``: the header is read before anything is decompressed."""
    try:
        if key is None:
            with open(path, "rb") as fp:
                found, dtype = _npy_shape(fp)
        else:
            with zipfile.ZipFile(path) as z, z.open(f"{key}.npy") as fp:
                found, dtype = _npy_shape(fp)
        if found != shape or dtype.kind != "f":
            raise ValueError(f"{key or 'the array'} is {dtype} {found}, cameras.json says float {shape}")
        if key is None:
            return np.load(path, allow_pickle=False)
        with np.load(path, allow_pickle=False) as z:
            return z[key]
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise InputError(f"cannot read {path}: {e}; {_FIX}") from e


def _check_view_meta(meta: dict, where: Path) -> None:
    """The viewer's defaults a folder records: ``points_from`` one of :data:`POINT_SOURCES`,
    ``conf_threshold`` a finite number."""
    source, threshold = meta.get("points_from", POINT_SOURCES[0]), meta.get("conf_threshold", 1.0)
    if not isinstance(source, str) or source not in POINT_SOURCES:
        raise InputError(f"{where} points_from = {short_repr(source)} is not one of {POINT_SOURCES}; {_FIX}")
    if isinstance(threshold, bool) or not isinstance(threshold, int | float) or not np.isfinite(threshold):
        raise InputError(f"{where} conf_threshold = {short_repr(threshold)} is not a finite number; {_FIX}")
    world = meta.get("world_frame", "")
    if not isinstance(world, str) or not _PLAIN_TEXT.fullmatch(world):
        raise InputError(f"{where} world_frame = {short_repr(world)} is not a short plain text (shown as is); {_FIX}")


class SceneFolder:
    """A reconstruction folder (see the module docstring), read lazily frame by frame. Its
    ``cameras.json`` is checked here (names, numbers), every file it names when it is read.

    Args:
        path: The folder holding ``cameras.json``.
        label: A name for it (default: the folder's name).
    """

    def __init__(self, path: str | Path, label: str | None = None) -> None:
        self.path = Path(path)
        self.label = label or self.path.name
        self.meta = _read_cameras(self.path)
        self.frames: list[dict] = list(self.meta["frames"])
        where = self.path / CAMERAS
        _check_view_meta(self.meta, where)
        c2w, K, sizes, prior = [], [], [], []
        for i, f in enumerate(self.frames):
            at = f"{where} frames[{i}]"
            check_file_name(f.get("name"), f"{at}.name")
            if "file" in f:
                check_file_name(f["file"], f"{at}.file")
            c2w.append(_array(f, "c2w", (4, 4), at))
            K.append(_array(f, "K", (3, 3), at))
            sizes.append(_size(f, ("width", "height"), at))
            prior.append(None if f.get("c2w_prior") is None else _array(f, "c2w_prior", (4, 4), at))
        self._c2w, self._K, self._sizes = np.stack(c2w), np.stack(K), np.array(sizes, np.int64)
        nan = np.full((4, 4), np.nan)
        self._prior = None if all(p is None for p in prior) else np.stack([nan if p is None else p for p in prior])

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def names(self) -> list[str]:
        return [f["name"] for f in self.frames]

    def c2w(self) -> np.ndarray:
        """(F, 4, 4) camera-to-world poses."""
        return self._c2w.copy()

    def K(self) -> np.ndarray:
        """(F, 3, 3) intrinsics in model-input pixels."""
        return self._K.copy()

    def sizes(self) -> np.ndarray:
        """(F, 2) model-input (width, height) per frame."""
        return self._sizes.copy()

    def prior_c2w(self) -> np.ndarray | None:
        """(F, 4, 4) camera-to-world poses a prior gave (NaN where a frame had none), or None when
        no frame had one."""
        return None if self._prior is None else self._prior.copy()

    def _hw(self, i: int) -> tuple[int, int]:
        w, h = self._sizes[i]
        return int(h), int(w)

    def image(self, i: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of frame i (model resolution)."""
        path = path_inside(self.path, IMAGES, f"{self.frames[i]['name']}.jpg")
        img = read_rgb(path)
        if img.shape[:2] != self._hw(i):
            raise InputError(f"{path} is {img.shape[1]} x {img.shape[0]}, {CAMERAS} says {self._sizes[i]}; {_FIX}")
        return img

    def points(self, i: int, source: PointSource = "cross", step: int = 1) -> FramePoints:
        """Frame i's world points from the cross-view head (``"cross"``) or the self-view points
        moved by the frame's pose (``"depth"``), every ``step``-th pixel."""
        name, hw = self.frames[i]["name"], self._hw(i)
        path = path_inside(self.path, POINTMAPS, f"{name}.npz")
        if not path.is_file():
            raise InputError(f"{path} is missing; re-run gcut3r reconstruct (it writes {POINTMAPS}/ per frame)")
        if source == "cross":
            cam = _read_map(path, "cross", (*hw, 3))[::step, ::step].astype(np.float64)
            conf = _read_map(path, "cross_conf", hw)[::step, ::step].astype(np.float32)
        else:
            cam = _read_map(path, "self", (*hw, 3))[::step, ::step].astype(np.float64)
            conf_path = path_inside(self.path, CONFIDENCE, f"{name}.npy")
            if not conf_path.is_file():
                raise InputError(f"{conf_path} is missing; re-run the verb that wrote {self.path}")
            conf = _read_map(conf_path, None, hw)[::step, ::step].astype(np.float32)
        xyz = apply_rigid_np(self._c2w[i], cam).astype(np.float32)
        return FramePoints(xyz=xyz, rgb=self.image(i)[::step, ::step], conf=conf)

    def capture_frames(self) -> list[CaptureFrame]:
        """The frames as the capture holds them (``index``, ``file``, ``input_width``,
        ``input_height``, ``K_input`` of ``cameras.json``), checked: what ``export-scene`` writes."""
        out = []
        for i, f in enumerate(self.frames):
            at = f"{self.path / CAMERAS} frames[{i}]"
            file = check_file_name(f.get("file"), f"{at}.file")
            if Path(file).suffix.lower() not in IMAGE_SUFFIXES:
                raise InputError(
                    f"{at}.file = {short_repr(file)} is not an image ({', '.join(IMAGE_SUFFIXES)}); {_FIX}"
                )
            w, h = _size(f, ("input_width", "input_height"), at)
            K = _array(f, "K_input", (3, 3), at)
            out.append(CaptureFrame(_count(f, "index", at, low=0), file, w, h, K, self._c2w[i].copy()))
        return out


_INDEX_FIX = "remove it (the scenes are then shown by name) or re-run the verb that wrote it"


def read_scene_index(scenes_dir: Path) -> list[str] | None:
    """The scene labels ``scenes_dir/index.json`` lists, in order, each a plain folder name (None
    when there is no index)."""
    index = path_inside(scenes_dir, INDEX)
    if not index.is_file():
        return None
    doc = _read_json(index, _INDEX_FIX, "is not JSON ({}); " + _INDEX_FIX)
    labels = doc.get("scenes") if isinstance(doc, dict) else None
    if not isinstance(labels, list):
        raise InputError(f"{index} scenes = {short_repr(labels)} is not a list of scene folder names; {_INDEX_FIX}")
    return [check_scene_label(s, f"{index} scenes[{i}]", _INDEX_FIX) for i, s in enumerate(labels)]


def write_scene_index(out: Path, labels: Sequence[str], title: str = "") -> None:
    """``scenes/index.json``: the order (and a title) of the scenes of a multi-scene folder."""
    fix = "name scenes with letters, digits, _ . + -"
    labels = [check_scene_label(s, f"scene label {i}", fix) for i, s in enumerate(labels)]
    (out / SCENES).mkdir(parents=True, exist_ok=True)
    (out / SCENES / INDEX).write_text(json.dumps({"title": title, "scenes": labels}, indent=1))


def clear_scenes(out: Path) -> None:
    """Remove the scenes ``scenes/index.json`` of ``out`` lists, and the index (other files in
    ``scenes/`` are left; a listed scene that is a link loses the link, never its target)."""
    import shutil

    scenes_dir = path_inside(out, SCENES)
    labels = read_scene_index(scenes_dir)
    if labels is None:
        return
    for label in labels:
        folder = scenes_dir / label  # a plain name: a child of scenes/
        if folder.is_symlink():
            folder.unlink()
        elif folder.is_dir() and (folder / CAMERAS).is_file():
            shutil.rmtree(folder)
    (scenes_dir / INDEX).unlink()


def find_scenes(path: str | Path) -> Mapping[str, SceneFolder]:
    """The scenes of an output folder: {label: folder}, in display order.

    ``path`` is a reconstruction folder (``cameras.json``), or a folder with ``scenes/<label>/``
    reconstruction folders: those ``scenes/index.json`` lists, in its order, when it exists (other
    folders are not this run's), else all of them by name. Scene folders that are links leading
    out of ``path`` are refused.
    """
    root = Path(path)
    if not root.is_dir():
        raise InputError(f"{root} is not a folder; give the --out folder of gcut3r reconstruct or gcut3r demo")
    if (root / CAMERAS).is_file():
        return {root.resolve().name: SceneFolder(root, root.resolve().name)}
    scenes_dir = path_inside(root, SCENES)
    found = sorted(p.parent.name for p in scenes_dir.glob(f"*/{CAMERAS}")) if scenes_dir.is_dir() else []
    if not found:
        raise InputError(
            f"{root} has neither {CAMERAS} nor {SCENES}/*/{CAMERAS}; give the --out folder of gcut3r reconstruct "
            "or gcut3r demo"
        )
    listed = read_scene_index(scenes_dir)
    labels = found if listed is None else [s for s in listed if s in found]
    if not labels:
        raise InputError(f"{scenes_dir / INDEX} lists none of the scenes {found}; {_INDEX_FIX}")
    for i, label in enumerate(labels):
        check_scene_label(label, f"{scenes_dir} folder {i}", "rename it (letters, digits, _ . + -)")
    return {label: SceneFolder(path_inside(scenes_dir, label), label) for label in labels}
