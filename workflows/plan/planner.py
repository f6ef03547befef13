"""Does a training recipe fit a GPU? Measured, not guessed.

Memory of one DDP rank during a training step, in bytes:

* parameters: every parameter at its dtype (float32 master weights, as Lightning's mixed
  precision keeps them);
* gradients: float32, one per trainable parameter;
* AdamW state: two float32 moments per trainable parameter;
* DDP buckets: the gradient buckets of DDP, one float32 copy of the trainable gradients (world
  size > 1 only);
* activations: measured by running the step (forward, the official loss, backward) on this
  machine's CPU with random weights and synthetic views at the recipe's resolution, every prior of
  the model present (the worst case), under the recipe's precision and gradient checkpointing, with
  :class:`gcut3r.train.live_memory.LiveTensorMemory` (the peak of live tensor bytes: what the
  GPU's caching allocator would have to hold). Two short steps (B = 1 and V = 2, 4 views) give the
  cost per view and per sample; the requested B x V is the linear extension
  ``B * (a + b * V)`` (``tests/workflows/test_plan.py`` checks it against a direct measurement;
  ``benchmarks/bench_plan.py`` against the process's resident memory).

On top of these the device needs its CUDA context and library workspaces (``RESERVE``) and
headroom for the allocator's fragmentation (``FRAGMENTATION``); a plan "fits" when the step's
total stays under ``(capacity - RESERVE) * (1 - FRAGMENTATION)``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
import yaml

from gcut3r.errors import ConfigError

GiB = 2**30
MiB = 2**20
#: Memory of common cards as ``nvidia-smi`` reports it (MiB).
DEVICES_MIB = {
    "rtx3090-24gb": 24576,
    "rtx4090-24gb": 24564,
    "a10-24gb": 23028,
    "l40s-48gb": 46068,
    "a100-40gb": 40960,
    "a100-80gb": 81920,
    "h100-80gb": 81559,
    "h200-141gb": 143771,
}
#: CUDA context, cuBLAS / cuDNN workspaces and NCCL buffers kept off the step's budget.
RESERVE = 1 * GiB
#: Share of the remaining memory kept free for the caching allocator's fragmentation.
FRAGMENTATION = 0.10


def device_bytes(text: str) -> int:
    """Bytes of a ``--device``: a name of :data:`DEVICES_MIB` or a number of bytes (``80e9``, ``85899345920``)."""
    name = text.lower()
    if name in DEVICES_MIB:
        return DEVICES_MIB[name] * MiB
    try:
        value = float(name)
    except ValueError:
        raise ConfigError(
            f"--device {text!r}: name one of {', '.join(DEVICES_MIB)} or give the memory in bytes (e.g. 85899345920)"
        ) from None
    if value <= 0:
        raise ConfigError(f"--device must be positive bytes, got {text}")
    return int(value)


def usable_bytes(capacity: int) -> int:
    """The step's budget on a card of ``capacity`` bytes."""
    return int((capacity - RESERVE) * (1 - FRAGMENTATION))


# ------------------------------------------------------------------------------------- recipe
def _merge(base: dict, over: Mapping) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def read_recipe(configs: Sequence[str | Path], files: list[Path] | None = None) -> dict:
    """The recipes merged in order (later keys override), with a guidance file named by path
    (``guidance: guidance/paper.yaml``) read relative to the recipe that names it; every file read
    is appended to ``files`` when given (the inputs an output must not replace)."""
    from gcut3r.recipes import resolve_recipe

    merged: dict = {}
    read = files if files is not None else []
    for config in configs:
        path = Path(resolve_recipe(config))
        if not path.is_file():
            raise ConfigError(f"--config {config}: no such recipe file")
        read.append(path)
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        guidance = ((data.get("model") or {}).get("init_args") or {}).get("guidance")
        if isinstance(guidance, str):
            file = (path.parent / guidance) if not Path(guidance).is_absolute() else Path(guidance)
            if not file.is_file():
                raise ConfigError(f"{path}: guidance file {guidance} not found (relative to the recipe)")
            read.append(file)
            data["model"]["init_args"]["guidance"] = yaml.safe_load(file.read_text(encoding="utf-8"))
        merged = _merge(merged, data)
    return merged


