"""An out-of-tree gcut3r modality: sparse LiDAR returns, given as image points with a range.

The second worked example of the README ("adding a prior that eval and reconstruct can use"). Unlike
the built-in ``depth`` prior (a dense map), the raw input is a *list* of points in pixel
coordinates, so the plugin shows how a prior follows the image resize and crop
(:meth:`LidarModality.resample` moves coordinates) and how a list becomes a dense map (``encode``
splats it).

Letter legend: B batch, P points per sample, H x W pixels.

Raw input (``view["priors"]["lidar"]``): ``points`` (B, P, 3) float, rows ``(u, v, z)``: column and
row in the image's pixels (pixel centres at integer coordinates) and the depth along the camera z
axis in metres; rows with NaN or z <= 0 are padding (samples may have fewer returns than P).

Encoding X^L (B, 2, H, W): ``[log(1 + z) / log(1 + max_range), hit]`` at the pixel nearest to each
return (the nearest return wins), 0 elsewhere.

Ground truth: the view's ``depthmap`` (and ``valid_mask``) sampled on ``lines`` scan lines evenly
spaced over the image height, ``points_per_line`` returns per line; missing depth gives padding.
Noise: ``rel`` relative range noise, ``drop`` share of returns lost. Files: a folder of ``.npy``
(P, 3) arrays or text files of ``u v z`` rows, one per frame, named like the images.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from gcut3r.errors import InputError
from gcut3r.geometry import ImageTransform
from gcut3r.guidance import Modality, PriorContext, PriorError, PriorTrack, register_modality
from gcut3r.io import FrameTable, read_rows

SUFFIXES = (".npy", ".txt", ".csv")


@register_modality
class LidarModality(Modality):
    """Sparse LiDAR returns as (u, v, z) image points.

    Args:
        max_range: Metres mapped to 1 by the log encoding (default 80).
        lines: Scan lines of the ground-truth pattern (default 16).
        points_per_line: Returns per scan line of the pattern (default 64).
        range_noise: Training simulation: relative std of the range (default 1 %).
        dropout: Training simulation: share of returns lost (default 10 %).
        **kwargs: :class:`gcut3r.guidance.Modality` arguments.
    """

    name = "lidar"
    label = "L"
    inputs = ("points",)
    gt_keys = ("depthmap",)
    in_channels = 2
    metric = True  # ranges in metres
    noise = {"rel": "relative std of the measured range", "drop": "share of returns lost (0..1)"}
    file_help = "folder of per-frame (P, 3) 'u v z' point lists (.npy / .txt) named like the images"

    def __init__(
        self,
        max_range: float = 80.0,
        lines: int = 16,
        points_per_line: int = 64,
        range_noise: float = 0.01,
        dropout: float = 0.1,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        self.max_range = float(max_range)
        self.lines, self.points_per_line = int(lines), int(points_per_line)
        self.range_noise, self.dropout = range_noise, dropout

    # ------------------------------------------------------------------ the model's input
    def validate(self, prior: Mapping[str, Any], ctx: PriorContext) -> None:
        super().validate(prior, ctx)
        pts = prior["points"]
        where = ctx.where(self.name)
        if not isinstance(pts, Tensor) or pts.ndim != 3 or pts.shape[0] != ctx.batch or pts.shape[2] != 3:
            got = tuple(pts.shape) if isinstance(pts, Tensor) else type(pts).__name__
            raise PriorError(f"{where}: 'points' must be a float tensor ({ctx.batch}, P, 3) of (u, v, z), got {got}")
        if not pts.dtype.is_floating_point:
            raise PriorError(f"{where}: 'points' has dtype {pts.dtype}; expected float pixels and metres")
        present = ctx.present[self.name]
        bad = present & torch.isinf(pts).flatten(1).any(dim=1)
        if bool(bad.any()):
            raise PriorError(
                f"{where}: 'points' has inf values (samples {bad.nonzero().flatten().tolist()}); use NaN rows"
            )

    def encode(self, prior: Mapping[str, Any], ctx: PriorContext) -> Tensor:
        h, w = ctx.size
        pts = prior["points"].float()
        b = pts.shape[0]
        u, v, z = pts.unbind(-1)
        col, row = torch.round(u), torch.round(v)
        hit = torch.isfinite(pts).all(-1) & (z > 0) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
        index = torch.where(hit, row * w + col, torch.zeros_like(u)).long()
        nearest = torch.full((b, h * w), math.inf, device=pts.device)
        nearest = nearest.scatter_reduce(1, index, torch.where(hit, z, torch.full_like(z, math.inf)), "amin")
        seen = torch.isfinite(nearest)
        norm = torch.where(seen, torch.log1p(nearest.clamp(min=0)) / math.log1p(self.max_range), 0).clamp(0, 1)
        return torch.stack([norm, seen.float()], dim=1).reshape(b, 2, h, w)

    # ------------------------------------------------------------------ ground truth and noise
    def exact(self, gt: Mapping[str, Tensor]) -> dict[str, Tensor]:
        """Returns on ``lines`` x ``points_per_line`` evenly spaced pixels of the GT depth."""
        depth = gt["depthmap"].float()
        b, h, w = depth.shape
        rows = torch.linspace(0, h - 1, self.lines + 2, device=depth.device)[1:-1].round()
        cols = torch.linspace(0, w - 1, self.points_per_line, device=depth.device).round()
        v, u = torch.meshgrid(rows, cols, indexing="ij")
        z = depth[:, v.long(), u.long()]
        valid = torch.isfinite(z) & (z > 0)
        if "valid_mask" in gt:
            valid &= gt["valid_mask"][:, v.long(), u.long()]
        z = torch.where(valid, z, torch.full_like(z, math.nan))
        pts = torch.stack([u.expand_as(z), v.expand_as(z), z], dim=-1)
        return {"points": pts.reshape(b, -1, 3)}

    def training_noise(self) -> dict[str, float]:
        return {"rel": self.range_noise, "drop": self.dropout}

    def perturb(
        self, prior: Mapping[str, Tensor], levels: Mapping[str, float], generator: torch.Generator | None = None
    ) -> dict[str, Tensor]:
        """Range x (1 + rel N(0, 1)); each return lost with probability ``drop`` (NaN)."""
        pts = prior["points"].float().clone()
        shape = pts.shape[:2]
        noise = torch.randn(shape, generator=generator).to(pts.device)
        lost = (torch.rand(shape, generator=generator) < levels.get("drop", 0.0)).to(pts.device)
        pts[..., 2] = pts[..., 2] * (1 + levels.get("rel", 0.0) * noise)
        pts[lost | (pts[..., 2] <= 0)] = math.nan
        return {"points": pts}

    def informative(self, prior: dict[str, Tensor]) -> bool:
        """At least one return with a finite, positive range."""
        z = prior["points"][..., 2]
        return bool((torch.isfinite(prior["points"]).all(-1) & (z > 0)).any())

    # ------------------------------------------------------------------ images and files
    def resample(self, prior: dict[str, Tensor], transform: ImageTransform) -> dict[str, Tensor]:
        """Pixel coordinates follow the resize and crop; the range does not change."""
        pts = prior["points"]
        uv = transform.pixels(pts[..., :2].double().cpu().numpy())
        moved = pts.clone()
        moved[..., :2] = torch.from_numpy(uv).to(pts)
        return {"points": moved}

    def read_files(self, path: Path | None, options: Mapping[str, str], frames: FrameTable) -> PriorTrack:
        if options:
            raise InputError(f"lidar files take no options, got {sorted(options)}")
        if path is None or not path.is_dir():
            raise InputError(f"the lidar prior needs a folder of per-frame point files, got {path}")
        names = frames.by_name()
        items = {}
        for file in sorted(path.iterdir()):
            if file.suffix.lower() not in SUFFIXES:
                continue
            if file.stem not in names:
                raise InputError(f"{file} matches no image of the capture; name point files like their images")
            items[names[file.stem]] = file
        if not items:
            raise InputError(f"no point files ({', '.join(SUFFIXES)}) in {path}")

        def load(file: Path) -> dict[str, Tensor]:
            if file.suffix.lower() == ".npy":
                arr = np.load(file, allow_pickle=False)
            else:
                arr = np.asarray(read_rows(file), np.float64)
            if arr.ndim != 2 or arr.shape[1] != 3:
                raise InputError(f"{file}: expected (P, 3) rows of 'u v z', got shape {arr.shape}")
            return {"points": torch.tensor(arr, dtype=torch.float32)[None]}

        return PriorTrack(source=str(path), items=items, load=load)

    def write_files(self, path: Path, priors: Mapping[int, dict[str, Tensor]], frames: FrameTable) -> None:
        path.mkdir(parents=True, exist_ok=True)
        for info in frames.frames:
            p = priors.get(info.index)
            if p is not None:
                np.save(path / f"{info.name}.npy", p["points"][0].float().cpu().numpy())
