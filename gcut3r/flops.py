"""Parameter counts and FLOPs per frame of CUT3R / G-CUT3R, by part.

FLOPs are counted the way ``torch.utils.flop_counter`` counts them (2 per multiply-add of
matrix products, convolutions and attention; element-wise work, normalisation and interpolation
excluded) for one steady-state frame: a view i > 0 of a sequence (pose token read from the pose
memory, memory and state updated), image tokens only, every listed prior present. The
per-sequence set-up (projecting the initial state) is not included. The numbers come from the
architecture alone (no forward pass), so large presets cost nothing to analyse;
``tests/test_flops.py`` checks them against a counted forward pass of the tiny presets.

Letter legend: N = h w image tokens, S state tokens, L pose-memory slots, E / D encoder / decoder
width.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import torch
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import flop_registry

from gcut3r.backbone.heads.dpt import DPTAdapter
from gcut3r.backbone.heads.dpt_head import DPTPts3dPoseHead
from gcut3r.backbone.model import CUT3R
from gcut3r.errors import ConfigError
from gcut3r.layers.block import Block
from gcut3r.layers.decoder_block import DecoderBlock
from gcut3r.layers.mlp import Mlp
from gcut3r.layers.modulation import ConditionModulationBlock


def _linear(m: nn.Linear, tokens: int) -> int:
    return 2 * m.in_features * m.out_features * tokens


def _conv(m: nn.Conv2d, h_out: int, w_out: int) -> int:
    kh, kw = m.kernel_size
    return 2 * m.in_channels * m.out_channels * kh * kw * h_out * w_out // m.groups


def _conv_transpose(m: nn.ConvTranspose2d, h_in: int, w_in: int) -> int:
    kh, kw = m.kernel_size
    return 2 * m.in_channels * m.out_channels * kh * kw * h_in * w_in


def _mlp(m: Mlp, tokens: int) -> int:
    return _linear(m.fc1, tokens) + _linear(m.fc2, tokens)


def _attention_products(n: int, m: int, dim: int) -> int:
    """QK^T and AV of n queries over m keys with total head width ``dim``."""
    return 4 * n * m * dim


def block_flops(blk: Block, n: int) -> int:
    """Pre-norm ViT block on n tokens."""
    dim = blk.attn.proj.in_features
    return _linear(blk.attn.qkv, n) + _linear(blk.attn.proj, n) + _mlp(blk.mlp, n) + _attention_products(n, n, dim)


def decoder_block_flops(blk: DecoderBlock, n: int, m: int) -> int:
    """Decoder block updating n tokens while reading m tokens."""
    dim = blk.attn.proj.in_features
    ca = blk.cross_attn
    own = blk.attn.qkv, blk.attn.proj, ca.projq, ca.proj
    return (
        sum(_linear(x, n) for x in own)
        + _linear(ca.projk, m)
        + _linear(ca.projv, m)
        + _mlp(blk.mlp, n)
        + _attention_products(n, n, dim)
        + _attention_products(n, m, dim)
    )


def modulation_block_flops(blk: ConditionModulationBlock, n: int) -> int:
    dim = blk.attn.proj.in_features
    cond = _linear(blk.norm1.mlp[1], 1) + _linear(blk.norm2.mlp[1], 1)
    return (
        cond + _linear(blk.attn.qkv, n) + _linear(blk.attn.proj, n) + _mlp(blk.mlp, n) + _attention_products(n, n, dim)
    )


def dpt_adapter_flops(a: DPTAdapter, h: int, w: int) -> int:
    """One DPT adapter on an h x w token grid."""
    ap = a.act_postprocess
    total = _conv(ap[0][0], h, w) + _conv_transpose(ap[0][1], h, w)
    total += _conv(ap[1][0], h, w) + _conv_transpose(ap[1][1], h, w)
    total += _conv(ap[2][0], h, w)
    h3, w3 = math.ceil(h / 2), math.ceil(w / 2)
    total += _conv(ap[3][0], h, w) + _conv(ap[3][1], h3, w3)
    s = a.scratch
    sizes = [(4 * h, 4 * w), (2 * h, 2 * w), (h, w), (h3, w3)]
    total += sum(_conv(s.layer_rn[i], *sizes[i]) for i in range(4))

    def rcu(unit, hh: int, ww: int) -> int:
        return _conv(unit.conv1, hh, ww) + _conv(unit.conv2, hh, ww)

    def fusion(block, hh: int, ww: int, skip: bool) -> int:
        return (
            (rcu(block.resConfUnit1, hh, ww) if skip else 0)
            + rcu(block.resConfUnit2, hh, ww)
            + _conv(block.out_conv, 2 * hh, 2 * ww)
        )

    total += fusion(s.refinenet4, h3, w3, skip=False)
    total += fusion(s.refinenet3, h, w, skip=True)
    total += fusion(s.refinenet2, 2 * h, 2 * w, skip=True)
    total += fusion(s.refinenet1, 4 * h, 4 * w, skip=True)
    head = a.head
    total += _conv(head[0], 8 * h, 8 * w) + _conv(head[2], 16 * h, 16 * w) + _conv(head[4], 16 * h, 16 * w)
    return total


def head_flops(model: CUT3R, h: int, w: int) -> int:
    head = model.downstream_head
    n = h * w
    total = _mlp(head.pose_head.mlp, 1) + sum(modulation_block_flops(b, n) for b in head.final_transform)
    if isinstance(head, DPTPts3dPoseHead):
        adapters = [head.dpt_self, head.dpt_cross] + ([head.dpt_rgb] if model.config.rgb_head else [])
        return total + sum(dpt_adapter_flops(a, h, w) for a in adapters)
    mlps = [head.proj, head.cross_proj] + ([head.rgb_proj] if model.config.rgb_head else [])
    return total + sum(_mlp(m, n) for m in mlps)


def frame_flops(model: CUT3R, height: int, width: int, priors: Iterable[str] = ()) -> dict[str, int]:
    """FLOPs of one steady-state frame by part.

    Args:
        model: A CUT3R or G-CUT3R (may live on the meta device).
        height, width: Image size in pixels (multiples of the patch size).
        priors: Modalities present for the frame (G-CUT3R only).

    Returns:
        {part: FLOPs}: ``image encoder``, ``decoders``, ``pose memory``, ``head`` and, with priors,
        ``guidance/<modality>`` and ``guidance/fusion``.
    """
    c = model.config
    p = c.patch_size
    h, w = height // p, width // p
    n, s, mem = h * w, c.state_size, c.local_mem_size
    out = {
        "image encoder": _conv(model.patch_embed.proj, h, w) + sum(block_flops(b, n) for b in model.enc_blocks),
        "decoders": _linear(model.decoder_embed, n)
        + sum(decoder_block_flops(b, n + 1, s) for b in model.dec_blocks)
        + sum(decoder_block_flops(b, s, n + 1) for b in model.dec_blocks_state),
        "pose memory": 2 * _linear(model.pose_retriever.proj_q, 1)
        + sum(decoder_block_flops(b, 1, mem) for b in model.pose_retriever.read_blocks)
        + sum(decoder_block_flops(b, mem, 1) for b in model.pose_retriever.write_blocks),
        "head": head_flops(model, h, w),
    }
    priors = list(priors)
    if priors:
        out.update(_guidance_flops(model, h, w, priors))
    return out


def _guidance_flops(model: CUT3R, h: int, w: int, priors: Sequence[str]) -> dict[str, int]:
    guidance = getattr(model, "guidance", None)
    if guidance is None:
        raise ConfigError("priors were given but the model has no guidance (use a G-CUT3R model)")
    unknown = [m for m in priors if m not in guidance.modalities]
    if unknown:
        raise ConfigError(f"the model has no modality {unknown}; it reads {list(guidance.modalities)}")
    cfg = guidance.config
    n = h * w
    taps = cfg.taps
    out: dict[str, int] = {}
    if cfg.fusion == "pow3r":
        fusion = 0
        present = frozenset(priors)
        for name in priors:
            emb = guidance.pow3r_embed[name]
            encode = guidance.modalities[name].encoding_flops(
                h * model.config.patch_size, w * model.config.patch_size, present
            )
            out[f"guidance/{name}"] = encode + _conv(emb.proj, h, w) + _linear(emb.fc, n)
            fusion += sum(
                _mlp(guidance.pow3r_inject[name][k], n) for k, t in enumerate(taps) if guidance._feeds(name, t)
            )
        out["guidance/fusion"] = fusion
        return out
    used_blocks = guidance.used_levels() - 1
    present = frozenset(priors)
    for name in priors:
        m = guidance.modalities[name]
        own = 0 if cfg.shared_encoder else sum(block_flops(b, n) for b in m.blocks[:used_blocks])
        encode = m.encoding_flops(h * model.config.patch_size, w * model.config.patch_size, present)
        pre = 0
        if m.pre_conv is not None:
            p = model.config.patch_size
            pre = _conv(m.pre_conv[0], h * p, w * p)
        out[f"guidance/{name}"] = encode + pre + _conv(m.stem, h, w) + own
    # the shared encoder encodes the sum of every present stem once: every tap gets a residual
    shared = cfg.shared_encoder
    fed = [k for k, t in enumerate(taps) if shared or any(guidance._feeds(m, t) for m in priors)]
    fusion = 0
    # one conv per tap and stream, or one per stream shared by every tap; the pooled streams act
    # on one token (the mean over N is element-wise work, not counted)
    for convs, tokens in ((guidance.zero_convs, n), *((c, 1) for c in _pooled_convs(guidance))):
        if len(convs):
            fusion += sum(_linear(convs[k % len(convs)], tokens) for k in fed)
    if cfg.encoder_fusion and (shared or any(guidance._feeds_encoder(m) for m in priors)):
        fusion += _linear(guidance.encoder_conv, n)
    if cfg.shared_encoder:
        fusion += sum(block_flops(b, n) for b in guidance.shared_blocks[:used_blocks])
    out["guidance/fusion"] = fusion
    return out


def _pooled_convs(guidance: nn.Module) -> list[nn.ModuleList]:
    """The fusion layers of the pooled streams (pose token, state) that the model has."""
    return [getattr(guidance, a) for a in ("pose_token_convs", "state_convs") if hasattr(guidance, a)]


#: Attributes of :class:`gcut3r.guidance.fusion.Guidance` counted as ``guidance/fusion``.
FUSION_PARTS = ("zero_convs", "shared_blocks", "pose_token_convs", "state_convs", "encoder_conv")


def parameter_counts(model: nn.Module) -> dict[str, int]:
    """Parameters per part of a CUT3R / G-CUT3R (aliased tensors counted once)."""
    parts = {
        "image encoder": ["patch_embed", "enc_blocks", "enc_norm"],
        "ray-map encoder": ["patch_embed_ray_map", "enc_blocks_ray_map", "enc_norm_ray_map"],
        "decoders": [
            "decoder_embed",
            "dec_blocks",
            "dec_norm",
            "decoder_embed_state",
            "dec_blocks_state",
            "dec_norm_state",
        ],
        "state / pose tokens": ["register_tokens", "pose_token", "masked_img_token", "masked_ray_map_token"],
        "pose memory": ["pose_retriever"],
        "head": ["downstream_head"],
    }
    out = {}
    for part, names in parts.items():
        out[part] = sum(_count(getattr(model, n)) for n in names)
    guidance = getattr(model, "guidance", None)
    if guidance is not None:
        for name, modality in guidance.modalities.items():
            extra = (
                _count(guidance.pow3r_embed[name]) + _count(guidance.pow3r_inject[name])
                if hasattr(guidance, "pow3r_embed")
                else 0
            )
            out[f"guidance/{name}"] = _count(modality) + extra
        fusion = sum(_count(getattr(guidance, a)) for a in FUSION_PARTS if hasattr(guidance, a))
        out["guidance/fusion"] = fusion
    return out


def _count(part: nn.Module | nn.Parameter) -> int:
    if isinstance(part, nn.Parameter):
        return part.numel()
    return sum(p.numel() for p in part.parameters())


class FlopCounter(TorchDispatchMode):
    """Counts FLOPs of the operations run inside it, with ``torch.utils.flop_counter``'s formulas
    plus CPU flash attention (which that registry lacks). Used to check :func:`frame_flops`.

    Example:
        >>> with FlopCounter() as fc:
        ...     model.forward_sequence(views)
        >>> fc.total
    """

    def __init__(self) -> None:
        super().__init__()
        self.total = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        packet = func._overloadpacket
        if packet in flop_registry:
            self.total += flop_registry[packet](*args, **kwargs, out_val=out)
        elif packet is torch.ops.aten._scaled_dot_product_flash_attention_for_cpu:
            q, k, v = args[:3]  # (B, H, N, Dh), (B, H, M, Dh), (B, H, M, Dv)
            b, heads, n, dh = q.shape
            self.total += 2 * b * heads * n * k.shape[2] * (dh + v.shape[3])
        return out