@dataclass
class Setup:
    """What one rank trains, as the plan reads it from the recipe and the command line.

    Attributes:
        preset: Backbone architecture (``cut3r_512_dpt``...).
        guidance: ``GuidanceConfig`` fields, or None (plain CUT3R).
        freeze: The module's freeze policy.
        checkpointing: Gradient checkpointing.
        views: V per sample; batch: B per rank; size: (H, W) pixels (the largest resolution).
        precision: Lightning precision (``32-true``, ``bf16-mixed``, ``16-mixed``).
        world_size: Ranks (devices x nodes).
        mode: ``batched`` or ``recurrent`` forward.
    """

    preset: str
    guidance: dict | None
    freeze: str
    checkpointing: bool
    views: int
    batch: int
    size: tuple[int, int]
    precision: str
    world_size: int
    mode: str = "batched"


def _preset_of(init_args: Mapping, preset: str | None) -> str:
    if preset:
        return preset
    ckpt = init_args.get("init_checkpoint")
    if ckpt:
        from gcut3r.backbone.config import get_preset, list_presets
        from gcut3r.checkpoint import checkpoint_available, config_from_checkpoint, safe_load

        if not checkpoint_available(ckpt):
            raise ConfigError(
                f"the recipe starts from {ckpt}, which is not here: pass --preset (e.g. cut3r_512_dpt) "
                "for the architecture to plan"
            )
        config = config_from_checkpoint(safe_load(ckpt), ckpt)
        for name in list_presets():
            if get_preset(name) == config:
                return name
        raise ConfigError(f"{ckpt}: its architecture is no preset; pass --preset")
    return str(init_args.get("preset", "cut3r_512_dpt"))


def resolve_setup(
    recipe: Mapping,
    preset: str | None = None,
    views: int | None = None,
    batch: int | None = None,
    size: tuple[int, int] | None = None,
    precision: str | None = None,
    checkpointing: bool | None = None,
    world_size: int | None = None,
) -> Setup:
    """The recipe's :class:`Setup`, with the given values in place of the recipe's."""
    model = (recipe.get("model") or {}).get("init_args") or {}
    data = (recipe.get("data") or {}).get("init_args") or {}
    trainer = recipe.get("trainer") or {}
    origin = "--size"
    if size is None:
        resolutions = data.get("resolutions") or [[512, 384]]
        w, h = max(resolutions, key=lambda r: r[0] * r[1])  # (W, H) as the datamodule writes them
        size, origin = (int(h), int(w)), "the recipe's data.init_args.resolutions"
    devices = trainer.get("devices", 1)
    devices = len(devices) if isinstance(devices, list) else (1 if devices in ("auto", None) else int(devices))
    setup = Setup(
        preset=_preset_of(model, preset),
        guidance=model.get("guidance"),
        freeze=str(model.get("freeze", "encoder")),
        checkpointing=bool(model.get("gradient_checkpointing", False)) if checkpointing is None else checkpointing,
        views=int(views if views is not None else data.get("num_views", 4)),
        batch=int(batch if batch is not None else data.get("batch_size", 1)),
        size=size,
        precision=str(precision if precision is not None else trainer.get("precision", "32-true")),
        world_size=int(world_size if world_size is not None else devices * int(trainer.get("num_nodes", 1))),
        mode=str(model.get("mode", "batched")),
    )
    check_size(setup.size, setup.preset, origin)
    if setup.views < 2 or setup.batch < 1 or setup.world_size < 1:
        raise ConfigError(
            f"need views >= 2, batch >= 1 and world size >= 1, got views {setup.views}, batch {setup.batch}, "
            f"world size {setup.world_size}"
        )
    if setup.precision not in ("32-true", "32", "bf16-mixed", "16-mixed"):
        raise ConfigError(f"precision {setup.precision!r}: the plan knows 32-true, bf16-mixed and 16-mixed")
    return setup


