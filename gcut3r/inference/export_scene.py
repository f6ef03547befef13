"""``gcut3r export-scene OUT_DIR --to DIR``: a finished reconstruction as a COLMAP model (binary
and/or text) and a nerfstudio ``transforms.json``, with the frames it used at the input
resolution — what Gaussian-splatting and NeRF trainers read (:mod:`gcut3r.inference.scene_formats`
has the layout and the conventions). ``gcut3r reconstruct --scene-format ...`` runs it into
``OUT_DIR/scene/`` at the end.

``OUT_DIR`` may come from someone else: it is read through :class:`~gcut3r.io.scene_folder.SceneFolder`
(frame files are plain image file names, numbers checked) and everything is checked before
anything is written; ``--to`` is never the reconstruction or a folder holding it, and the capture
(``--images`` or the one ``cameras.json`` records) never lies inside the reconstruction or holds it.
"""

from __future__ import annotations

import argparse
import shutil
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from gcut3r.errors import InputError
from gcut3r.inference import scene_formats
from gcut3r.inference.scene_formats import FORMATS, SceneCamera
from gcut3r.io.frames import FrameSource
from gcut3r.io.names import path_inside, short_repr
from gcut3r.io.outputs import check_output_dir
from gcut3r.io.scene_folder import CAMERAS, CaptureFrame, SceneFolder


def parse_formats(text: str) -> tuple[str, ...]:
    """``"colmap-bin,nerfstudio"`` -> the formats, checked."""
    formats = tuple(f.strip() for f in text.split(",") if f.strip())
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise InputError(f"scene formats {bad or text!r} unknown; choose from {', '.join(FORMATS)} (comma-separated)")
    return formats


def _cameras(frames: list[CaptureFrame]) -> list[SceneCamera]:
    return [SceneCamera(f.file, f.width, f.height, f.K, f.c2w) for f in frames]


def _stride(folder: SceneFolder) -> int:
    value = folder.meta.get("stride", 1)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(
            f"{folder.path / CAMERAS} stride = {short_repr(value)} is not an integer >= 1; re-run gcut3r reconstruct"
        )
    return value


def _capture(folder: SceneFolder, images_from: str | Path | None) -> Path:
    """The capture the frames are read from: ``images_from`` or the ``input`` ``cameras.json``
    records, which must exist and be apart from the reconstruction (``reconstruct`` never writes
    into its input, so a folder whose capture lies inside it, or holds it, is not one it wrote)."""
    cameras = folder.path / CAMERAS
    recorded = folder.meta.get("input", "") if images_from is None else str(images_from)
    how = f"recorded in {cameras}" if images_from is None else "--images"
    if not isinstance(recorded, str):
        raise InputError(f"{cameras} input = {short_repr(recorded)} is not a path; pass --images with the capture")
    source = Path(recorded)
    if not recorded or not source.exists():
        raise InputError(
            f"the capture {recorded or '(not recorded)'} of {folder.path} is not there; pass --images with its "
            "folder of images or video"
        )
    recon, src = folder.path.resolve(), source.resolve()
    if src == recon or recon in src.parents or src in recon.parents:
        raise InputError(
            f"the capture {source} ({how}) is, holds or lies inside the reconstruction {folder.path}; pass --images "
            "with the capture (its own folder of images or video)"
        )
    return source


def _check_to(to: Path, folder: SceneFolder) -> None:
    """``--to`` may not be the reconstruction or a folder holding it (its ``images/`` would be
    written over); a new folder inside it (``OUT/scene``, as ``reconstruct --scene-format``) is fine."""
    target, recon = to.resolve(), folder.path.resolve()
    if target == recon or target in recon.parents:
        raise InputError(
            f"--to {to} is or holds the reconstruction {folder.path} being exported (its files would be written "
            f"over); choose a folder outside it, or {folder.path / 'scene'}"
        )


def _cloud(ply: Path) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) float64 points and (N, 3) uint8 colours of the reconstruction's ``points.ply``."""
    import trimesh

    try:
        cloud = trimesh.load(ply)
        points = np.asarray(getattr(cloud, "vertices", np.zeros((0, 3))), np.float64).reshape(-1, 3)
        colors = getattr(getattr(cloud, "visual", None), "vertex_colors", None)
        colors = np.asarray(colors, np.uint8)[:, :3] if colors is not None and len(points) else np.zeros((0, 3))
    except (ValueError, KeyError, IndexError, TypeError, OSError) as e:
        raise InputError(f"cannot read the point cloud {ply} ({e}); re-run gcut3r reconstruct") from e
    return points, colors.astype(np.uint8).reshape(-1, 3)


