"""Streaming reconstruction of a capture with whatever priors it has.

Frames go through :meth:`CUT3R.step` one at a time; nothing per frame stays in memory (depth,
confidence and the confidence-filtered points go to disk as they come), so memory is flat in the
sequence length. At the end the point cloud, cameras, trajectory, COLMAP model and a preview are
written from the files on disk.

Frames of the outputs: if a prior of the first frame fixes a world frame (its modality's
``world_from_first``, e.g. a camera pose), everything is in that world (c2w_world = P_0 c2w_pred);
otherwise in the first camera's frame (OpenCV axes). Units are the model's (metric for CUT3R /
G-CUT3R up to its accuracy; the given poses' units with a pose prior). Camera intrinsics come from
a prior that gives them (``intrinsics_of``), else they are estimated from the predicted points.
Per frame, ``images/`` and ``pointmaps/`` (:mod:`gcut3r.io.scene_folder`) keep what ``gcut3r view``
shows; a pose a prior gave (``pose_of``) is kept beside the prediction (``cameras.json``
``c2w_prior``, ``prior_trajectory.txt``).
"""

from __future__ import annotations

import json
import sys
import time
import warnings
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from gcut3r.backbone.model import CUT3R
from gcut3r.backbone.pose_encoding import pose_encoding_to_c2w
from gcut3r.errors import InputError
from gcut3r.geometry.image_transform import plan_transform
from gcut3r.guidance.modality import PriorTrack
from gcut3r.inference.exports import (
    CameraRecord,
    camera_dict,
    write_cameras_json,
    write_colmap_text,
    write_depth_png,
    write_point_cloud,
)
from gcut3r.inference.filters import CloudFilter, cloud_selection, pixel_mask
from gcut3r.inference.heap import release_free_heap
from gcut3r.inference.preview import save_preview
from gcut3r.inference.prior_files import check_track, priors_for_frame
from gcut3r.inference.segments import chain_segment, check_segments
from gcut3r.inference.views import build_view, map_outputs
from gcut3r.io.frames import FrameSource
from gcut3r.io.images import read_alpha, read_mask
from gcut3r.io.outputs import check_output_dir
from gcut3r.io.scene_folder import write_frame_maps
from gcut3r.io.tum import TUM_HEADER, tum_line, write_tum
from gcut3r.options import checked_number

_POINT_RECORD = np.dtype([("xyz", "<f4", 3), ("rgb", "u1", 3), ("conf", "<f4")])