def check_size(size: tuple[int, int], preset: str, origin: str = "--size") -> None:
    """``size`` (H, W) must be positive multiples of ``preset``'s patch size (what the model
    accepts); ``origin`` names where it came from in the one-line error."""
    from gcut3r.backbone.config import get_preset

    patch = get_preset(preset).patch_size
    h, w = size
    if h <= 0 or w <= 0 or h % patch or w % patch:
        raise ConfigError(
            f"{origin} {h}x{w} (HxW): height and width must be positive multiples of {patch} (the patch size of "
            f"{preset}), e.g. 384x512"
        )


# ------------------------------------------------------------------------------------- measure
def build_module(setup: Setup):
    """The LightningModule of ``setup`` with random weights (no checkpoint read)."""
    from gcut3r.guidance.config import GuidanceConfig
    from gcut3r.train.module import GCUT3RModule

    guidance = GuidanceConfig.from_dict(setup.guidance) if setup.guidance else None
    torch.manual_seed(0)
    return GCUT3RModule(
        preset=setup.preset,
        guidance=guidance,
        freeze=setup.freeze,
        gradient_checkpointing=setup.checkpointing,
        mode=setup.mode,
    ).train()


def synthetic_batch(module, batch: int, views: int, size: tuple[int, int]) -> list[dict]:
    """A training batch of rendered scenes at ``size`` (H, W), every prior of the model given."""
    from torch.utils.data import default_collate

    from datamodules.synthetic.datamodule import SyntheticClips
    from datamodules.synthetic.scenes import SceneConfig
    from gcut3r.train.priors import PriorSampler, PriorSampling

    h, w = size
    clips = SyntheticClips(batch, SceneConfig(height=h, width=w, num_views=views), 0, "train")
    out = default_collate([clips[i] for i in range(batch)])
    guidance = getattr(module.model, "guidance", None)
    if guidance is not None:
        everything = "+".join(guidance.modalities)
        sampler = PriorSampler(dict(guidance.modalities), PriorSampling({everything: 1.0}, simulate=False))
        out, _ = sampler.apply(out, torch.Generator().manual_seed(0))
    return out


def _autocast(precision: str):
    dtype = {"bf16-mixed": torch.bfloat16, "16-mixed": torch.float16}.get(precision)
    return torch.autocast("cpu", dtype=dtype, enabled=dtype is not None)


def measure_step(module, batch: list[dict], precision: str) -> int:
    """Peak live tensor bytes of one training step of ``module`` on ``batch``: forward, loss and
    backward, with the gradients allocated beforehand (they are counted apart)."""
    from gcut3r.train.live_memory import LiveTensorMemory

    for p in module.model.parameters():
        if p.requires_grad and p.grad is None:
            p.grad = torch.zeros_like(p)
    with LiveTensorMemory() as live:
        with _autocast(precision):
            preds = module.model.forward_sequence(batch, mode=module.mode)
            loss, _ = module.criterion(batch, preds)
        loss.backward()
        del preds, loss
    for p in module.model.parameters():
        p.grad = None
    return live.peak


@dataclass
class ActivationFit:
    """Activation bytes of a step as ``batch * (per_sample + per_view * views)``, from two
    measured steps (B = 1; V = 2 and V = 4)."""

    per_sample: float
    per_view: float
    measured: dict[str, int] = field(default_factory=dict)

    def bytes(self, batch: int, views: int) -> int:
        return int(batch * (self.per_sample + self.per_view * views))