def _write_images(frames: list[CaptureFrame], images: Path, source_path: Path, stride: int) -> None:
    """The frames at the input resolution into ``images``: image files copied byte for byte,
    video frames decoded again (same stride) and written in the format their name says. Every
    name is a plain file name (checked by :class:`SceneFolder`); every target is checked to lie
    inside ``images`` (no link out of it) before the first one is written."""
    targets = {f.file: path_inside(images, f.file) for f in frames}
    if source_path.is_dir():
        # plain names: inside the capture folder (whose own links are followed, as reconstruct does)
        missing = [source_path / f.file for f in frames if not (source_path / f.file).is_file()]
        if missing:
            raise InputError(f"{missing[0]} (a frame of the reconstruction) is missing; pass --images with the capture")
        images.mkdir(parents=True, exist_ok=True)
        for f in frames:
            shutil.copyfile(source_path / f.file, targets[f.file])
        return
    wanted = {f.index: f.file for f in frames}
    images.mkdir(parents=True, exist_ok=True)
    source = FrameSource(source_path, stride=stride)
    for info, rgb in source:
        if info.index in wanted:
            cv2.imwrite(str(targets[wanted.pop(info.index)]), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if not wanted:
            break
    if wanted:
        raise InputError(
            f"{source_path} has no frames {sorted(wanted)[:5]} of the reconstruction; is it the same video?"
        )


def export_scene(
    out_dir: str | Path,
    to: str | Path,
    formats: Sequence[str] = FORMATS,
    images_from: str | Path | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Write ``formats`` of the reconstruction in ``out_dir`` into ``to``; returns what was written.
    ``out_dir`` is read as untrusted input (:class:`~gcut3r.io.scene_folder.SceneFolder`):
    everything is checked before anything is written.

    Args:
        out_dir: A ``gcut3r reconstruct`` output folder (``cameras.json``, ``points.ply``).
        to: The export folder (new or empty unless ``overwrite``; never overlapping the capture,
            never the reconstruction or a folder holding it).
        formats: Any of ``colmap-bin``, ``colmap-txt``, ``nerfstudio``.
        images_from: The capture (folder or video); default: the input ``cameras.json`` records.
    """
    out_dir, to = Path(out_dir), Path(to)
    folder = SceneFolder(out_dir)
    frames = folder.capture_frames()
    stride = _stride(folder)
    _check_to(to, folder)
    source = _capture(folder, images_from)
    check_output_dir(to, [source], overwrite, option="--to")
    cams = _cameras(frames)
    scene_formats.check_names(cams)
    ply = path_inside(out_dir, "points.ply")
    points, colors = _cloud(ply) if ply.is_file() else (np.zeros((0, 3)), np.zeros((0, 3), np.uint8))
    _write_images(frames, to / "images", source, stride)
    written = [to / "images"]
    sparse = to / "sparse" / "0"
    if "colmap-bin" in formats:
        scene_formats.write_colmap_binary(sparse, cams, points, colors)
        written += [sparse / n for n in ("cameras.bin", "images.bin", "points3D.bin")]
    if "colmap-txt" in formats:
        scene_formats.write_colmap_text(sparse, cams, points, colors)
        written += [sparse / n for n in ("cameras.txt", "images.txt", "points3D.txt")]
    if "nerfstudio" in formats:
        has_cloud = ply.is_file()
        if has_cloud:
            shutil.copyfile(ply, to / "sparse_pc.ply")
            written.append(to / "sparse_pc.ply")
        scene_formats.write_nerfstudio(to, cams, "sparse_pc.ply" if has_cloud else None)
        written.append(to / "transforms.json")
    return written


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export-scene",
        help="a reconstruction as COLMAP (binary/text) and nerfstudio inputs for 3DGS / NeRF training",
        description=__doc__,
    )
    p.add_argument("out_dir", help="the --out folder of gcut3r reconstruct")
    p.add_argument("--to", required=True, help="export folder (new or empty)")
    p.add_argument("--formats", default=",".join(FORMATS), help=f"comma-separated: {', '.join(FORMATS)} (default: all)")
    p.add_argument("--images", default=None, help="the capture (default: the input recorded in cameras.json)")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty --to")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    formats = parse_formats(args.formats)
    written = export_scene(args.out_dir, args.to, formats, args.images, args.overwrite)
    print(f"wrote {args.to}: {', '.join(formats)} ({len(written)} files and folders)")
    return 0
