"""Streaming reconstruction of a capture with whatever priors it has.

Frames go through :meth:`CUT3R.step` one at a time; nothing per frame stays in memory (depth,
confidence and the confidence-filtered points go to disk as they come), so memory is flat in the
sequence length. At the end the point cloud, cameras, trajectory, COLMAP model and a preview are
written from the files on disk.

Frames of the outputs: if the first frame has a pose prior, everything is in the prior's world
frame (c2w_world = P_0 c2w_pred); otherwise in the first camera's frame (OpenCV axes). Units are
the model's (metric for CUT3R / G-CUT3R up to its accuracy; the given poses' units with a pose
prior).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from gcut3r.backbone.model import CUT3R
from gcut3r.backbone.pose_encoding import pose_encoding_to_c2w
from gcut3r.inference.camera import estimate_focal
from gcut3r.inference.exports import (
    CameraRecord,
    write_cameras_json,
    write_colmap_text,
    write_depth_png,
    write_point_cloud,
    write_tum,
)
from gcut3r.inference.frames import FrameInfo, FrameSource, InputError
from gcut3r.inference.images import ImageTransform, plan_transform, to_model_image
from gcut3r.inference.preview import save_preview
from gcut3r.inference.prior_files import PriorFiles

_POINT_RECORD = np.dtype([("xyz", "<f4", 3), ("rgb", "u1", 3)])


@dataclass
class ReconstructOptions:
    """How ``gcut3r reconstruct`` runs.

    Args:
        size: 512 or 224 (official resolutions); None = the checkpoint's training size.
        conf_threshold: Keep points whose confidence (>= 1) exceeds this in the point cloud.
        points_from: ``"cross"`` = the model's points in the first view's frame (official demo);
            ``"depth"`` = self-view points moved by the predicted pose.
        max_points: Cap of the exported point cloud (uniform subsampling).
        colmap_points: Cap of the COLMAP model's points3D.txt (a text file; 200k points ~ 10 MB).
        depth_png_scale: Metres per unit of the 16-bit depth PNGs (0.001 = millimetres).
        device: ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"``, ``"cuda:1"``...
        amp: ``"none"`` (float32), ``"bf16"`` or ``"fp16"`` autocast.
        progress: Print a progress line with frames/s to stderr.
    """

    size: int | None = None
    conf_threshold: float = 1.5
    points_from: Literal["cross", "depth"] = "cross"
    max_points: int = 2_000_000
    colmap_points: int = 200_000
    depth_png_scale: float = 1e-3
    device: str = "auto"
    amp: Literal["none", "bf16", "fp16"] = "none"
    progress: bool = True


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


def model_size(model: CUT3R) -> int:
    """The official resolution a checkpoint was trained for (224 or 512)."""
    return 224 if max(model.config.img_size) <= 224 else 512


def check_model_priors(model: CUT3R, priors: PriorFiles) -> None:
    """Reject priors the model cannot read (before any compute)."""
    wanted = priors.names()
    if not wanted:
        return
    have = list(getattr(getattr(model, "guidance_config", None), "modalities", ()) or ())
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
        out: Output folder (created; existing files of a previous run are overwritten).
        options: See :class:`ReconstructOptions`.
    """

    def __init__(self, model: CUT3R, out: str | Path, options: ReconstructOptions | None = None) -> None:
        self.options = options or ReconstructOptions()
        if self.options.size not in (None, 224, 512):
            raise InputError(f"--size must be 512 or 224, got {self.options.size}")
        device = self.options.device
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.out = Path(out)

    def run(
        self,
        source: FrameSource,
        priors: PriorFiles | None = None,
        on_frame: Callable[[int], None] | None = None,
    ) -> ReconstructionSummary:
        """Reconstruct ``source``; ``on_frame(i)`` is called after frame i has been written."""
        priors = priors or PriorFiles()
        opts = self.options
        check_model_priors(self.model, priors)
        infos = source.infos()
        w0, h0 = source.first_size()
        if infos is None:  # video: frames known by count only
            infos = [FrameInfo(i * source.stride, f"frame_{i * source.stride:06d}", None) for i in range(len(source))]
        priors.check(infos, source.num_input_frames, (w0, h0))
        size = opts.size or model_size(self.model)
        transform = plan_transform(w0, h0, size=size, crop=True)
        for sub in ("depth", "confidence"):
            (self.out / sub).mkdir(parents=True, exist_ok=True)
        points_path = self.out / ".points.bin"
        cameras: list[CameraRecord] = []
        counts = dict.fromkeys(priors.names(), 0)
        world: np.ndarray | None = None
        overflow = 0
        state = None
        t0 = time.perf_counter()
        n_points = 0
        autocast = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(opts.amp)
        with open(points_path, "wb") as pf:
            for i, (info, rgb) in enumerate(source):
                img = transform.image(rgb)
                view, used = self._view(img, info, priors, transform)
                for name in used:
                    counts[name] += 1
                if i == 0 and "pose" in used:
                    world = priors.poses[info.index]
                with (
                    torch.inference_mode(),
                    torch.autocast(self.device.type, dtype=autocast, enabled=autocast is not None),
                ):
                    out, state = self.model.step(view, state)
                rec, points, depth, conf, keep = self._frame_outputs(out, info, img, transform, priors, world, w0, h0)
                del out
                cameras.append(rec)
                overflow += write_depth_png(self.out / "depth" / f"{info.name}.png", depth, opts.depth_png_scale)
                np.save(self.out / "depth" / f"{info.name}.npy", depth)
                np.save(self.out / "confidence" / f"{info.name}.npy", conf)
                records = np.empty(int(keep.sum()), _POINT_RECORD)
                records["xyz"] = points[keep]
                records["rgb"] = img[keep]
                pf.write(records.tobytes())
                n_points += len(records)
                if on_frame is not None:
                    on_frame(i)
                if opts.progress:
                    dt = time.perf_counter() - t0
                    total = len(infos)
                    print(
                        f"\rreconstruct: frame {i + 1}/{total}  {(i + 1) / dt:6.2f} frames/s", end="", file=sys.stderr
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
            world_frame="pose prior world" if world is not None else "first camera",
            depth_png_overflow_pixels=overflow,
        )
        self._finish(points_path, cameras, summary, size)
        return summary

    def _view(
        self, img: np.ndarray, info: FrameInfo, priors: PriorFiles, transform: ImageTransform
    ) -> tuple[dict, list[str]]:
        dev = self.device
        h, w = img.shape[:2]
        view: dict = {
            "img": torch.from_numpy(to_model_image(img))[None].to(dev),
            "true_shape": torch.tensor([[h, w]], device=dev),
        }
        pri: dict = {}
        K = priors.K(info.index)
        if K is not None:
            Km = transform.intrinsics(K)
            pri["intrinsics"] = {"camera_intrinsics": torch.tensor(Km, dtype=torch.float32, device=dev)[None]}
        if info.index in priors.poses:
            T = torch.tensor(priors.poses[info.index], dtype=torch.float32, device=dev)[None]
            pri["pose"] = {"camera_pose": T}
        depth = priors.load_depth(info.index)
        if depth is not None:
            d = transform.depth(depth)
            pri["depth"] = {
                "depthmap": torch.from_numpy(d)[None].to(dev),
                "valid_mask": torch.from_numpy(d > 0)[None].to(dev),
            }
        if pri:
            view["priors"] = pri
        return view, list(pri)

    def _frame_outputs(
        self,
        out: dict,
        info: FrameInfo,
        img: np.ndarray,
        transform: ImageTransform,
        priors: PriorFiles,
        world: np.ndarray | None,
        w0: int,
        h0: int,
    ) -> tuple[CameraRecord, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Camera record, world points (H, W, 3), depth (H, W), self-view confidence (H, W) and
        the point-cloud mask (H, W) of one frame."""
        h, w = img.shape[:2]
        pts_self = out["pts3d_in_self_view"][0].float().cpu().numpy()
        conf_self = out["conf_self"][0].float().cpu().numpy()
        c2w = pose_encoding_to_c2w(out["camera_pose"][0].double().cpu()).numpy().copy()  # no tensor kept alive
        if self.options.points_from == "cross":
            pts = out["pts3d_in_other_view"][0].double().cpu().numpy()
            conf = out["conf"][0].float().cpu().numpy()
        else:
            pts = pts_self.astype(np.float64) @ c2w[:3, :3].T + c2w[:3, 3]
            conf = conf_self
        if world is not None:
            c2w = world @ c2w
            pts = pts @ world[:3, :3].T + world[:3, 3]
        K_prior = priors.K(info.index)
        if K_prior is not None:
            K, K_in, source = transform.intrinsics(K_prior), K_prior, "prior"
        else:
            f = estimate_focal(pts_self)
            K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
            K_in, source = transform.intrinsics_to_input(K), "estimated"
        keep = (conf > self.options.conf_threshold) & np.isfinite(pts).all(-1)
        suffix = info.path.name if info.path is not None else f"{info.name}.png"
        rec = CameraRecord(
            index=info.index,
            name=info.name,
            file=suffix,
            timestamp=info.timestamp,
            width=w,
            height=h,
            input_width=w0,
            input_height=h0,
            K=K,
            K_input=K_in,
            c2w=c2w,
            K_source=source,
        )
        return rec, pts.astype(np.float32), pts_self[..., 2].astype(np.float32), conf_self, keep

    def _finish(
        self, points_path: Path, cameras: list[CameraRecord], summary: ReconstructionSummary, size: int
    ) -> None:
        opts = self.options
        data = np.empty(0, _POINT_RECORD)
        if summary.points_total:
            # memory-mapped: only the (at most max_points) exported records are read into memory
            stored = np.memmap(points_path, dtype=_POINT_RECORD, mode="r")
            if len(stored) > opts.max_points:
                idx = np.linspace(0, len(stored) - 1, opts.max_points).round().astype(np.int64)
                data = np.array(stored[idx])
            else:
                data = np.array(stored)
            del stored
        points, colors = np.asarray(data["xyz"], np.float64), np.asarray(data["rgb"], np.uint8)
        summary.points_exported = len(points)
        write_point_cloud(self.out / "points.ply", points, colors)
        write_point_cloud(self.out / "scene.glb", points, colors)
        stamps = [c.timestamp if c.timestamp is not None else float(c.index) for c in cameras]
        c2ws = np.stack([c.c2w for c in cameras])
        write_tum(self.out / "trajectory.txt", stamps, list(c2ws))
        meta = {
            "world_frame": summary.world_frame,
            "axes": "OpenCV (x right, y down, z forward); c2w = camera-to-world",
            "model_size": size,
            "depth_png_scale": opts.depth_png_scale,
            "depth_png": "depth/<name>.png: uint16, metres = value * depth_png_scale, 0 = invalid",
        }
        write_cameras_json(self.out / "cameras.json", cameras, meta)
        step = max(1, -(-len(points) // max(opts.colmap_points, 1)))
        write_colmap_text(self.out / "colmap", cameras, points[::step], colors[::step])
        step = max(1, len(points) // 300_000)
        save_preview(self.out / "preview.png", points[::step], colors[::step], c2ws)
        (self.out / "summary.json").write_text(json.dumps(asdict(summary), indent=1))
        points_path.unlink()
