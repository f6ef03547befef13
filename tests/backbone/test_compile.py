"""The compiled fast path (``model.compile_blocks()``): outputs within 1e-4 of eager mode, with
priors present, absent and mixed per view; names and checkpoints unchanged."""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "train"))
from prior_views import guided_tiny, training_views

from gcut3r.backbone.compile import compile_blocks, is_compiled
from gcut3r.errors import ConfigError

TOL = 1e-4


def _outputs(model, views) -> list[dict[str, torch.Tensor]]:
    with torch.no_grad():
        return model.forward_sequence(views, mode="batched")


def _max_diff(a: list[dict], b: list[dict]) -> float:
    return max(float((x[k] - y[k]).abs().max()) for x, y in zip(a, b, strict=True) for k in x)


@pytest.mark.slow  # compiles every block type twice on the CPU (~1-2 min)
def test_compiled_blocks_give_the_eager_outputs():
    torch.manual_seed(0)
    eager = guided_tiny().eval()
    fast = copy.deepcopy(eager)
    names = compile_blocks(fast)
    assert is_compiled(fast) and not is_compiled(eager)
    assert any(n.startswith("enc_blocks.") for n in names) and any(n.startswith("dec_blocks_state.") for n in names)
    assert any(n.startswith("guidance.") for n in names)  # the prior encoders too
    assert list(fast.state_dict()) == list(eager.state_dict())  # checkpoints load either way
    assert compile_blocks(fast) == []  # compiled once
    views = training_views(eager, batch=2, views=3)
    for v in views:
        v.pop("reset", None)
    ref, got = _outputs(eager, views), _outputs(fast, views)
    assert _max_diff(ref, got) < TOL
    # a second resolution (another token count) and no priors at all: still the eager outputs
    plain = [{"img": torch.rand(1, 3, 64, 96) * 2 - 1, "true_shape": torch.tensor([[64, 96]])} for _ in range(2)]
    assert _max_diff(_outputs(eager, plain), _outputs(fast, plain)) < TOL
    with pytest.raises(ConfigError, match="compile mode"):
        compile_blocks(eager, mode="fastest")


@pytest.mark.slow  # compiles forward and backward graphs (~2 min on the CPU)
def test_a_compiled_training_step_gives_the_eager_gradients():
    """One training forward + backward (encoder frozen, as the recipes): the same loss and the
    same gradients of every trainable parameter, within 1e-4 of the largest gradient."""
    from gcut3r.train.freeze import apply_freeze

    torch.manual_seed(0)
    eager = guided_tiny().train()
    apply_freeze(eager, "encoder", (), ())
    fast = copy.deepcopy(eager)
    compile_blocks(fast)
    views = training_views(eager, batch=2, views=3)
    grads = []
    for model in (eager, fast):
        outs = model.forward_sequence(views, mode="batched")
        loss = sum(o["pts3d_in_self_view"].square().mean() + o["camera_pose"].square().mean() for o in outs)
        loss.backward()
        grads.append({n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None})
    assert grads[0].keys() == grads[1].keys() and len(grads[0]) > 10
    scale = max(float(g.abs().max()) for g in grads[0].values())
    worst = max(float((grads[0][n] - grads[1][n]).abs().max()) for n in grads[0])
    assert worst < TOL * max(scale, 1.0), (worst, scale)
