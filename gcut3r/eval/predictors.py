"""Predictors: what turns :class:`SequenceInputs` into per-view outputs (numpy, the model's keys).

* :class:`ModelPredictor` runs CUT3R / G-CUT3R (the official ``forward`` path: batched encoding,
  recurrent decoding).
* :class:`OraclePredictor` returns the ground truth in the model's output format (optionally
  moved by a similarity / scaled): the protocol tests feed it to check that perfect predictions
  score zero error and known perturbations score what they should.

Outputs per view: ``pts3d_in_self_view`` (H, W, 3), ``pts3d_in_other_view`` (H, W, 3) in the first
view's camera frame, ``c2w`` (4, 4) camera-to-first-camera, ``conf`` (H, W) (of the cross-view
points; the model predictor also gives ``conf_self``).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import torch

from gcut3r.backbone.model import CUT3R
from gcut3r.eval.inputs import SequenceInputs
from gcut3r.geometry.camera import unproject_depth_np
from gcut3r.inference.segments import chain_segment, check_segments, segment_starts
from gcut3r.inference.views import map_outputs


class Predictor(Protocol):
    def __call__(self, inputs: SequenceInputs) -> list[dict[str, np.ndarray]]: ...


class ModelPredictor:
    """Runs ``model`` on a sequence with ``forward_sequence(mode="batched")`` under inference mode.

    Args:
        model: CUT3R or G-CUT3R in eval mode.
        amp: None (float32, as the official evaluation), ``"bf16"`` or ``"fp16"``.
        reset_every: A fresh state every this many frames, as ``gcut3r reconstruct --reset-every``:
            segments [0, N), [N - K, 2N), ... re-read the previous segment's last K frames first and
            are chained through them (:mod:`gcut3r.inference.segments`); None: one run.
        reset_overlap: K, the frames consecutive segments share (1: rigid through one frame).
    """

    def __init__(
        self, model: CUT3R, amp: str | None = None, reset_every: int | None = None, reset_overlap: int = 1
    ) -> None:
        self.model = model.eval()
        self.amp = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(amp or "")
        check_segments(reset_every, reset_overlap)
        self.reset_every, self.reset_overlap = reset_every, reset_overlap

    def _run(self, views: list[dict]) -> list[dict]:
        dev = self.model.device
        with (
            torch.inference_mode(),
            torch.autocast(dev.type, dtype=self.amp, enabled=self.amp is not None),
        ):
            return self.model.forward_sequence(views, mode="batched")

    def __call__(self, inputs: SequenceInputs) -> list[dict[str, np.ndarray]]:
        views, frames = inputs.views, []
        for read, start, end in segment_starts(len(views), self.reset_every, self.reset_overlap):
            outs = self._run(views[read:end])
            world, scale = None, 1.0
            if start:  # chained through the re-read frames [read, start)
                again = [map_outputs(o, inputs.transform, estimate_K=False) for o in outs[: start - read]]
                world, scale = chain_segment(
                    [f.c2w for f in frames[read:start]],
                    [f.c2w for f in again],
                    [f.depth for f in frames[read:start]],
                    [f.depth for f in again],
                )
            frames += [
                map_outputs(o, inputs.transform, world, estimate_K=False, scale=scale) for o in outs[start - read :]
            ]
        return [
            {
                "pts3d_in_self_view": f.points_self,
                "pts3d_in_other_view": f.points.astype(np.float32),
                "c2w": f.c2w,
                "conf": f.conf,
                "conf_self": f.conf_self,
            }
            for f in frames
        ]


class OraclePredictor:
    """Ground truth as the prediction, optionally perturbed.

    Args:
        scale: Multiply every point and translation (a global scale error).
        similarity: (4, 4) rigid transform applied to the first-camera frame (a gauge change).
        depth_noise: Relative std of multiplicative noise on the depths (seeded).
    """

    def __init__(self, scale: float = 1.0, similarity: np.ndarray | None = None, depth_noise: float = 0.0) -> None:
        self.scale, self.similarity, self.depth_noise = scale, similarity, depth_noise

    def __call__(self, inputs: SequenceInputs) -> list[dict[str, np.ndarray]]:
        if inputs.depth is None or inputs.K is None or inputs.c2w[0] is None:
            raise ValueError("the oracle needs GT depth and intrinsics for every frame and the first frame's pose")
        rng = np.random.default_rng(0)
        first = np.linalg.inv(inputs.c2w[0])
        S = self.similarity if self.similarity is not None else np.eye(4)
        out = []
        for d, K, T in zip(inputs.depth, inputs.K, inputs.c2w, strict=True):
            h, w = d.shape
            dn = d * (1 + self.depth_noise * rng.standard_normal(d.shape)) if self.depth_noise else d
            cam = unproject_depth_np(dn, K)
            rel = S @ first @ (T if T is not None else inputs.c2w[0])  # frames without GT pose: any pose
            other = cam @ rel[:3, :3].T + rel[:3, 3]
            c2w = rel.copy()
            c2w[:3, 3] *= self.scale
            out.append(
                {
                    "pts3d_in_self_view": (cam * self.scale).astype(np.float32),
                    "pts3d_in_other_view": (other * self.scale).astype(np.float32),
                    "c2w": c2w,
                    "conf": np.ones((h, w), np.float32),
                }
            )
        return out
