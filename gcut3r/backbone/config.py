"""Typed configuration of the CUT3R backbone and its named presets.

A :class:`CUT3RConfig` fully determines the architecture (and so the state-dict keys and shapes)
plus the numerics flags. Presets are registered by name (``cut3r_512_dpt``, ``cut3r_224_linear``
and tiny test sizes) and built with :func:`gcut3r.create_model`.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
import numbers
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from gcut3r.errors import ConfigError

INF = math.inf

HeadType = Literal["dpt", "linear"]
StatePE = Literal["2d", "1d", "none"]


@dataclass
class CUT3RConfig:
    """Architecture of a CUT3R model. Defaults are those of ``cut3r_512_dpt_4_64.pth``.

    Args:
        img_size: (H, W) training resolution, informative only (the model runs at any size whose
            sides are multiples of ``patch_size``).
        patch_size: Patch side in pixels for the image and ray-map patch embeddings.
        enc_embed_dim: Image-encoder width E (ViT-L: 1024).
        enc_depth: Image-encoder blocks (24).
        enc_num_heads: Image-encoder heads (16).
        ray_enc_depth: Blocks of the ray-map encoder (2).
        ray_enc_num_heads: Heads of the ray-map encoder (hard-coded to 16 in the official code).
        dec_embed_dim: Decoder width D (ViT-B: 768).
        dec_depth: Blocks of each decoder (image and state), 12.
        dec_num_heads: Heads of the image decoder, the pose memory and the head blocks (12).
        state_dec_num_heads: Heads of the state decoder (16 in the released models).
        state_size: Number S of persistent state tokens (768).
        state_pe: Positions of the state tokens for RoPE: ``"2d"`` (rows of width
            ``floor(sqrt(S))`` rounded up to even), ``"1d"`` ((i, i)) or ``"none"``.
        local_mem_size: Slots L of the pose memory (``pose_retriever``), 256.
        mlp_ratio: MLP hidden width as a multiple of the block width.
        norm_eps: LayerNorm epsilon everywhere.
        norm_im2_in_dec: Normalise the cross-attended token set inside decoder blocks.
        rope_base: RoPE frequency base (``pos_embed='RoPE100'``).
        head_type: ``"dpt"`` (512 model) or ``"linear"`` (224 model).
        dpt_feature_dim: DPT fusion width (official 256).
        dpt_last_dim: Channels of the DPT head's last hidden conv (official 128).
        dpt_layer_dims: Channels of the four DPT reassemble stages (official 96, 192, 384, 768).
        depth_mode: Point-map activation ``(mode, vmin, vmax)``; mode in exp/square/linear,
            unbounded only.
        conf_mode: Confidence activation ``(mode, vmin, vmax)``; exp gives ``vmin + exp(x)``.
        pose_mode: Translation activation ``(mode, vmin, vmax)``, like ``depth_mode``.
        rgb_head: Predict the RGB image (``rgb`` output).
        encoder_qk_fp16: Round the image encoder's q/k to float16 around RoPE, as the official
            code does. Keep it on to reproduce the released checkpoints (turning it off changes
            outputs by ~3e-5); it has no effect on the ray-map encoder, decoders or heads.

    Limits: every field must have its annotated type (an integer is not a bool, a float or a
    string; a list is accepted for a tuple), and sizes stay within :data:`CONFIG_LIMITS`: depths
    1..64 (``ray_enc_depth`` 0..64), widths 1..8192, heads 1..256, ``patch_size`` 1..64,
    ``state_size`` and ``local_mem_size`` 1..16384, image sides 1..16384, ``mlp_ratio`` in
    (0, 64], ``norm_eps`` in (0, 1), ``rope_base`` in (0, 1e9]. The released models use a fraction
    of that; the bounds keep a crafted weights file from asking for an arbitrarily large build.
    """

    img_size: tuple[int, int] = (512, 512)
    patch_size: int = 16
    enc_embed_dim: int = 1024
    enc_depth: int = 24
    enc_num_heads: int = 16
    ray_enc_depth: int = 2
    ray_enc_num_heads: int = 16
    dec_embed_dim: int = 768
    dec_depth: int = 12
    dec_num_heads: int = 12
    state_dec_num_heads: int = 16
    state_size: int = 768
    state_pe: StatePE = "2d"
    local_mem_size: int = 256
    mlp_ratio: float = 4.0
    norm_eps: float = 1e-6
    norm_im2_in_dec: bool = True
    rope_base: float = 100.0
    head_type: HeadType = "dpt"
    dpt_feature_dim: int = 256
    dpt_last_dim: int = 128
    dpt_layer_dims: tuple[int, int, int, int] = (96, 192, 384, 768)
    depth_mode: tuple[str, float, float] = ("exp", -INF, INF)
    conf_mode: tuple[str, float, float] = ("exp", 1.0, INF)
    pose_mode: tuple[str, float, float] = ("exp", -INF, INF)
    rgb_head: bool = True
    encoder_qk_fp16: bool = True

    def __post_init__(self) -> None:
        check_fields(self, CONFIG_LIMITS)
        self.img_size = tuple(int(s) for s in self.img_size)  # type: ignore[assignment]
        self.dpt_layer_dims = tuple(int(d) for d in self.dpt_layer_dims)  # type: ignore[assignment]
        self.depth_mode = _mode(self.depth_mode, "depth_mode")
        self.conf_mode = _mode(self.conf_mode, "conf_mode")
        self.pose_mode = _mode(self.pose_mode, "pose_mode")
        problems = list(self._problems())
        if problems:
            raise ConfigError("invalid CUT3RConfig: " + "; ".join(problems))

    def _problems(self):
        for name, width, heads in [
            ("enc", self.enc_embed_dim, self.enc_num_heads),
            ("ray_enc", self.enc_embed_dim, self.ray_enc_num_heads),
            ("dec", self.dec_embed_dim, self.dec_num_heads),
            ("state_dec", self.dec_embed_dim, self.state_dec_num_heads),
        ]:
            if width % heads:
                yield f"{name}: width {width} is not divisible by {heads} heads"
            elif (width // heads) % 4:
                yield f"{name}: head dimension {width // heads} must be divisible by 4 for RoPE2D"
        if self.dec_depth < 2:
            yield f"dec_depth must be >= 2 (the heads read layers depth/2 and 3*depth/4), got {self.dec_depth}"
        if self.head_type not in ("dpt", "linear"):
            yield f"head_type must be 'dpt' or 'linear', got {self.head_type!r}"
        if self.head_type == "dpt" and self.patch_size != 16:
            yield f"the DPT head upsamples by exactly 16, so patch_size must be 16 (got {self.patch_size})"
        if self.state_pe not in ("2d", "1d", "none"):
            yield f"state_pe must be '2d', '1d' or 'none', got {self.state_pe!r}"
        if self.depth_mode[0] not in ("exp", "square", "linear"):
            yield f"depth_mode {self.depth_mode[0]!r} is not one of exp, square, linear"
        if self.pose_mode[0] not in ("exp", "square", "linear"):
            yield f"pose_mode {self.pose_mode[0]!r} is not one of exp, square, linear"
        if self.conf_mode[0] not in ("exp", "sigmoid"):
            yield f"conf_mode {self.conf_mode[0]!r} is not one of exp, sigmoid"
        for name in ("depth_mode", "pose_mode"):
            _, vmin, vmax = getattr(self, name)
            if (vmin, vmax) != (-INF, INF):
                yield f"{name} bounds must be (-inf, inf) as in the official code, got ({vmin}, {vmax})"

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python dict (JSON-serialisable except for inf, which JSON writes as Infinity)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CUT3RConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise a ValueError naming them."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"a CUT3RConfig must be a mapping of its fields, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(str(k) for k in set(data) - known)
        if unknown:
            raise ConfigError(f"unknown CUT3RConfig keys {unknown}; known keys: {sorted(known)}")
        return cls(**data)

    def parameter_floor(self) -> int:
        """A lower bound of the model's parameter count from the config alone (the attention and
        MLP weights of the encoder and decoder blocks plus the state tokens; no build needed)."""

        def block(width: int) -> int:  # q, k, v, out projections and the two MLP layers
            return 4 * width * width + 2 * width * math.floor(width * self.mlp_ratio)

        encoders = (self.enc_depth + self.ray_enc_depth) * block(self.enc_embed_dim)
        return encoders + 2 * self.dec_depth * block(self.dec_embed_dim) + self.state_size * self.enc_embed_dim

    def replace(self, **changes: Any) -> CUT3RConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


#: Inclusive ranges of the integer fields (and of the integers inside tuple fields) and
#: ``(low, high]`` ranges of the float fields of :class:`CUT3RConfig`.
CONFIG_LIMITS: dict[str, tuple[float, float]] = {
    "img_size": (1, 16384),
    "patch_size": (1, 64),
    "enc_embed_dim": (1, 8192),
    "enc_depth": (1, 64),
    "enc_num_heads": (1, 256),
    "ray_enc_depth": (0, 64),
    "ray_enc_num_heads": (1, 256),
    "dec_embed_dim": (1, 8192),
    "dec_depth": (1, 64),
    "dec_num_heads": (1, 256),
    "state_dec_num_heads": (1, 256),
    "state_size": (1, 16384),
    "local_mem_size": (1, 16384),
    "mlp_ratio": (0.0, 64.0),
    "norm_eps": (0.0, 0.999),
    "rope_base": (0.0, 1e9),
    "dpt_feature_dim": (1, 8192),
    "dpt_last_dim": (1, 8192),
    "dpt_layer_dims": (1, 8192),
}


def check_fields(obj: Any, limits: Mapping[str, tuple[float, float]], prefix: str = "") -> None:
    """Check every field of the dataclass instance ``obj`` against its annotation and ``limits``.

    Raises:
        ConfigError: one line naming the first bad field, its value and what is expected, e.g.
            ``enc_depth = '2': expected an integer in 1..64``.
    """
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        found = _first_problem(f"{prefix}{f.name}", getattr(obj, f.name), hints[f.name], limits.get(f.name))
        if found is not None:
            where, value, problem = found
            raise ConfigError(f"{where} = {value!r}: expected {problem}")


def _first_problem(where: str, value: Any, hint: Any, limit: tuple[float, float] | None) -> tuple[str, Any, str] | None:
    """``(where, value, expected)`` of the first mismatch, entering mappings key by key."""
    if (typing.get_origin(hint) is dict or hint is dict) and isinstance(value, Mapping):
        key_hint, val_hint = typing.get_args(hint) or (Any, Any)
        for k, v in value.items():
            if value_problem(k, key_hint) is not None:
                return where, k, f"keys that are {value_problem(k, key_hint)}"
            found = _first_problem(f"{where}.{k}", v, val_hint, limit)
            if found is not None:
                return found
        return None
    problem = value_problem(value, hint, limit)
    return None if problem is None else (where, value, problem)


def value_problem(value: Any, hint: Any, limit: tuple[float, float] | None = None) -> str | None:
    """What ``value`` should be to match the type ``hint`` (and ``limit`` for its numbers), or
    None when it does. Knows int, float, bool, str, Literal, unions / Optional, tuple and
    sequence, dict and Any; any other annotation is accepted as it is."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return None
    if origin is Literal:
        ok = any(type(value) is type(a) and value == a for a in args)
        return None if ok else "one of " + ", ".join(repr(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        problems = [value_problem(value, a, limit) for a in args]
        if any(p is None for p in problems):
            return None
        return " or ".join("null" if a is type(None) else str(p) for a, p in zip(args, problems, strict=True))
    if hint is type(None):
        return None if value is None else "null"
    if origin is tuple or origin in (Sequence, list, typing.Sequence):
        return _sequence_problem(value, hint, limit)
    if origin is dict or hint is dict:
        if not isinstance(value, Mapping):
            return "a mapping"
        key_hint, val_hint = args if args else (Any, Any)
        bad = [p for k, v in value.items() for p in (value_problem(k, key_hint), value_problem(v, val_hint)) if p]
        return f"a mapping ({bad[0]} inside)" if bad else None
    return _scalar_problem(value, hint, limit)


def _sequence_problem(value: Any, hint: Any, limit: tuple[float, float] | None) -> str | None:
    args = typing.get_args(hint)
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        return "a list"
    if typing.get_origin(hint) is tuple and args and args[-1] is not Ellipsis:
        if len(value) != len(args):
            return f"a list of {len(args)} values"
        hints = list(args)
    else:
        hints = [args[0] if args else Any] * len(value)
    for item, item_hint in zip(value, hints, strict=True):
        problem = value_problem(item, item_hint, limit)
        if problem is not None:
            return f"a list of values each {problem} (not {item!r})"
    return None


def _scalar_problem(value: Any, hint: Any, limit: tuple[float, float] | None) -> str | None:
    if hint is bool:
        return None if isinstance(value, bool) else "true or false"
    if hint is str:
        return None if isinstance(value, str) else "a string"
    if hint is int:
        lo, hi = limit if limit is not None else (-math.inf, math.inf)
        text = f"an integer in {int(lo)}..{int(hi)}" if limit is not None else "an integer"
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool) and lo <= value <= hi
        return None if ok else text
    if hint is float:
        lo, hi = limit if limit is not None else (-math.inf, math.inf)
        text = f"a number in ({lo:g}, {hi:g}]" if limit is not None else "a number"
        if not isinstance(value, numbers.Real) or isinstance(value, bool):
            return text
        return None if limit is None or lo < value <= hi else text
    return None


def _mode(value: Any, name: str) -> tuple[str, float, float]:
    try:
        mode, vmin, vmax = value
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a (mode, vmin, vmax) triple, got {value!r}") from None
    return (str(mode), float(vmin), float(vmax))


# --------------------------------------------------------------------------------------------
# Presets (a registry filled by decorator, like timm's model registry)

_PRESETS: dict[str, Callable[[], CUT3RConfig]] = {}


def register_preset(fn: Callable[[], CUT3RConfig]) -> Callable[[], CUT3RConfig]:
    """Register a zero-argument function returning a config under the function's name."""
    if fn.__name__ in _PRESETS:
        raise ValueError(f"preset {fn.__name__!r} is already registered")
    _PRESETS[fn.__name__] = fn
    return fn


def list_presets(pattern: str = "*") -> list[str]:
    """Names of the registered presets matching a shell-style ``pattern``, sorted."""
    return sorted(n for n in _PRESETS if fnmatch.fnmatch(n, pattern))


def get_preset(name: str, **overrides: Any) -> CUT3RConfig:
    """The config of a preset, with optional field overrides."""
    if name not in _PRESETS:
        raise ConfigError(f"unknown preset {name!r}; available: {', '.join(list_presets())}")
    config = _PRESETS[name]()
    return config.replace(**overrides) if overrides else config


@register_preset
def cut3r_512_dpt() -> CUT3RConfig:
    """``cut3r_512_dpt_4_64.pth``: ViT-L encoder, ViT-B decoders, DPT heads (793,307,858 params)."""
    return CUT3RConfig(img_size=(512, 512), head_type="dpt")


@register_preset
def cut3r_224_linear() -> CUT3RConfig:
    """``cut3r_224_linear_4.pth``: same backbone with linear heads (748,443,655 params)."""
    return CUT3RConfig(img_size=(224, 224), head_type="linear")


def _tiny(**kw: Any) -> CUT3RConfig:
    base: dict[str, Any] = dict(
        img_size=(64, 64),
        enc_embed_dim=64,
        enc_depth=2,
        enc_num_heads=4,
        dec_embed_dim=16,
        dec_depth=3,
        dec_num_heads=2,
        state_dec_num_heads=2,
        state_size=16,
        local_mem_size=8,
        dpt_feature_dim=16,
        dpt_last_dim=8,
        dpt_layer_dims=(4, 8, 16, 32),
    )
    base.update(kw)
    return CUT3RConfig(**base)


@register_preset
def cut3r_tiny_dpt() -> CUT3RConfig:
    """The architecture of the reference fixture ``tests/fixtures/tiny_dpt`` (636,322 params)."""
    return _tiny(head_type="dpt")


@register_preset
def cut3r_tiny_linear() -> CUT3RConfig:
    """Tiny backbone with the linear head, for fast tests of the 224-style model."""
    return _tiny(head_type="linear")


__all__ = [
    "CUT3RConfig",
    "get_preset",
    "list_presets",
    "register_preset",
]
