"""Per-view training dictionaries, the input of the model, the loss and the prior simulation.

Letter legend: V views, H x W pixels. Keys follow the official CUT3R training batches:

============== ================ ===========================================================
key            shape / dtype    meaning
============== ================ ===========================================================
img            (3, H, W) f32    RGB in [-1, 1]
depthmap       (H, W) f32       metres along the camera z axis, 0 = invalid
camera_pose    (4, 4) f32       camera-to-world, OpenCV axes, metres
camera_intrinsics (3, 3) f32    pixels
pts3d          (H, W, 3) f32    world points of the depth map (0 where invalid)
valid_mask     (H, W) bool      depth > 0 and finite
sky_mask       (H, W) bool      sky pixels (no surface)
true_shape     (2,) i32         (H, W)
img_mask, ray_mask, reset  bool  which of image / ray map the model gets; reset False
ray_map        (H, W, 6) f32    only with ray-map views: :func:`gcut3r.geometry.ray_map_np`
                                relative to the first view
is_metric, is_video, camera_only, depth_only, single_view  bool  clip flags
dataset, label, instance   str   provenance
============== ================ ===========================================================

The data loader's default collation stacks these into the batched views (leading B).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from gcut3r.geometry import depth_to_world_np, ray_map_np, relative_pose_np, to_model_image_tensor

#: The official loaders' probabilities of (image only, ray map only, both) for the views after
#: the first of a metric clip (``get_img_and_ray_masks``).
OFFICIAL_RAY_MAP_VIEWS = (0.8, 0.15, 0.05)


def draw_view_inputs(
    num_views: int, is_metric: bool, probs: Sequence[float] | None, rng: np.random.Generator
) -> list[tuple[bool, bool]]:
    """(img_mask, ray_mask) per view: the first view and every view of a non-metric clip get the
    image only; the others image only / ray map only / both with ``probs`` (three probabilities
    summing to 1). ``probs`` None: images only, and ``rng`` is not used."""
    if probs is None:
        return [(True, False)] * num_views
    out = [(True, False)]
    for _ in range(1, num_views):
        x = rng.random()
        out.append(
            (True, False)
            if not is_metric or x < probs[0]
            else (False, True)
            if x < probs[0] + probs[1]
            else (True, True)
        )
    return out


def depth_to_world(depth: np.ndarray, K: np.ndarray, c2w: np.ndarray) -> np.ndarray:
    """World points (H, W, 3) float32 of a depth map (H, W) with intrinsics K and camera-to-world
    pose, 0 where the depth is invalid (:func:`gcut3r.geometry.depth_to_world_np`)."""
    return depth_to_world_np(depth, K, c2w).astype(np.float32) * (depth > 0)[..., None]


def make_views(
    images: np.ndarray,
    depth: np.ndarray,
    intrinsics: np.ndarray,
    c2w: np.ndarray,
    sky: np.ndarray | None = None,
    *,
    is_metric: bool = True,
    is_video: bool = True,
    dataset: str = "",
    label: str = "",
    instances: Sequence[str] | None = None,
    inputs: Sequence[tuple[bool, bool]] | None = None,
) -> list[dict[str, Tensor | str]]:
    """Training views from arrays of one clip.

    Args:
        images: (V, H, W, 3) uint8 RGB.
        depth: (V, H, W) float metres (0 / NaN / negative = invalid).
        intrinsics: (V, 3, 3) pixels.
        c2w: (V, 4, 4) camera-to-world.
        sky: (V, H, W) bool, or None.
        is_metric: Whether depth and poses are in metres (else up to a common scale).
        is_video: Ordered frames.
        dataset, label: Names carried along.
        instances: Per-view frame names.
        inputs: (img_mask, ray_mask) per view (:func:`draw_view_inputs`); given, every view also
            carries its ``ray_map`` relative to the first view. None: images only, no ray maps.
    """
    views: list[dict[str, Tensor | str]] = []
    n, h, w = depth.shape
    for i in range(n):
        d = np.nan_to_num(depth[i].astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        d = np.where(d > 0, d, 0.0).astype(np.float32)
        pts = depth_to_world(d, intrinsics[i].astype(np.float64), c2w[i].astype(np.float64))
        img = to_model_image_tensor(images[i])
        sky_i = np.zeros((h, w), dtype=bool) if sky is None else sky[i].astype(bool)
        views.append(
            {
                "img": img,
                "depthmap": torch.from_numpy(d),
                "camera_pose": torch.from_numpy(c2w[i].astype(np.float32)),
                "camera_intrinsics": torch.from_numpy(intrinsics[i].astype(np.float32)),
                "pts3d": torch.from_numpy(pts),
                "valid_mask": torch.from_numpy(d > 0),
                "sky_mask": torch.from_numpy(sky_i & ~(d > 0)),
                "true_shape": torch.tensor([h, w], dtype=torch.int32),
                "img_mask": torch.tensor(True if inputs is None else inputs[i][0]),
                "ray_mask": torch.tensor(False if inputs is None else inputs[i][1]),
                "reset": torch.tensor(False),
                "is_metric": torch.tensor(is_metric),
                "is_video": torch.tensor(is_video),
                "camera_only": torch.tensor(False),
                "depth_only": torch.tensor(False),
                "single_view": torch.tensor(n == 1),
                "dataset": dataset,
                "label": label,
                "instance": instances[i] if instances is not None else str(i),
            }
        )
        if inputs is not None:
            rel = relative_pose_np(c2w[i].astype(np.float64), c2w[0].astype(np.float64))
            views[-1]["ray_map"] = torch.from_numpy(ray_map_np(intrinsics[i], rel, h, w))
    return views
