"""The TTT3R state update (training-free, per-token rate): equal to a hand computation on small
tensors, rate 1 on the first view, and the default CUT3R rule untouched."""

from __future__ import annotations

import pytest
import torch

import gcut3r
from gcut3r.backbone.state import RecurrentState
from gcut3r.errors import ConfigError
from gcut3r.layers.attention import CrossAttention
from gcut3r.layers.rope import RoPE2D


def test_the_recorded_logit_mean_is_the_mean_of_the_full_logits():
    torch.manual_seed(0)
    att = CrossAttention(8, 2, rope=RoPE2D(100.0))
    q_in, kv = torch.randn(2, 3, 8), torch.randn(2, 5, 8)
    qpos = torch.randint(0, 4, (2, 3, 2))
    kpos = torch.randint(0, 4, (2, 5, 2))
    att.record_logits = True
    att(q_in, kv, kv, qpos, kpos)
    q = att.rope(att.projq(q_in).view(2, 3, 2, 4).transpose(1, 2), qpos)
    k = att.rope(att.projk(kv).view(2, 5, 2, 4).transpose(1, 2), kpos)
    full = q @ k.transpose(-1, -2) * 4**-0.5  # (B, H, N, M) pre-softmax logits
    torch.testing.assert_close(att.logit_mean, full.mean(dim=(1, 3)))


def test_the_rate_blends_old_and_new_state_per_token():
    old = torch.randn(2, 4, 3)
    state = RecurrentState(old, None, torch.zeros(2, 1, 6), old.clone(), torch.zeros(2, 1, 6), 1)
    new = torch.randn(2, 4, 3)
    rate = torch.rand(2, 4)
    out = state.updated(new, torch.ones(2, 1, 6), torch.tensor([True, False]), torch.tensor([False, False]), rate=rate)
    torch.testing.assert_close(out.state_feat[0], rate[0, :, None] * new[0] + (1 - rate[0, :, None]) * old[0])
    torch.testing.assert_close(out.state_feat[1], old[1])  # a view that does not update the state


def test_a_sample_reset_inside_a_batch_starts_fresh_with_rate_one():
    old, init = torch.randn(2, 4, 3), torch.randn(2, 4, 3)
    mem = torch.zeros(2, 1, 6)
    state = RecurrentState(old, None, mem, init, mem.clone(), 3, fresh=torch.tensor([True, False]))
    new, rate = torch.randn(2, 4, 3), torch.rand(2, 4)
    yes, no = torch.tensor([True, True]), torch.tensor([False, False])
    out = state.updated(new, mem, yes, no, rate=rate)
    torch.testing.assert_close(out.state_feat[0], new[0], rtol=0, atol=0)  # fresh: the decoder output as it is
    torch.testing.assert_close(out.state_feat[1], rate[1, :, None] * new[1] + (1 - rate[1, :, None]) * old[1])
    assert out.fresh.tolist() == [False, False]
    # a reset marks the sample fresh again; a view that does not update keeps it fresh
    after = out.updated(new, mem, yes, torch.tensor([False, True]), rate=rate)
    assert after.fresh.tolist() == [False, True]
    kept = after.updated(new, mem, torch.tensor([True, False]), no, rate=rate)
    assert kept.fresh.tolist() == [False, True]
    # without a mask, a state is fresh exactly on its first view
    assert RecurrentState(old, None, mem, init, mem, 0).fresh_mask().tolist() == [True, True]
    assert RecurrentState(old, None, mem, init, mem, 2).fresh_mask().tolist() == [False, False]


def test_ttt3r_after_a_per_sample_reset_matches_the_cut3r_rule_for_that_sample():
    torch.manual_seed(0)
    model = gcut3r.create_model("cut3r_tiny_dpt").eval()
    torch.manual_seed(2)
    views = [{"img": torch.rand(2, 3, 64, 64) * 2 - 1, "true_shape": torch.tensor([[64, 64]] * 2)} for _ in range(3)]
    views[1]["reset"] = torch.tensor([True, False])  # sample 0 starts over after view 1
    states = {}
    with torch.no_grad():
        for rule in ("cut3r", "ttt3r"):
            model.set_state_update(rule)
            _, trail = model(views, return_state=True)
            states[rule] = trail[-1]
    cut, ttt = states["cut3r"].state_feat, states["ttt3r"].state_feat
    # sample 0 was fresh at view 2: rate 1, the same state as CUT3R's; sample 1 was blended
    torch.testing.assert_close(ttt[0], cut[0], rtol=0, atol=0)
    assert (ttt[1] - cut[1]).abs().max() > 1e-4


def _views(n=3):
    torch.manual_seed(1)
    return [{"img": torch.randn(1, 3, 64, 64), "true_shape": torch.tensor([[64, 64]])} for _ in range(n)]


def test_ttt3r_in_the_model_first_view_unchanged_then_the_rate():
    torch.manual_seed(0)
    model = gcut3r.create_model("cut3r_tiny_dpt").eval()
    assert model.state_update == "cut3r"
    views = _views()
    with torch.no_grad():
        _, s1 = model.step(views[0])
        base_out, base = model.step(views[1], s1)  # the CUT3R rule: the decoder output replaces the state
        model.set_state_update("ttt3r")
        _, t1 = model.step(views[0])
        torch.testing.assert_close(t1.state_feat, s1.state_feat, rtol=0, atol=0)  # rate 1 on the first view
        seen = []  # each state-decoder block's logit mean, as it is recorded
        hooks = [
            blk.cross_attn.register_forward_hook(lambda mod, args, out: seen.append(mod.logit_mean.clone()))
            for blk in model.dec_blocks_state
        ]
        out, t2 = model.step(views[1], t1)
        for h in hooks:
            h.remove()
        # the same decoder output (the rule acts after decoding), blended with the recorded rate
        torch.testing.assert_close(out["pts3d_in_self_view"], base_out["pts3d_in_self_view"], rtol=0, atol=0)
    diff = (t2.state_feat - base.state_feat).abs().max()
    assert diff > 0  # the rate is not 1 everywhere
    # t2 = b * S_new + (1 - b) * S_1 with S_new = base (CUT3R's replaced state): solve for b per token
    num = ((t2.state_feat - s1.state_feat) * (base.state_feat - s1.state_feat)).sum(-1)
    den = ((base.state_feat - s1.state_feat) ** 2).sum(-1)
    b = num / den
    assert ((b > 0) & (b < 1)).all()
    # the rate is sigmoid of the mean over every state-decoder block of the recorded means
    assert len(seen) == len(model.dec_blocks_state)
    expected = torch.sigmoid(torch.stack(seen).mean(0))
    torch.testing.assert_close(b, expected, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(
        t2.state_feat, expected[..., None] * base.state_feat + (1 - expected[..., None]) * s1.state_feat
    )
    with pytest.raises(ConfigError, match="ttt3r"):
        model.set_state_update("mamba")