@dataclass
class ReconstructOptions:
    """How ``gcut3r reconstruct`` runs.

    Args:
        size: 512 or 224 (official resolutions); None = the checkpoint's training size.
        conf_threshold: Keep points whose confidence (>= 1) exceeds this in the point cloud.
        points_from: ``"cross"`` = the model's points in the first view's frame (official demo);
            ``"depth"`` = self-view points moved by the predicted pose.
        max_points: Cap of the exported point cloud (uniform subsampling, after the filters below).
        conf_percentile: Drop this percentage of the cloud's least confident points (None: off).
        edge_depth_jump: Drop depth-edge pixels: relative depth jump to a 4-neighbour above this
            (e.g. 0.05; None: off).
        edge_normal_deg: Drop grazing pixels: surface normal more than this many degrees from the
            viewing ray (e.g. 80; None: off).
        voxel_size: At most one point per cube of this side in metres (None: off); the grid is
            anchored at the first camera's position (the origin without a prior world).
        masks: Folder of mask PNGs named like the frames (``<name>.png``, white = keep, the
            input's size); the alpha channel of RGBA PNG inputs is a mask too (transparent = drop).
            :mod:`gcut3r.inference.filters` has the details.
        colmap_points: Cap of the COLMAP model's points3D.txt (a text file; 200k points ~ 10 MB).
        depth_png_scale: Metres per unit of the 16-bit depth PNGs (0.001 = millimetres).
        device: ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"``, ``"cuda:1"``...
        amp: ``"none"`` (float32), ``"bf16"`` or ``"fp16"`` autocast.
        reset_every: Start a fresh recurrent state every this many frames (None: never): the last
            ``reset_overlap`` frames of a segment are fed again as the first views of the next,
            and the next segment is chained to the world through them
            (:mod:`gcut3r.inference.segments`: rigid through one shared frame, a Sim(3) fit over
            several; with a world-fixing prior on the first shared frame, through that prior's world).
        reset_overlap: How many frames consecutive segments share (1 <= K < ``reset_every``).
        check_priors: Check the given priors' conventions on this many first frames, run once
            without priors (:mod:`gcut3r.inference.prior_check`; warns, never changes them); 0 = off.
        progress: Print a progress line with frames/s to stderr.
        overwrite: Write into a non-empty output folder (files of the same names are replaced,
            others are left as they are); without it a non-empty folder is refused.
    """

    size: int | None = None
    conf_threshold: float = 1.5
    points_from: Literal["cross", "depth"] = "cross"
    max_points: int = 2_000_000
    conf_percentile: float | None = None
    edge_depth_jump: float | None = None
    edge_normal_deg: float | None = None
    voxel_size: float | None = None
    masks: str | Path | None = None
    colmap_points: int = 200_000
    depth_png_scale: float = 1e-3
    device: str = "auto"
    amp: Literal["none", "bf16", "fp16"] = "none"
    reset_every: int | None = None
    reset_overlap: int = 1
    check_priors: int = 4
    progress: bool = True
    overwrite: bool = False

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """A :class:`~gcut3r.errors.UserError` (one line naming the option and its range) for a
        value that cannot be used; cheap, so it runs before anything is read or written."""
        if self.size not in (None, 224, 512):
            raise InputError(f"--size must be 512 or 224, got {self.size}")
        check_segments(self.reset_every, self.reset_overlap)
        checked_number(self.depth_png_scale, "depth_png_scale (--depth-png-scale)", 0, low_open=True, unit="metres")
        self.cloud_filter()

    def cloud_filter(self) -> CloudFilter:
        """The point-cloud filters these options stand for (ConfigError for a bad setting)."""
        return CloudFilter(
            conf_threshold=self.conf_threshold,
            conf_percentile=self.conf_percentile,
            edge_depth_jump=self.edge_depth_jump,
            edge_normal_deg=self.edge_normal_deg,
            voxel_size=self.voxel_size,
            max_points=self.max_points,
        )


@dataclass
class ReconstructionSummary:
    """What a run wrote."""

    out: str
    frames: int
    points_total: int
    points_exported: int
    seconds: float
    frames_per_second: float
    priors: dict[str, int] = field(default_factory=dict)
    world_frame: str = "first camera"
    depth_png_overflow_pixels: int = 0
    #: Video frames the file announced that did not decode (damaged or cut short), skipped.
    video_frames_missing: int = 0
    #: Per prior: frames whose prior was given but carried no information (e.g. depth with no
    #: valid pixel) and was therefore not used (not counted in ``priors``).
    priors_empty: dict[str, int] = field(default_factory=dict)
    #: Points each filter removed (``masked``, ``depth_edge``, ``grazing``, ``conf_percentile``,
    #: ``voxel``, ``max_points``); below the confidence threshold is not counted.
    points_removed: dict[str, int] = field(default_factory=dict)
    #: Recurrent-state segments (``reset_every``; 1 without resets).
    segments: int = 1
    reset_every: int | None = None
    reset_overlap: int = 1
    #: Per chained segment (2, 3, ...): the scale the chaining applied (1 with one shared frame).
    segment_scales: list[float] = field(default_factory=list)
    #: Per checked prior: disagreement of each reading with the image-only prediction, and the
    #: reading that agreed clearly better with its fix (None: the given one is fine).
    prior_check: dict[str, dict] = field(default_factory=dict)
    #: True in a finished run's summary.json; a run that stopped early writes ``"complete":
    #: false``, its ``error`` and the ``frames`` written instead.
    complete: bool = True


