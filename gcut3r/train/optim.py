"""AdamW with decoupled weight decay on weights only, and a per-step warm-up + cosine schedule."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

from gcut3r.errors import ConfigError

IMPLEMENTATIONS = ("auto", "fused", "foreach", "for-loop")


@dataclass
class OptimConfig:
    """Optimiser and schedule (defaults: the paper's fine-tuning, lr 1e-5).

    Args:
        lr: Peak learning rate.
        min_lr: Learning rate at the end of the cosine decay.
        betas: AdamW betas.
        weight_decay: Applied to weights; biases and 1-D parameters get none.
        warmup: Linear warm-up length in optimiser steps (>= 1) or as a fraction of all steps (< 1).
        guidance_lr_scale: Learning-rate multiplier of the guidance parameters (``guidance.*``:
            prior encoders, fusion layers), peak and minimum alike; 1 = one rate for everything
            (the paper). Larger values let zero-initialised taps grow while the pretrained
            backbone moves slowly (the demo's short fine-tune).
        implementation: How AdamW updates the parameters, all giving the same step up to
            rounding: ``"fused"`` (one kernel over all tensors; CPU and CUDA), ``"foreach"``
            (batched tensor ops), ``"for-loop"`` (one parameter at a time, the reference),
            ``"auto"`` (fused where this torch and device have it, else foreach).
    """

    lr: float = 1e-5
    min_lr: float = 1e-6
    betas: tuple[float, float] = (0.9, 0.95)
    weight_decay: float = 0.05
    warmup: float = 0.05
    guidance_lr_scale: float = 1.0
    implementation: Literal["auto", "fused", "foreach", "for-loop"] = "auto"

    def __post_init__(self) -> None:
        if not self.guidance_lr_scale > 0:
            raise ConfigError(f"optim.guidance_lr_scale must be > 0, got {self.guidance_lr_scale}")
        if self.implementation not in IMPLEMENTATIONS:
            raise ConfigError(
                f"optim.implementation must be one of {', '.join(IMPLEMENTATIONS)}, got {self.implementation!r}"
            )


def param_groups(
    model: nn.Module, weight_decay: float, lr: float | None = None, guidance_scale: float = 1.0
) -> list[dict]:
    """Trainable parameters split into decayed (>= 2-D, not a bias) and not decayed groups; with
    ``guidance_scale`` != 1 the ``guidance.*`` parameters get two more groups at ``lr x guidance_scale``."""
    groups: dict[tuple[bool, bool], list[nn.Parameter]] = {}
    split = guidance_scale != 1.0
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        decayed = not (p.ndim <= 1 or name.endswith(".bias"))
        guided = split and name.startswith("guidance.")
        groups.setdefault((guided, decayed), [])
        groups[guided, decayed].append(p)
    out = [
        {"params": groups.get((False, True), []), "weight_decay": weight_decay},
        {"params": groups.get((False, False), []), "weight_decay": 0.0},
    ]
    if split:
        scaled = {} if lr is None else {"lr": lr * guidance_scale}
        out += [
            {"params": groups.get((True, True), []), "weight_decay": weight_decay, **scaled},
            {"params": groups.get((True, False), []), "weight_decay": 0.0, **scaled},
        ]
    return out


def warmup_cosine(step: int, total: int, warmup: int, lr: float, min_lr: float) -> float:
    """Learning-rate multiplier at optimiser step ``step`` (relative to ``lr``)."""
    if warmup > 0 and step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return (min_lr + (lr - min_lr) * 0.5 * (1 + math.cos(math.pi * progress))) / lr


def adamw_kernel(implementation: str, groups: list[dict]) -> dict[str, bool]:
    """The ``fused`` / ``foreach`` arguments of ``torch.optim.AdamW`` for an ``implementation``
    of :class:`OptimConfig` and the parameters of ``groups`` (their device and dtype decide what
    "auto" can use: fused needs floating-point parameters on CPU or CUDA, all on one device type)."""
    params = [p for g in groups for p in g["params"]]
    devices = {p.device.type for p in params}
    fusable = (
        bool(params) and devices <= {"cpu", "cuda"} and len(devices) == 1 and all(p.is_floating_point() for p in params)
    )
    if implementation == "fused":
        if not fusable:
            raise ConfigError(
                f"optim.implementation=fused needs floating-point parameters on one CPU or CUDA device, "
                f"got {sorted(devices)}; use auto or foreach"
            )
        return {"fused": True}
    if implementation == "foreach":
        return {"foreach": True}
    if implementation == "for-loop":
        return {"foreach": False}
    return {"fused": True} if fusable else {"foreach": True}


def build_optimizer(
    model: nn.Module, cfg: OptimConfig, total_steps: int
) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LambdaLR]:
    groups = param_groups(model, cfg.weight_decay, cfg.lr, cfg.guidance_lr_scale)
    if not any(g["params"] for g in groups):
        raise ConfigError("no trainable parameters: the freeze policy froze everything")
    opt = torch.optim.AdamW(groups, lr=cfg.lr, betas=cfg.betas, **adamw_kernel(cfg.implementation, groups))
    warmup = int(cfg.warmup) if cfg.warmup >= 1 else round(cfg.warmup * total_steps)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: warmup_cosine(s, total_steps, warmup, cfg.lr, cfg.min_lr))
    return opt, sched
