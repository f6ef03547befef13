"""The ``depth`` prior: a (possibly sparse, noisy) metric depth map and its validity mask.

Letter legend: B batch, H x W pixels.

Raw input (``view["priors"]["depth"]``): ``depthmap`` (B, H, W) metres along the camera z axis,
optional ``valid_mask`` (B, H, W) bool. Pixels with NaN, inf or depth <= 0 are invalid whatever
the mask says. Sparse depth (a few valid pixels, e.g. LiDAR) is fine. Ground truth: the view's
``depthmap`` (and ``valid_mask``). Table letter D.

Encoding X^D = [D_norm; M] (B, 2, H, W) with M the validity mask and, on valid pixels:

* ``scale="log"`` (default): ``log(1 + D) / log(1 + max_depth)`` clipped to [0, 1], D in metres;
* ``scale="linear"``: ``D / max_depth`` clipped to [0, 1];
* ``scale="frame_max"``: ``D / max(D)`` per frame (scale-free: metric scale is lost).

The two fixed ranges keep metric scale recoverable (a fixed map from metres to [0, 1]); ``log``
spends its resolution where indoor and outdoor depths both live. Invalid pixels are 0 in both
channels.

Noise (``--prior-noise`` and training): ``rel`` relative std of per-pixel multiplicative noise
(pixels whose noisy depth is <= 0 become invalid). Training also makes half the samples sparse
(random pixels or LiDAR-like scan lines, see :meth:`DepthModality.simulate`).

Files (``--prior depth=FOLDER[:scale=0.001]`` or ``--depth FOLDER --depth-scale 0.001``): a folder of
depth maps named like the images (same stem), at the images' resolution: 16-bit PNG or integer
``.npy`` (value x ``scale`` = metres), float ``.npy`` (metres) or EXR (metres); frames without a file
get no depth.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor

from gcut3r.errors import ConfigError, InputError
from gcut3r.geometry import ImageTransform
from gcut3r.guidance.errors import PriorError
from gcut3r.guidance.modality import Modality, Prior, PriorContext, PriorTrack
from gcut3r.guidance.registry import register_modality
from gcut3r.io.frames import FrameTable
from gcut3r.io.images import DEPTH_SUFFIXES, image_size, read_depth
from gcut3r.options import checked_number

DepthScale = Literal["log", "linear", "frame_max"]


def match_files(folder: Path, frames: FrameTable, suffixes: tuple[str, ...] = DEPTH_SUFFIXES) -> dict[int, Path]:
    """{input frame index: file} for files named like the images (same stem), or, when no stem
    matches and the counts are equal, in sorted order.

    Raises:
        InputError: Not a folder, no files, files that match no image, or counts that differ.
    """
    if not folder.is_dir():
        raise InputError(f"{folder} is not a folder (give the folder of per-frame files)")
    files = sorted((p for p in folder.iterdir() if p.suffix.lower() in suffixes), key=lambda p: p.name)
    if not files:
        raise InputError(f"no files ({', '.join(suffixes)}) in {folder}")
    by_stem = {p.stem: p for p in files}
    names = frames.by_name()
    out = {names[s]: p for s, p in by_stem.items() if s in names}
    if out:
        unmatched = sorted(set(by_stem) - set(names))
        if unmatched:
            raise InputError(
                f"{len(unmatched)} files in {folder} match no image (e.g. {unmatched[0]}); name them like their images"
            )
        return out
    if len(files) == len(frames.frames):
        return {f.index: p for f, p in zip(frames.frames, files, strict=True)}
    example = frames.frames[0].name if frames.frames else "frame_000000"
    raise InputError(
        f"no file in {folder} is named like an image (e.g. {example}{files[0].suffix}) and the counts differ "
        f"({len(files)} files, {len(frames.frames)} images)"
    )


@register_modality
class DepthModality(Modality):
    """Metric depth with a validity mask.

    Args:
        scale: Normalisation to [0, 1] (``"log"`` default, ``"linear"``, ``"frame_max"``).
        max_depth: Metres mapped to 1 by the fixed scales (default 100).
        noise: Training simulation: relative std of multiplicative depth noise (default 2 %).
        sparse_probability: Training simulation: probability that a sample's depth is made
            sparse (default 0.5; otherwise all valid pixels are kept).
        min_keep: Training simulation: smallest fraction of valid pixels kept when sparse; the
            fraction is drawn log-uniformly in [min_keep, 1] (default 0.001).
        lidar_probability: Training simulation: share of the sparse samples that keep LiDAR-like
            scan lines (8-64 image rows, 50-100 % of their pixels) instead of random pixels
            (default 0.3).
        **kwargs: :class:`gcut3r.guidance.modality.Modality` arguments.
    """

    name = "depth"
    label = "D"
    inputs = ("depthmap",)
    gt_keys = ("depthmap",)
    in_channels = 2
    metric = True
    noise = {"rel": "relative std of per-pixel multiplicative depth noise"}
    file_help = "folder of depth maps named like the images (16-bit PNG / .npy / .exr)"
    file_options = {"scale": "metres per unit of 16-bit PNG / integer .npy depth (default 0.001 = mm)"}
    check_margin = 1.0  # |log| of the depth ratio: e-fold
    cli_alias = "depth"
    cli_option_aliases = {"depth-scale": "scale"}

    def __init__(
        self,
        scale: DepthScale = "log",
        max_depth: float = 100.0,
        noise: float = 0.02,
        sparse_probability: float = 0.5,
        min_keep: float = 0.001,
        lidar_probability: float = 0.3,
        **kwargs: Any,
    ) -> None:
        if scale not in ("log", "linear", "frame_max"):
            raise ConfigError(f"scale must be 'log', 'linear' or 'frame_max', got {scale!r}")
        if max_depth <= 0:
            raise ConfigError(f"max_depth must be > 0 metres, got {max_depth}")
        super().__init__(**kwargs)
        self.metric = scale != "frame_max"  # frame_max divides out the scale
        self.scale = scale
        self.max_depth = float(max_depth)
        self.noise_std = noise
        self.sparse_probability = sparse_probability
        self.min_keep = min_keep
        self.lidar_probability = lidar_probability

    # ------------------------------------------------------------------ the model's input
    def validate(self, prior: Mapping[str, Any], ctx: PriorContext) -> None:
        super().validate(prior, ctx)
        where = ctx.where(self.name)
        depth = prior["depthmap"]
        shape = (ctx.batch, *ctx.size)
        if not isinstance(depth, Tensor):
            raise PriorError(f"{where}: 'depthmap' must be a torch.Tensor (B, H, W), got {type(depth).__name__}")
        if tuple(depth.shape) != shape:
            raise PriorError(
                f"{where}: 'depthmap' has shape {tuple(depth.shape)}, expected {shape} (B, H, W) like the image; "
                "depth must be registered to the image at its resolution (resize with nearest-neighbour sampling)"
            )
        if not depth.dtype.is_floating_point:
            raise PriorError(f"{where}: 'depthmap' has dtype {depth.dtype}; expected float metres (e.g. png / 1000.0)")
        mask = prior.get("valid_mask")
        if mask is not None and (
            not isinstance(mask, Tensor) or tuple(mask.shape) != shape or mask.dtype != torch.bool
        ):
            got = (tuple(mask.shape), mask.dtype) if isinstance(mask, Tensor) else type(mask).__name__
            raise PriorError(f"{where}: 'valid_mask' must be a bool tensor {shape}, got {got}")

    def valid_pixels(self, prior: Mapping[str, Any]) -> Tensor:
        """(B, H, W) bool: finite, > 0 and inside ``valid_mask`` when given."""
        depth = prior["depthmap"]
        valid = torch.isfinite(depth) & (depth > 0)
        mask = prior.get("valid_mask")
        return valid if mask is None else valid & mask

    def encode(self, prior: Mapping[str, Any], ctx: PriorContext) -> Tensor:
        valid = self.valid_pixels(prior)
        depth = torch.where(valid, prior["depthmap"].float(), torch.zeros((), device=valid.device))
        if self.scale == "log":
            norm = torch.log1p(depth) / math.log1p(self.max_depth)
        elif self.scale == "linear":
            norm = depth / self.max_depth
        else:
            norm = depth / depth.flatten(1).amax(dim=1).clamp(min=1e-6)[:, None, None]
        norm = torch.where(valid, norm.clamp(0, 1), torch.zeros((), device=valid.device))
        return torch.stack([norm, valid.to(norm.dtype)], dim=1)

    # ------------------------------------------------------------------ ground truth and noise
    def exact(self, gt: Mapping[str, Tensor]) -> Prior:
        return {k: gt[k] for k in ("depthmap", "valid_mask") if k in gt}

    def training_noise(self) -> dict[str, float]:
        return {"rel": self.noise_std}

    def perturb(
        self, prior: Mapping[str, Tensor], levels: Mapping[str, float], generator: torch.Generator | None = None
    ) -> Prior:
        """Depth x (1 + rel N(0, 1)) per pixel; pixels that become <= 0 are invalid. Draws
        ``randn(B, H, W)``."""
        depth = prior["depthmap"].float()
        valid = self.valid_pixels({"depthmap": depth, "valid_mask": prior.get("valid_mask")})
        noisy = depth * (1 + levels.get("rel", 0.0) * torch.randn(depth.shape, generator=generator).to(depth.device))
        kept = valid & (noisy > 0)
        return {"depthmap": torch.where(kept, noisy, torch.zeros((), device=depth.device)), "valid_mask": kept}

    def simulate(self, gt: Mapping[str, Tensor], generator: torch.Generator | None = None) -> Prior:
        """Noisy (:meth:`perturb` at ``noise``), optionally sparse depth from the ground truth:
        with probability ``sparse_probability`` keep either LiDAR-like scan lines
        (``lidar_probability``) or a log-uniform fraction in [min_keep, 1] of the valid pixels
        (random points, like SfM)."""
        noisy = self.perturb(self.exact(gt), self.training_noise(), generator)
        depth, valid = noisy["depthmap"], noisy["valid_mask"]
        b, h = depth.shape[0], depth.shape[1]
        sparse = torch.rand(b, generator=generator) < self.sparse_probability
        lidar = sparse & (torch.rand(b, generator=generator) < self.lidar_probability)
        log_keep = math.log(self.min_keep) * torch.rand(b, generator=generator)
        keep = torch.where(sparse & ~lidar, log_keep.exp(), torch.ones(b))
        # scan lines: n rows evenly spaced with a random phase, each pixel on them kept with p
        n_lines = torch.exp(math.log(8) + (math.log(64) - math.log(8)) * torch.rand(b, generator=generator))
        phase = torch.rand(b, generator=generator)
        rows = torch.arange(h, dtype=torch.float32)[None] * n_lines[:, None] / h + phase[:, None]
        on_line = rows.floor() != (rows - n_lines[:, None] / h).floor()  # row crosses a line boundary
        line_keep = 0.5 + 0.5 * torch.rand(b, generator=generator)
        keep = torch.where(lidar, line_keep, keep)[:, None, None]
        row_mask = torch.where(lidar[:, None], on_line, torch.ones_like(on_line))[:, :, None]
        draw = torch.rand(depth.shape, generator=generator) < keep
        kept = valid & (draw & row_mask).to(depth.device)
        return {"depthmap": torch.where(kept, depth, torch.zeros((), device=depth.device)), "valid_mask": kept}

    def informative(self, prior: Prior) -> bool:
        """At least one valid pixel."""
        return bool(self.valid_pixels(prior).any())

    # ------------------------------------------------------------------ images and files
    def resample(self, prior: Prior, transform: ImageTransform) -> Prior:
        """Nearest-neighbour resampling, so that no depth is invented across edges."""
        depth = prior["depthmap"]
        maps = [transform.depth(d.float().cpu().numpy()) for d in depth]
        out = torch.from_numpy(np.stack(maps)).to(depth.device)
        valid = out > 0
        if "valid_mask" in prior:
            masks = [transform.nearest(m.cpu().numpy(), "valid mask") for m in prior["valid_mask"]]
            valid = valid & torch.from_numpy(np.stack(masks)).to(depth.device)
        return {**prior, "depthmap": out, "valid_mask": valid}

    def interpretations(self, prior: Prior, transform: Any) -> dict[str, tuple[Prior, str]]:
        """Depths 1000x too large (millimetres read as metres) or too small."""
        d = prior["depthmap"]
        return {
            "x0.001 (millimetres as metres)": (
                {**prior, "depthmap": d * 1e-3},
                "divide :scale by 1000 for 16-bit PNG / integer .npy files; float .npy / EXR files must hold "
                "metres (convert them)",
            ),
            "x1000 (metres as millimetres)": (
                {**prior, "depthmap": d * 1e3},
                "multiply :scale by 1000 for 16-bit PNG / integer .npy files; float files must hold metres",
            ),
        }

    def disagreement(self, priors: Sequence[Prior | None], predicted: Sequence[Mapping[str, Any]]) -> float | None:
        """Median over frames of the median |log(given / predicted depth)| over pixels valid in
        both (a global scale error of the model counts, but stays far below a factor of 1000)."""
        errors = []
        for p, pred in zip(priors, predicted, strict=True):
            if p is None:
                continue
            d = p["depthmap"][0].double().cpu().numpy()
            z = np.asarray(pred["depth"], np.float64)
            ok = (d > 0) & np.isfinite(d) & (z > 0) & np.isfinite(z)
            if "valid_mask" in p:
                ok &= p["valid_mask"][0].cpu().numpy().astype(bool)
            if ok.sum() >= 16:
                errors.append(float(np.median(np.abs(np.log(d[ok] / z[ok])))))
        return float(np.median(errors)) if errors else None

    def read_files(self, path: Path | None, options: Mapping[str, str], frames: FrameTable) -> PriorTrack:
        unknown = sorted(set(options) - set(self.file_options))
        if unknown:
            raise InputError(f"depth options {unknown} are unknown; use {sorted(self.file_options)}")
        if path is None:
            raise InputError("the depth prior needs a folder of depth maps named like the images")
        scale = checked_number(
            options.get("scale", 1e-3),
            "depth scale",
            0,
            low_open=True,
            unit="(metres per unit, e.g. 0.001 for mm)",
            error=InputError,
        )
        files = match_files(path, frames)

        def load(file: Path) -> Prior:
            d = torch.from_numpy(read_depth(file, scale))[None]
            return {"depthmap": d, "valid_mask": d > 0}

        def check(file: Path) -> None:
            w, h = image_size(file)
            if (w, h) != frames.size:
                raise InputError(
                    f"depth map {file} is {w}x{h} but the images are {frames.size[0]}x{frames.size[1]} (WxH); "
                    "depth priors must be registered to the images at their resolution"
                )

        return PriorTrack(source=str(path), items=files, load=load, check=check)

    def write_files(self, path: Path, priors: Mapping[int, Prior], frames: FrameTable) -> None:
        """A folder of float32 ``.npy`` depth maps in metres (0 invalid), named like the images."""
        path.mkdir(parents=True, exist_ok=True)
        for info in frames.frames:
            p = priors.get(info.index)
            if p is None:
                continue
            d = p["depthmap"][0].float()
            if "valid_mask" in p:
                d = torch.where(p["valid_mask"][0], d, torch.zeros(()))
            np.save(path / f"{info.name}.npy", d.cpu().numpy().astype(np.float32))
