"""Random prior subsets for training one model on every combination of priors.

Letter legend: B batch, V views, M modalities. Combinations are keys of
:mod:`gcut3r.guidance.combinations` (``"none"``, ``"intrinsics+depth"`` or the letters ``"KD"``).
Which keys of a view each prior comes from, how it is simulated and the first-view rule are the
modalities' own (:class:`gcut3r.guidance.Modality`); this module only draws.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import torch
from torch import Tensor

from gcut3r.errors import ConfigError
from gcut3r.guidance.combinations import all_combinations, normalise
from gcut3r.guidance.modality import Modality
from gcut3r.guidance.priors import attach_priors, presence_masks


@dataclass
class PriorSampling:
    """How training draws which priors each sample (or view) gets.

    Args:
        probabilities: {combination: weight} (keys like ``"none"``, ``"intrinsics+depth"`` or
            ``"KD"``); None = every combination of the model's modalities equally likely (the
            default: 1/8 each for K, P, D).
        per_view: Draw a combination per view instead of one per sample. A prior that needs the
            first view (pose) drawn on a later view is also given to view 0.
        simulate: Corrupt the ground truth with each modality's ``simulate`` (noise, sparsity);
            False gives the exact ground truth (each modality's ``exact``) as prior.
        missing_frames: Probability that a drawn prior is dropped for a view after the first
            (a sensor that missed frames); the first view keeps its priors.
        non_metric: What samples of non-metric datasets (views' ``is_metric`` False: MegaDepth,
            DL3DV, Co3D, BlendedMVS) get of the priors that carry metric scale (``Modality.metric``:
            pose, depth): ``"drop"`` (default) never gives them, as CUT3R gives its pose inputs only
            to metric data (the paper is silent); ``"normalise"`` derives them from the ground truth
            divided by the sample's scale (mean distance of its valid points from the first camera,
            the loss's normalisation), so that the scene's extent is about 1 "metre"; ``"keep"``
            gives them in the dataset's own units. Scale-free priors (intrinsics) are not affected.
            Validation applies the same policy.
    """

    probabilities: dict[str, float] | None = None
    per_view: bool = False
    simulate: bool = True
    missing_frames: float = 0.0
    non_metric: Literal["drop", "normalise", "keep"] = "drop"


class PriorSampler:
    """Draws combinations and writes ``view["priors"]`` from each view's ground truth.

    Args:
        modalities: The model's modalities by name (their ``simulate`` / ``exact`` make the priors).
        config: Probabilities and options.
    """

    def __init__(self, modalities: Mapping[str, Modality], config: PriorSampling | None = None) -> None:
        self.modalities = dict(modalities)
        self.config = config or PriorSampling()
        names = list(self.modalities)
        probs = self.config.probabilities or {c: 1.0 for c in all_combinations(names)}
        self.keys = [normalise(k, names) for k in probs]
        if self.config.non_metric not in ("drop", "normalise", "keep"):
            raise ConfigError(
                f"priors.non_metric must be 'drop', 'normalise' or 'keep', got {self.config.non_metric!r}"
            )
        weights = torch.tensor([float(v) for v in probs.values()])
        if (weights < 0).any() or weights.sum() <= 0:
            raise ConfigError(f"prior probabilities must be >= 0 with a positive sum, got {probs}")
        self.weights = weights / weights.sum()

    def draw(self, batch: int, views: int, generator: torch.Generator) -> list[list[str]]:
        """Combination keys, [view][sample]."""
        n = views if self.config.per_view else 1
        idx = torch.multinomial(self.weights, batch * n, replacement=True, generator=generator).reshape(n, batch)
        rows = [[self.keys[int(i)] for i in row] for row in idx]
        return rows if self.config.per_view else rows * views

    def masks(self, drawn: Sequence[Sequence[str]], device: torch.device | str) -> list[dict[str, Tensor]]:
        """Per view {modality: (B,) bool} presence masks of combination keys (names or letters),
        with the first-view rule of :func:`gcut3r.guidance.priors.presence_masks`."""
        return presence_masks(drawn, self.modalities, device)

    def apply(
        self, views: Sequence[dict[str, Any]], generator: torch.Generator, combos: list[list[str]] | None = None
    ) -> tuple[list[dict[str, Any]], list[list[str]]]:
        """Return shallow copies of the views with ``priors`` set, and the drawn keys [view][sample].

        Args:
            views: Training views (ground-truth keys as in ``datamodules/views.py``), batched.
            generator: CPU generator: the draw and the simulation noise depend on it only.
            combos: Force these keys instead of drawing (validation per combination).
        """
        b = views[0]["img"].shape[0]
        drawn = combos if combos is not None else self.draw(b, len(views), generator)
        masks = self.masks(drawn, views[0]["img"].device)
        if combos is None and self.config.missing_frames > 0:
            for m in masks[1:]:
                for name in m:
                    drop = torch.rand(b, generator=generator) < self.config.missing_frames
                    m[name] = m[name] & ~drop.to(m[name].device)
        source = views
        non_metric = _non_metric(views)
        if non_metric is not None and self.config.non_metric != "keep":
            scaled = [name for name, m in self.modalities.items() if m.metric]
            if self.config.non_metric == "drop":
                for m in masks:
                    for name in scaled:
                        m[name] = m[name] & ~non_metric.to(m[name].device)
            elif scaled:
                source = normalised_scale(views, non_metric)
        if self.config.simulate:
            priors = attach_priors(source, masks, self.modalities, lambda m, v: m.simulate(v, generator))
        else:
            priors = attach_priors(source, masks, self.modalities, lambda m, v: m.exact(v))
        out = [{**v, "priors": p["priors"]} for v, p in zip(views, priors, strict=True)]
        return out, drawn


def _non_metric(views: Sequence[dict[str, Any]]) -> Tensor | None:
    """(B,) bool: samples whose dataset is not metric (views without ``is_metric`` are metric);
    None when every sample is metric."""
    flag = views[0].get("is_metric")
    if flag is None:
        return None
    out = ~torch.as_tensor(flag).bool()
    return out if bool(out.any()) else None


def normalised_scale(views: Sequence[dict[str, Any]], which: Tensor) -> list[dict[str, Any]]:
    """Copies of the views with the scene of the samples ``which`` (B,) bool scaled by 1 / f, f
    the mean distance of the sample's valid ground-truth points (``pts3d``, world frame) from the
    first view's camera centre over all views (a similarity about the world origin: ``depthmap``
    (B, H, W), ``pts3d`` (B, H, W, 3) and the translations of ``camera_pose`` (B, 4, 4) scale
    alike; the other samples are unchanged)."""
    centre = views[0]["camera_pose"][:, :3, 3].float()
    num = sum(
        ((v["pts3d"].float() - centre[:, None, None]).norm(dim=-1) * v["valid_mask"]).flatten(1).sum(1) for v in views
    )
    den = sum(v["valid_mask"].flatten(1).float().sum(1) for v in views)
    f = (num / den.clamp(min=1)).clamp(min=1e-6)
    inv = torch.where(which.to(f.device), 1.0 / f, torch.ones_like(f))
    out = []
    for v in views:
        v = dict(v)
        pose = v["camera_pose"].clone()
        pose[:, :3, 3] = pose[:, :3, 3] * inv[:, None].to(pose.dtype)
        v["camera_pose"] = pose
        v["depthmap"] = v["depthmap"] * inv[:, None, None].to(v["depthmap"].dtype)
        v["pts3d"] = v["pts3d"] * inv[:, None, None, None].to(v["pts3d"].dtype)
        out.append(v)
    return out