def fit_activations(module, setup: Setup, on_progress: Callable[[str], None] | None = None) -> ActivationFit:
    """Measure B = 1 steps with 2 and 4 views at the setup's size and fit :class:`ActivationFit`
    (4 rather than 3: the step's peak is not exactly linear in the views, and the wider base
    extrapolates better — measured in ``benchmarks/bench_plan.py``)."""
    got = {}
    for v in (2, 4):
        t0 = time.perf_counter()
        got[v] = measure_step(module, synthetic_batch(module, 1, v, setup.size), setup.precision)
        if on_progress is not None:
            on_progress(f"measured B=1 V={v}: {got[v] / MiB:.0f} MiB ({time.perf_counter() - t0:.0f} s)")
    per_view = max(0.0, float(got[4] - got[2]) / 2)
    return ActivationFit(got[2] - 2 * per_view, per_view, {f"B1_V{v}": b for v, b in got.items()})


# ------------------------------------------------------------------------------------- plan
def static_bytes(model: torch.nn.Module, world_size: int) -> dict[str, int]:
    """Parameters, gradients, AdamW moments and DDP buckets of one rank (bytes)."""
    params = sum(p.numel() * p.element_size() for p in model.parameters())
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    return {
        "parameters": params,
        "gradients": 4 * trainable,
        "adamw_state": 8 * trainable,
        "ddp_buckets": 4 * trainable if world_size > 1 else 0,
    }


@dataclass
class Plan:
    """The answer for one setup on one card (bytes)."""

    setup: Setup
    capacity: int
    usable: int
    static: dict[str, int]
    activations: int
    total: int
    fits: bool
    max_views_at_batch: int
    max_batch_at_views: int
    fit: ActivationFit
    knobs: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _largest(limit: Callable[[int], bool], start: int, stop: int = 4096) -> int:
    """The largest n in [start, stop] with limit(n) True (0 when none): limit is monotone."""
    if not limit(start):
        return 0
    n = start
    while n < stop and limit(n + 1):
        n += 1
    return n


def make_plan(
    setup: Setup,
    capacity: int,
    static: Mapping[str, int],
    fit: ActivationFit,
    checkpointing_fit: ActivationFit | None = None,
) -> Plan:
    """Whether ``setup`` fits ``capacity`` and, if not, which knob gets it under."""
    usable = usable_bytes(capacity)
    fixed = sum(static.values())
    act = fit.bytes(setup.batch, setup.views)
    total = fixed + act

    def fits(b: int, v: int, f: ActivationFit = fit) -> bool:
        return fixed + f.bytes(b, v) <= usable

    plan = Plan(
        setup=setup,
        capacity=capacity,
        usable=usable,
        static=dict(static),
        activations=act,
        total=total,
        fits=total <= usable,
        max_views_at_batch=_largest(lambda v: fits(setup.batch, v), 2),
        max_batch_at_views=_largest(lambda b: fits(b, setup.views), 1),
        fit=fit,
    )
    if not plan.fits:
        if fixed > usable:
            plan.knobs.append(
                f"the weights, gradients and AdamW state alone ({fixed / GiB:.1f} GiB) exceed the card's budget "
                f"({usable / GiB:.1f} GiB): freeze more (freeze: backbone) or use a larger card"
            )
        if plan.max_batch_at_views >= 1:
            plan.knobs.append(
                f"data.init_args.batch_size: {plan.max_batch_at_views} (and accumulate_grad_batches: "
                f"{math.ceil(setup.batch / plan.max_batch_at_views)} for the same effective batch)"
            )
        if (
            checkpointing_fit is not None
            and not setup.checkpointing
            and fits(setup.batch, setup.views, checkpointing_fit)
        ):
            plan.knobs.append(
                "model.init_args.gradient_checkpointing: true "
                f"(activations {checkpointing_fit.bytes(setup.batch, setup.views) / GiB:.1f} GiB)"
            )
        if setup.precision.startswith("32"):
            plan.knobs.append("trainer.precision: bf16-mixed (plan it again with --precision bf16-mixed)")
        chunk = _largest(lambda c: fits(setup.batch, c, checkpointing_fit or fit), 2, setup.views - 1)
        if chunk:
            plan.knobs.append(
                f"model.init_args.tbptt_chunk: {chunk} (back-propagate {chunk} views at a time; state detached between)"
            )
    return plan
