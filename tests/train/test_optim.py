"""AdamW parameter groups and the warm-up + cosine schedule."""

from __future__ import annotations

import itertools
import math

import pytest
from prior_views import guided_tiny

from gcut3r.train.optim import OptimConfig, build_optimizer, param_groups, warmup_cosine


def test_no_decay_on_biases_and_1d_parameters():
    model = guided_tiny()
    decay, no_decay = param_groups(model, 0.05)
    names = {id(p): n for n, p in model.named_parameters()}
    assert decay["weight_decay"] == 0.05 and no_decay["weight_decay"] == 0.0
    assert all(p.ndim >= 2 and not names[id(p)].endswith(".bias") for p in decay["params"])
    assert any(names[id(p)].endswith("norm1.weight") for p in no_decay["params"])
    assert len(decay["params"]) + len(no_decay["params"]) == len(list(model.parameters()))


def test_schedule_warmup_then_cosine_to_min():
    lr, min_lr, total, warm = 1e-5, 1e-6, 100, 10
    f = [warmup_cosine(s, total, warm, lr, min_lr) * lr for s in range(total)]
    assert f[0] == pytest.approx(lr / warm) and f[9] == pytest.approx(lr)
    assert f[10] == pytest.approx(lr) and f[-1] == pytest.approx(min_lr, rel=0.01)
    assert all(a >= b for a, b in itertools.pairwise(f[10:]))
    mid = 10 + 45
    assert f[mid] == pytest.approx(min_lr + (lr - min_lr) * 0.5 * (1 + math.cos(math.pi * 0.5)))


def test_optimizer_uses_the_paper_betas_and_refuses_an_all_frozen_model():
    model = guided_tiny()
    opt, _ = build_optimizer(model, OptimConfig(), 100)
    assert opt.defaults["betas"] == (0.9, 0.95) and opt.defaults["lr"] == 1e-5
    for p in model.parameters():
        p.requires_grad_(False)
    with pytest.raises(ValueError, match="no trainable parameters"):
        build_optimizer(model, OptimConfig(), 100)


def test_guidance_lr_scale_gives_the_guidance_its_own_rate():
    import gcut3r
    from gcut3r.errors import ConfigError
    from gcut3r.train.optim import OptimConfig, build_optimizer
    from modalities import PAPER

    guidance = gcut3r.GuidanceConfig(PAPER, num_heads=2, encoder_depth=1, taps=(0,))
    model = gcut3r.GCUT3R(gcut3r.get_preset("cut3r_tiny_dpt"), guidance)
    one, _ = build_optimizer(model, OptimConfig(lr=1e-4, warmup=1), 10)
    assert len(one.param_groups) == 2 and {g["lr"] for g in one.param_groups} == {1e-4}
    opt, sched = build_optimizer(model, OptimConfig(lr=1e-4, min_lr=1e-5, warmup=1, guidance_lr_scale=30.0), 10)
    guided = {id(p) for n, p in model.named_parameters() if n.startswith("guidance.")}
    for group in opt.param_groups:
        ids = {id(p) for p in group["params"]}
        assert ids <= guided or not ids & guided  # never mixed
        assert group["lr"] == pytest.approx(3e-3 if ids and ids <= guided else 1e-4)
    assert sum(len(g["params"]) for g in opt.param_groups) == sum(1 for _ in model.parameters())
    for _ in range(10):
        opt.step()
        sched.step()
    assert sorted({round(g["lr"], 9) for g in opt.param_groups}) == [1e-5, 3e-4]  # min_lr scaled too
    with pytest.raises(ConfigError, match="guidance_lr_scale must be > 0"):
        OptimConfig(guidance_lr_scale=0)


@pytest.mark.parametrize("implementation", ["fused", "foreach", "auto"])
def test_adamw_kernels_take_the_reference_step(implementation):
    """Three AdamW steps with the same gradients: every kernel ends where the one-parameter-at-a-time
    reference does (float32 rounding only), and "auto" picks fused for CPU float32 parameters."""
    import torch

    from gcut3r.errors import ConfigError

    torch.manual_seed(0)
    ref, other = guided_tiny(), guided_tiny()
    other.load_state_dict(ref.state_dict())
    start = {n: p.detach().clone() for n, p in ref.named_parameters()}
    grads = {n: torch.randn_like(p) for n, p in ref.named_parameters()}
    opts = []
    for model, impl in ((ref, "for-loop"), (other, implementation)):
        opt, _ = build_optimizer(model, OptimConfig(lr=1e-3, warmup=1, implementation=impl), 10)
        for _ in range(3):
            for n, p in model.named_parameters():
                p.grad = grads[n].clone()
            opt.step()
        opts.append(opt)
    expected = {"fused": (True, None), "foreach": (None, True), "auto": (True, None)}[implementation]
    assert (opts[1].defaults["fused"], opts[1].defaults["foreach"]) == expected
    assert opts[0].defaults["foreach"] is False
    for (n, a), b in zip(ref.named_parameters(), other.parameters(), strict=True):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-7, msg=n)
        assert float((a.detach() - start[n]).abs().max()) > 1e-4, n  # lr 1e-3, 3 steps: every tensor moved
    with pytest.raises(ConfigError, match=r"optim\.implementation must be one of"):
        OptimConfig(implementation="apex")