@dataclass
class StreamedFrame:
    """One frame as it leaves the model, handed to ``Reconstructor.run(observer=...)`` after its
    files are written (e.g. to a live viewer). Frames as in the module docstring; H x W model pixels.

    Attributes:
        position: Position in the stream (0, 1, ...).
        name: The frame's name (its file stem).
        image: (H, W, 3) uint8 model-input RGB.
        points: (H, W, 3) float64 exported points in the output world.
        keep: (H, W) bool pixels that passed the per-pixel filters.
        c2w: (4, 4) predicted camera-to-world.
        K: (3, 3) intrinsics, model pixels.
        c2w_prior: (4, 4) the camera-to-world a prior gave, or None.
    """

    position: int
    name: str
    image: np.ndarray
    points: np.ndarray
    keep: np.ndarray
    c2w: np.ndarray
    K: np.ndarray
    c2w_prior: np.ndarray | None


def read_records(path: Path, idx: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
    """The records ``idx`` (sorted, int) of the streamed point file ``path``, read ``chunk``
    records at a time with plain reads (no mapping: the page cache of a huge file does not count
    against the process). Returns (len(idx),) records of ``_POINT_RECORD``."""
    out = np.empty(len(idx), _POINT_RECORD)
    size = _POINT_RECORD.itemsize
    n = path.stat().st_size // size
    with open(path, "rb") as f:
        for start in range(0, n, chunk):
            lo, hi = np.searchsorted(idx, [start, start + chunk])
            if lo == hi:
                continue
            f.seek(start * size)
            block = np.fromfile(f, _POINT_RECORD, count=min(chunk, n - start))
            out[lo:hi] = block[idx[lo:hi] - start]
    return out


#: Frames between two :func:`gcut3r.inference.heap.release_free_heap` calls while streaming.
TRIM_EVERY = 64


def model_size(model: CUT3R) -> int:
    """The official resolution a checkpoint was trained for (224 or 512)."""
    return 224 if max(model.config.img_size) <= 224 else 512


def model_modalities(model: CUT3R) -> dict:
    """{name: modality} of a G-CUT3R model (empty for plain CUT3R)."""
    guidance = getattr(model, "guidance", None)
    return dict(guidance.modalities) if guidance is not None else {}


def check_model_priors(model: CUT3R, names: Sequence[str]) -> None:
    """Reject priors the model cannot read (before any compute)."""
    wanted = list(names)
    if not wanted:
        return
    have = list(model_modalities(model))
    if not have:
        raise InputError(
            f"priors given ({', '.join(wanted)}) but the checkpoint is a plain CUT3R without guidance; use a G-CUT3R "
            "checkpoint (gcut3r fit + gcut3r export) or drop the prior options"
        )
    missing = [n for n in wanted if n not in have]
    if missing:
        raise InputError(f"the checkpoint's guidance reads {have}, not {missing}; drop those prior options")


class Reconstructor:
    """Runs a model over a :class:`FrameSource` and writes the outputs to ``out``.

    Args:
        model: CUT3R or G-CUT3R (e.g. from :func:`gcut3r.load_model`).
        out: Output folder (created; a non-empty one only with ``options.overwrite``; never one that
            overlaps the input or a prior file).
        options: See :class:`ReconstructOptions`.
    """

    def __init__(self, model: CUT3R, out: str | Path, options: ReconstructOptions | None = None) -> None:
        self.options = options or ReconstructOptions()
        o = self.options
        o.check()  # again: the fields may have been changed since the options were made
        self.filter = o.cloud_filter()
        if o.masks is not None and not Path(o.masks).is_dir():
            raise InputError(f"--masks {o.masks} is not a folder (give the folder of <frame name>.png masks)")
        device = self.options.device
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.out = Path(out)

    def run(
        self,
        source: FrameSource,
        priors: Mapping[str, PriorTrack] | None = None,
        on_frame: Callable[[int], None] | None = None,
        observer: Callable[[StreamedFrame], None] | None = None,
    ) -> ReconstructionSummary:
        """Reconstruct ``source`` with the priors of ``priors`` ({modality name: track}, e.g. from
        :func:`gcut3r.inference.prior_files.read_prior_files`); ``on_frame(i)`` is called after
        frame i has been written, ``observer`` with its :class:`StreamedFrame` (e.g. a live view)."""
        tracks = dict(priors or {})
        opts = self.options
        self._input = source.name if source.live else str(Path(source.path).resolve())
        self._stride = source.stride
        self._offset = np.zeros(3)  # world position the streamed points are relative to (set at frame 0)
        check_output_dir(
            self.out, [source.path, *(t.source for t in tracks.values() if Path(t.source).exists())], opts.overwrite
        )
        check_model_priors(self.model, list(tracks))
        source.check_files()  # truncated frames: refused before anything is written
        modalities = model_modalities(self.model)
        table = source.table()
        for name, track in tracks.items():
            check_track(modalities[name], track, table)
        total = len(source) if source.num_input_frames is not None else None
        w0, h0 = table.size
        size = opts.size or model_size(self.model)
        transform = plan_transform(w0, h0, size=size, crop=True)
        checks = []
        if tracks and opts.check_priors and not source.live:
            from gcut3r.inference.prior_check import check_priors

            checks = check_priors(self.model, source, tracks, modalities, transform, opts.check_priors, self.device)
        for sub in ("depth", "confidence"):
            (self.out / sub).mkdir(parents=True, exist_ok=True)
        points_path = self.out / ".points.bin"
        cameras: list[CameraRecord] = []
        counts = dict.fromkeys(tracks, 0)
        empty = dict.fromkeys(tracks, 0)
        world: np.ndarray | None = None
        world_from: str | None = None
        prior_origin: np.ndarray | None = None  # maps prior poses into the output frame
        overflow = 0
        dropped: dict[str, int] = {}
        state = None
        segments, scales = 1, []
        scale = 1.0  # of the current segment
        # (view, priors, c2w, depth) of the last reset_overlap frames, for the next segment's chaining
        recent: deque[tuple[dict, dict, np.ndarray, np.ndarray]] = deque(maxlen=opts.reset_overlap)
        t0 = time.perf_counter()
        n_points = 0
        autocast = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(opts.amp)
        # the trajectory and the cameras are written as frames stream (cameras.partial.jsonl, one
        # JSON object per frame, becomes cameras.json at the end): a run that fails later keeps them
        partial = self.out / "cameras.partial.jsonl"
        try:
            with (
                open(points_path, "wb") as pf,
                open(self.out / "trajectory.txt", "w") as tf,
                open(partial, "w") as cf,
            ):
                tf.write(TUM_HEADER)
                for i, (info, rgb) in enumerate(source):
                    raw = priors_for_frame(tracks, info.index)
                    for name in [n for n in raw if not modalities[n].informative(raw[n])]:
                        del raw[name]  # given but empty (e.g. an all-zero depth map): not used, not counted
                        empty[name] += 1
                        if empty[name] == 1:
                            warnings.warn(
                                f"{tracks[name].source}: the {name} prior of frame {info.name} is empty; not used",
                                stacklevel=2,
                            )
                    for name in raw:
                        counts[name] += 1
                    prior_pose = self._prior_pose(raw, modalities)
                    if i == 0:
                        world, world_from = self._world(raw, modalities)
                        # with a prior world the output is in it; else prior poses are taken relative
                        # to the first frame's (none when the first frame has no pose prior)
                        if world is not None:
                            prior_origin = np.eye(4)
                        elif prior_pose is not None:
                            prior_origin = np.linalg.inv(prior_pose)
                        # the streamed float32 points are relative to the first camera's position in
                        # the world (float32 alone would keep 0.5 m at a UTM northing of 5e6 m)
                        self._offset = world[:3, 3].copy() if world is not None else np.zeros(3)
                    c2w_prior = (
                        prior_origin @ prior_pose if prior_pose is not None and prior_origin is not None else None
                    )
                    img = transform.image(rgb)
                    view = build_view(rgb, transform, raw, modalities, self.device, model_rgb=img)
                    if opts.reset_every and i % opts.reset_every == 0 and recent:
                        state, world, scale = self._restart(list(recent), modalities, autocast, world_from is not None)
                        segments += 1
                        scales.append(scale)
                    with (
                        torch.inference_mode(),
                        torch.autocast(self.device.type, dtype=autocast, enabled=autocast is not None),
                    ):
                        out, state = self.model.step(view, state)
                    bad = [
                        k for k, v in out.items() if isinstance(v, torch.Tensor) and not bool(torch.isfinite(v).all())
                    ]
                    if bad:
                        raise InputError(
                            f"frame {info.name} gave non-finite {', '.join(bad)} (priors: {', '.join(raw) or 'none'}); "
                            "check its priors' units and magnitudes, or run with --amp none"
                        )
                    K_prior = self._intrinsics(raw, modalities)
                    frame = map_outputs(out, transform, world, K_prior, opts.points_from, scale=scale)
                    if opts.reset_every:
                        recent.append((view, raw, frame.c2w, frame.depth))
                    h, w = img.shape[:2]
                    cameras.append(
                        CameraRecord(
                            index=info.index,
                            name=info.name,
                            file=info.path.name if info.path is not None else f"{info.name}.png",
                            timestamp=info.timestamp,
                            width=w,
                            height=h,
                            input_width=w0,
                            input_height=h0,
                            K=frame.K,
                            K_input=frame.K_input,
                            c2w=frame.c2w,
                            K_source=frame.K_source,
                            c2w_prior=c2w_prior,
                        )
                    )
                    tf.write(tum_line(info.timestamp if info.timestamp is not None else float(info.index), frame.c2w))
                    tf.flush()
                    cf.write(json.dumps(camera_dict(cameras[-1])) + "\n")
                    cf.flush()
                    overflow += write_depth_png(
                        self.out / "depth" / f"{info.name}.png", frame.depth, opts.depth_png_scale
                    )
                    np.save(self.out / "depth" / f"{info.name}.npy", frame.depth)
                    np.save(self.out / "confidence" / f"{info.name}.npy", frame.conf_self)
                    cross = frame.points if opts.points_from == "cross" else None
                    if cross is None:  # the viewer can switch sources: keep the cross-view points too
                        cross = map_outputs(
                            out, transform, world, K_prior, "cross", estimate_K=False, scale=scale
                        ).points
                        cross_conf = out["conf"][0].float().cpu().numpy()
                    else:
                        cross_conf = frame.conf
                    write_frame_maps(self.out, info.name, img, frame.c2w, cross, cross_conf, frame.points_self)
                    keep, removed = pixel_mask(
                        frame.points,
                        frame.conf,
                        self.filter,
                        points_self=frame.points_self,
                        depth=frame.depth,
                        user_mask=self._user_mask(info, transform),
                    )
                    for k, v in removed.items():
                        dropped[k] = dropped.get(k, 0) + v
                    records = np.empty(int(keep.sum()), _POINT_RECORD)
                    records["xyz"] = (frame.points[keep] - self._offset).astype(np.float32)
                    records["rgb"] = img[keep]
                    records["conf"] = frame.conf[keep]
                    pf.write(records.tobytes())
                    n_points += len(records)
                    del out
                    if observer is not None:
                        observer(StreamedFrame(i, info.name, img, frame.points, keep, frame.c2w, frame.K, c2w_prior))
                    if i % TRIM_EVERY == TRIM_EVERY - 1:
                        release_free_heap()  # freed buffers back to the system: flat RSS on long streams
                    if on_frame is not None:
                        on_frame(i)
                    if opts.progress:
                        dt = time.perf_counter() - t0
                        print(
                            f"\rreconstruct: frame {i + 1}/{total or '?'}  {(i + 1) / dt:6.2f} frames/s",
                            end="",
                            file=sys.stderr,
                        )
            if opts.progress:
                print(file=sys.stderr)
            if not cameras:
                raise InputError(f"{source.path} gave no frames")
            seconds = time.perf_counter() - t0
            summary = ReconstructionSummary(
                out=str(self.out),
                frames=len(cameras),
                points_total=n_points,
                points_exported=0,
                seconds=seconds,
                frames_per_second=len(cameras) / seconds,
                priors=counts,
                world_frame=f"{world_from} prior world" if world_from is not None else "first camera",
                depth_png_overflow_pixels=overflow,
                video_frames_missing=source.frames_missing,
                priors_empty={k: v for k, v in empty.items() if v},
                points_removed=dropped,
                segments=segments,
                reset_every=opts.reset_every,
                reset_overlap=opts.reset_overlap,
                segment_scales=scales,
                prior_check={c.modality: {"scores": c.scores, "better": c.better, "fix": c.fix} for c in checks},
            )
            self._finish(points_path, cameras, summary, size)
        except BaseException as err:  # also Ctrl-C: what is on disk must not look finished
            self._mark_incomplete(points_path, len(cameras), err)
            raise
        return summary

    def _mark_incomplete(self, points_path: Path, frames: int, err: BaseException) -> None:
        """After a run stopped early: ``summary.json`` with ``"complete": false``, the error and
        the frames written, and the streamed point file removed. What the frames before the error
        gave stays: ``trajectory.txt``, ``cameras.partial.jsonl`` (``cameras.json`` when the stream
        ended), the per-frame files; no cloud is written."""
        points_path.unlink(missing_ok=True)
        if self.out.is_dir():
            record = {
                "complete": False,
                "error": str(err) or type(err).__name__,
                "frames": frames,
                "out": str(self.out),
            }
            (self.out / "summary.json").write_text(json.dumps(record, indent=1))

    def _restart(
        self,
        shared: Sequence[tuple[dict, Mapping[str, dict], np.ndarray, np.ndarray]],
        modalities: Mapping,
        autocast,
        prior_world_run: bool,
    ) -> tuple[object, np.ndarray, float]:
        """A fresh state from the shared frames (``(view, priors, c2w in the world, depth)`` of the
        previous segment's last K frames, fed again in order) and the new segment's
        ``(world, scale)``: the first shared frame's world-fixing prior if it has one (scale 1),
        else :func:`gcut3r.inference.segments.chain_segment` of their new predictions onto their
        previous poses and depths."""
        state, poses, depths = None, [], []
        for view, _, _, _ in shared:
            with (
                torch.inference_mode(),
                torch.autocast(self.device.type, dtype=autocast, enabled=autocast is not None),
            ):
                out, state = self.model.step(view, state)
            poses.append(pose_encoding_to_c2w(out["camera_pose"][0].double().cpu()).numpy())
            depths.append(out["pts3d_in_self_view"][0, ..., 2].float().cpu().numpy())
            del out
        prior_world, _ = self._world(shared[0][1], modalities) if prior_world_run else (None, None)
        if prior_world is not None:  # only when the run is in a prior's world (frame 0 fixed it)
            return state, prior_world, 1.0
        world, scale = chain_segment([c for _, _, c, _ in shared], poses, [d for *_, d in shared], depths)
        return state, world, scale

    def _user_mask(self, info, transform) -> np.ndarray | None:
        """(H, W) bool keep-mask of a frame at the model resolution: its ``--masks`` PNG and the
        alpha channel of an RGBA PNG input (both when both exist), or None."""
        masks = []
        if self.options.masks is not None:
            path = Path(self.options.masks) / f"{info.name}.png"
            if not path.is_file():
                raise InputError(f"--masks: no mask {path} for frame {info.name} (one <frame name>.png per frame)")
            masks.append(read_mask(path, threshold=128))
        if info.path is not None and info.path.suffix.lower() == ".png":
            alpha = read_alpha(info.path)
            if alpha is not None:
                masks.append(alpha)
        if not masks:
            return None
        w0, h0 = transform.in_size
        for m in masks:
            if m.shape != (h0, w0):
                raise InputError(
                    f"the mask of frame {info.name} is {m.shape[1]}x{m.shape[0]} but the frame is {w0}x{h0}; "
                    "masks must have the input image's size"
                )
        return transform.nearest(np.logical_and.reduce(masks), f"mask of {info.name}")

    @staticmethod
    def _first_given(raw: Mapping[str, dict], modalities: Mapping, hook: str) -> tuple[np.ndarray | None, str | None]:
        """What the first modality whose ``hook`` (``world_from_first``, ``pose_of``,
        ``intrinsics_of``) gives for this frame's priors says (sample 0, float64), and its name."""
        for name, prior in raw.items():
            T = getattr(modalities[name], hook)(prior)
            if T is not None:
                return T[0].double().cpu().numpy(), name
        return None, None

    @classmethod
    def _world(cls, raw: Mapping[str, dict], modalities: Mapping) -> tuple[np.ndarray | None, str | None]:
        """The world frame a prior of the first frame fixes (first such modality), if any."""
        return cls._first_given(raw, modalities, "world_from_first")

    @classmethod
    def _prior_pose(cls, raw: Mapping[str, dict], modalities: Mapping) -> np.ndarray | None:
        """(4, 4) camera-to-world a prior of this frame gives (first such modality), if any."""
        return cls._first_given(raw, modalities, "pose_of")[0]

    @classmethod
    def _intrinsics(cls, raw: Mapping[str, dict], modalities: Mapping) -> np.ndarray | None:
        """Input-pixel intrinsics a prior of this frame gives, if any."""
        return cls._first_given(raw, modalities, "intrinsics_of")[0]

    def _finish(
        self, points_path: Path, cameras: list[CameraRecord], summary: ReconstructionSummary, size: int
    ) -> None:
        opts = self.options
        # what the frames gave first (cheap, cannot fail on the cloud), then the cloud's files
        # trajectory.txt is complete already (written line by line as the frames streamed)
        stamps = [c.timestamp if c.timestamp is not None else float(c.index) for c in cameras]
        c2ws = np.stack([c.c2w for c in cameras])
        given = [(s, c.c2w_prior) for s, c in zip(stamps, cameras, strict=True) if c.c2w_prior is not None]
        if given:
            write_tum(self.out / "prior_trajectory.txt", [s for s, _ in given], [T for _, T in given])
        meta = {
            "world_frame": summary.world_frame,
            "axes": "OpenCV (x right, y down, z forward); c2w = camera-to-world",
            "model_size": size,
            "points_from": opts.points_from,
            "input": self._input,
            "stride": self._stride,
            "conf_threshold": opts.conf_threshold,
            "depth_png_scale": opts.depth_png_scale,
            "depth_png": "depth/<name>.png: uint16, metres = value * depth_png_scale, 0 = invalid",
        }
        write_cameras_json(self.out / "cameras.json", cameras, meta)
        (self.out / "cameras.partial.jsonl").unlink(missing_ok=True)
        data = np.empty(0, _POINT_RECORD)
        if summary.points_total:
            # (the voxel grid is anchored at the first camera's position: the stored offset)
            # memory-mapped: the positions and confidences are read only for the whole-cloud
            # filters; the exported records are then read in chunks (a long capture's file can be
            # far larger than memory: only the selection is held)
            stored = np.memmap(points_path, dtype=_POINT_RECORD, mode="r")
            idx, removed = cloud_selection(stored["xyz"], stored["conf"], self.filter)
            del stored
            summary.points_removed.update(removed)
            data = read_records(points_path, idx)
        points, colors = np.asarray(data["xyz"], np.float64) + self._offset, np.asarray(data["rgb"], np.uint8)
        summary.points_exported = len(points)
        if not len(points):
            warnings.warn(
                f"{self.out}: no point passed the filters (--conf-threshold {opts.conf_threshold} and the others); "
                "the clouds are empty, the cameras, trajectory and depth maps are written",
                stacklevel=2,
            )
        write_point_cloud(self.out / "points.ply", points, colors)
        write_point_cloud(self.out / "scene.glb", points, colors)
        step = max(1, -(-len(points) // max(opts.colmap_points, 1)))
        write_colmap_text(self.out / "colmap", cameras, points[::step], colors[::step])
        step = max(1, len(points) // 300_000)
        save_preview(self.out / "preview.png", points[::step], colors[::step], c2ws)
        points_path.unlink()
        (self.out / "summary.json").write_text(json.dumps(asdict(summary), indent=1))  # last: the run is complete
