"""The pose head's raw quaternion norm: an output-preserving rescale that restores the rotation's
gradient, and the training option that applies it."""

from __future__ import annotations

import pytest
import torch
from fit_helpers import fit

from gcut3r.backbone.factory import create_model
from gcut3r.backbone.heads.quaternion_norm import last_pose_layer, raw_quaternion_norm, rescale_quaternion
from gcut3r.errors import ConfigError
from gcut3r.train.module import GCUT3RModule


def _views(b: int = 2, v: int = 3, h: int = 32, w: int = 48) -> list[dict]:
    g = torch.Generator().manual_seed(0)
    return [
        {
            "img": torch.rand(b, 3, h, w, generator=g) * 2 - 1,
            "true_shape": torch.tensor([[h, w]] * b),
            "idx": i,
            "instance": [str(i)] * b,
        }
        for i in range(v)
    ]


def _blown_up(factor: float = 15.0) -> torch.nn.Module:
    """A tiny CUT3R whose raw quaternion is ``factor`` times longer (the same function)."""
    torch.manual_seed(0)
    model = create_model("cut3r_tiny_dpt").eval()
    rescale_quaternion(last_pose_layer(model), factor)
    return model


def test_rescaling_the_quaternion_changes_no_output():
    model = _blown_up()
    views = _views()
    with torch.no_grad():
        before = model(views)
        raws = []
        hook = last_pose_layer(model).register_forward_hook(lambda m, i, o: raws.append(o))
        model(views)
        hook.remove()
        norm_before = float(torch.cat([raw_quaternion_norm(r) for r in raws]).mean())
        rescale_quaternion(last_pose_layer(model), 1 / norm_before)
        after = model(views)
    for x, y in zip(before, after, strict=True):
        for key in x:
            if torch.is_tensor(x[key]) and x[key].is_floating_point():
                torch.testing.assert_close(x[key], y[key], rtol=1e-5, atol=1e-6, msg=key)
    assert norm_before > 5  # the blown-up head of _blown_up


def test_a_long_raw_quaternion_starves_the_rotation_gradient_and_the_rescale_restores_it():
    grads = {}
    for factor in (1.0, 15.0):
        model = _blown_up(factor).train()
        preds = model(_views())
        quat = torch.stack([p["camera_pose"][:, 3:] for p in preds[1:]])
        quat.sum().backward()  # any loss of the normalised quaternion
        layer = last_pose_layer(model)
        grads[factor] = float(layer.weight.grad[3:7].norm())
    assert grads[15.0] < grads[1.0] / 10  # gradient ~ 1 / |q|


def test_adam_moments_follow_the_rescale():
    layer = torch.nn.Linear(4, 7)
    opt = torch.optim.AdamW(layer.parameters(), lr=1e-3)
    layer(torch.ones(2, 4)).sum().backward()
    opt.step()
    m, v = opt.state[layer.weight]["exp_avg"].clone(), opt.state[layer.weight]["exp_avg_sq"].clone()
    rescale_quaternion(layer, 0.5, opt)
    torch.testing.assert_close(opt.state[layer.weight]["exp_avg"][3:7], m[3:7] * 2)
    torch.testing.assert_close(opt.state[layer.weight]["exp_avg_sq"][3:7], v[3:7] * 4)
    torch.testing.assert_close(opt.state[layer.weight]["exp_avg"][:3], m[:3])  # translation rows untouched
    with pytest.raises(ValueError, match="factor"):
        rescale_quaternion(layer, 0.0)


def test_the_training_option_keeps_the_norm_bounded_and_logs_it(tmp_path):
    start = tmp_path / "blown.pth"
    from gcut3r.checkpoint import save_model

    save_model(_blown_up(), start)
    common = (f"--model.init_args.init_checkpoint={start}", "--model.init_args.guidance=null")
    common += ("--model.init_args.val_prior_sets=[none]", "--trainer.max_steps=3")
    off = fit(tmp_path / "off", *common)
    on = fit(tmp_path / "on", *common, "--model.init_args.quaternion_norm_max=2")
    assert float(off.trainer.logged_metrics["train/raw_quaternion_norm"]) > 5  # official training: stays long
    assert float(on.trainer.logged_metrics["train/raw_quaternion_norm"]) < 2.5  # rescaled after step 1
    layer_on, layer_off = last_pose_layer(on.model.model), last_pose_layer(off.model.model)
    assert float(layer_on.weight[3:7].norm()) < float(layer_off.weight[3:7].norm()) / 3
    assert on.model.hparams["quaternion_norm_max"] == 2


def test_the_training_option_refuses_a_bound_below_one():
    with pytest.raises(ConfigError, match="quaternion_norm_max"):
        GCUT3RModule(preset="cut3r_tiny_dpt", quaternion_norm_max=0.5)
