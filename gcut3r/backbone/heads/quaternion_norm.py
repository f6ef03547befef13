"""The pose head's raw quaternion norm, and an output-preserving rescale of it.

The pose head's last linear layer emits 7 raw numbers ``[t (3), q (4)]``; the pose is built from
``q / |q|`` (:func:`gcut3r.backbone.postprocess.pose_from_raw`), so multiplying the four quaternion
rows of that layer (weight and bias) by any c > 0 changes no output. It does change training: the
gradient reaching the raw quaternion is orthogonal to q and scaled by 1 / |q|, and every such
step lengthens q. A head that cannot yet tell the rotation (early training, or a model that does
not see camera motion) drifts to the mean rotation with a growing |q| (the shipped demo base:
|q| ~ 15, so rotations learn ~15x slower than at |q| = 1 and a short fine-tune cannot move them).
:func:`rescale_quaternion` undoes that growth without changing the model's function.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

#: Rows of the pose head's last layer that produce the raw quaternion.
QUATERNION_ROWS = slice(3, 7)


def last_pose_layer(model: nn.Module) -> nn.Linear:
    """The linear layer that emits the raw pose ``[t, q]`` (7 outputs) of a (G-)CUT3R model."""
    layer = model.downstream_head.pose_head.mlp.fc2
    if not isinstance(layer, nn.Linear) or layer.out_features != 7:
        raise TypeError(f"expected the pose head's last layer to be Linear(..., 7), got {layer}")
    return layer


def raw_quaternion_norm(raw_pose: Tensor) -> Tensor:
    """raw_pose (..., 7) -> (...) the norm of its raw quaternion (entries 3:7), before normalising."""
    return raw_pose[..., QUATERNION_ROWS].norm(dim=-1)


@torch.no_grad()
def rescale_quaternion(layer: nn.Linear, factor: float, optimizer: torch.optim.Optimizer | None = None) -> None:
    """Multiply the quaternion rows of the pose head's last ``layer`` by ``factor`` > 0 in place;
    every output of the model stays the same (up to float rounding).

    The gradients of those rows scale by 1 / ``factor`` (the loss reads q / |q|); with
    ``optimizer`` (Adam / AdamW) their moment estimates are rescaled to match (first moment by
    1 / ``factor``, second by 1 / ``factor**2``), so that the next updates are what they would be
    had training reached these weights itself.
    """
    if not factor > 0:
        raise ValueError(f"factor must be > 0, got {factor}")
    for param in (layer.weight, layer.bias):
        if param is None:
            continue
        param[QUATERNION_ROWS] *= factor
        state = optimizer.state.get(param, {}) if optimizer is not None else {}
        if "exp_avg" in state:
            state["exp_avg"][QUATERNION_ROWS] /= factor
        if "exp_avg_sq" in state:
            state["exp_avg_sq"][QUATERNION_ROWS] /= factor**2
