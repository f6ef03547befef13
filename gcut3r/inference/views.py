"""From frames to model views, and from model outputs back to frames: the two functions every
verb that runs the model on images uses (``gcut3r reconstruct``, ``gcut3r eval``, the demo's scene
export, the tests).

Letter legend: H0 x W0 input pixels, H x W model-input pixels. Frames: OpenCV camera axes;
``c2w`` camera-to-world (4, 4); K (3, 3) pixels; depth metres along z.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from gcut3r.backbone.pose_encoding import pose_encoding_to_c2w
from gcut3r.geometry.image_transform import ImageTransform
from gcut3r.geometry.images import to_model_image
from gcut3r.geometry.rigid import apply_rigid_np
from gcut3r.guidance.modality import Modality, Prior
from gcut3r.inference.camera import estimate_focal


def build_view(
    rgb: np.ndarray,
    transform: ImageTransform,
    priors: Mapping[str, Prior] | None = None,
    modalities: Mapping[str, Modality] | None = None,
    device: torch.device | str = "cpu",
    model_rgb: np.ndarray | None = None,
    then: Callable[[str, Prior], Prior] | None = None,
) -> dict:
    """One model view (batch 1) from an input frame and its priors.

    Args:
        rgb: (H0, W0, 3) uint8 input image.
        transform: The resize + crop to the model input (:func:`gcut3r.geometry.plan_transform`).
        priors: {modality name: raw prior with batch 1, in the *input* image's pixels}; each is
            moved to the model input by its modality's ``resample``.
        modalities: The model's modalities by name (needed when ``priors`` is not empty).
        device: Where the tensors go.
        model_rgb: ``transform.image(rgb)`` when the caller has it already (not recomputed).
        then: Applied to each (modality name, prior) at the model input, after ``resample``
            (``gcut3r eval`` perturbs there, where training perturbs too).

    Returns:
        ``{"img": (1, 3, H, W), "true_shape": (1, 2), "priors": {...}}`` (no ``priors`` key when
        there are none).
    """
    img = transform.image(rgb) if model_rgb is None else model_rgb
    h, w = img.shape[:2]
    view: dict = {
        "img": torch.from_numpy(to_model_image(img))[None].to(device),
        "true_shape": torch.tensor([[h, w]], device=device),
    }
    if priors:
        if modalities is None:
            raise ValueError("build_view got priors but no modalities to resample them")
        moved = {name: modalities[name].resample(dict(p), transform) for name, p in priors.items()}
        if then is not None:
            moved = {name: then(name, p) for name, p in moved.items()}
        view["priors"] = {name: {k: v.to(device) for k, v in p.items()} for name, p in moved.items()}
    return view


@dataclass
class FrameOutputs:
    """One frame's outputs, mapped back (numpy).

    Attributes:
        points: (H, W, 3) float64 points in the output frame (``world``: the first camera, or the
            world a prior fixed).
        points_self: (H, W, 3) float32 points in the frame's own camera.
        conf: (H, W) confidence of ``points`` (>= 1).
        conf_self: (H, W) confidence of ``points_self``.
        depth: (H, W) float32 depth (z of ``points_self``), model-input pixels.
        c2w: (4, 4) float64 camera-to-output-frame pose.
        K: (3, 3) intrinsics at the model input; ``K_input`` the same in input-image pixels.
        K_source: ``"prior"`` (a prior gave it), ``"estimated"`` (fitted to ``points_self``) or
            ``"none"`` (not asked for).
    """

    points: np.ndarray
    points_self: np.ndarray
    conf: np.ndarray
    conf_self: np.ndarray
    depth: np.ndarray
    c2w: np.ndarray
    K: np.ndarray | None
    K_input: np.ndarray | None
    K_source: str


def map_outputs(
    out: Mapping[str, Tensor],
    transform: ImageTransform,
    world: np.ndarray | None = None,
    K: np.ndarray | None = None,
    points_from: str = "cross",
    sample: int = 0,
    estimate_K: bool = True,
    scale: float = 1.0,
) -> FrameOutputs:
    """Model outputs of one view -> :class:`FrameOutputs` of one sample.

    Args:
        out: The model's per-view output dict (batched).
        transform: The transform the view was built with (K is mapped back through it).
        world: (4, 4) the first camera's pose in the output world (from a prior's
            ``world_from_first``), or None to stay in the first camera's frame.
        K: (3, 3) intrinsics in the *input* image's pixels when a prior gave them (mapped to the
            model input through ``transform``); else estimated from the self-view points
            (principal point at the image centre).
        points_from: ``"cross"`` = ``pts3d_in_other_view`` (official demo); ``"depth"`` = the
            self-view points moved by the predicted pose.
        sample: Which sample of the batch.
        estimate_K: Fit K to the self-view points when no ``K`` is given (False: ``K`` and
            ``K_input`` are None, ``K_source`` ``"none"``; saves the fit when only points and poses
            are needed).
        scale: Multiply every metric output (points, depth, the pose's translation) before
            ``world`` is applied: a chained segment's scale (:mod:`gcut3r.inference.segments`).
    """
    pts_self = out["pts3d_in_self_view"][sample].float().cpu().numpy()
    conf_self = out["conf_self"][sample].float().cpu().numpy()
    c2w = pose_encoding_to_c2w(out["camera_pose"][sample].double().cpu()).numpy().copy()  # no tensor kept alive
    if points_from == "cross":
        pts = out["pts3d_in_other_view"][sample].double().cpu().numpy()
        conf = out["conf"][sample].float().cpu().numpy()
    else:
        pts = apply_rigid_np(c2w, pts_self.astype(np.float64))
        conf = conf_self
    if scale != 1.0:
        pts_self, pts = (pts_self * scale).astype(np.float32), pts * scale
        c2w[:3, 3] *= scale
    if world is not None:
        c2w = world @ c2w
        pts = apply_rigid_np(world, pts)
    h, w = pts_self.shape[:2]
    if K is not None:
        K_input, source = np.asarray(K, np.float64), "prior"
        K_model = transform.intrinsics(K_input)
    elif not estimate_K:
        K_model = K_input = None
        source = "none"
    else:
        f = estimate_focal(pts_self)
        K_model = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
        K_input, source = transform.intrinsics_to_input(K_model), "estimated"
    return FrameOutputs(
        points=pts,
        points_self=pts_self,
        conf=conf,
        conf_self=conf_self,
        depth=pts_self[..., 2].astype(np.float32),
        c2w=c2w,
        K=K_model,
        K_input=K_input,
        K_source=source,
    )
