"""Typed configuration of the guidance part of G-CUT3R (every ablation axis is a field)."""

from __future__ import annotations

import dataclasses
import inspect
import typing
import warnings
from dataclasses import dataclass, field
from typing import Any, Literal

from gcut3r.backbone.config import check_fields, value_problem
from gcut3r.errors import ConfigError
from gcut3r.guidance.placement import IMAGE, check_combination, check_streams, check_tap_levels

FusionKind = Literal["zeroconv", "conv", "pow3r"]


@dataclass
class GuidanceConfig:
    """Which priors G-CUT3R reads and how they are fused into the decoder.

    Args:
        modalities: Registered modality names to build, in order (see ``gcut3r.list_modalities()``;
            the paper: ``[intrinsics, pose, depth]``, ``recipes/guidance/paper.yaml``).
        modality_args: Per-modality constructor arguments, e.g.
            ``{"intrinsics": {"ray_mode": "rotation"}, "depth": {"scale": "linear", "max_depth": 20}}``.
            Entries of registered modalities that are not built are ignored (so a recipe overlay can
            drop a modality); names that are not registered at all are an error.
        embed_dim: Width of the modality stems and encoders (default: the decoder width, 768 for
            the released models, as in the paper).
        encoder_depth: Blocks of each modality's ViT encoder (paper: 4).
        num_heads: Heads of those encoders (default: the decoder's, 12 for the released models).
        mlp_ratio: MLP width of those blocks as a multiple of ``embed_dim``.
        taps: Decoder positions where guidance is added (to the streams of ``streams``); position p
            is "before decoder block p" (p = dec_depth: after the last block). Default (0, 1, 2, 3,
            4): before the first block and after each of the next four (paper). Empty only with
            ``encoder_fusion`` (early fusion alone).
        tap_levels: Prior-encoder level read by each tap, one per tap (0 = stem tokens, j = after
            block j, at most ``encoder_depth``), e.g. ``[4, 4, 4, 4, 4]``: every tap reads the full
            prior ViT. None (default): levels spread evenly, round(k * depth / (T - 1)) for the
            k-th of T taps, the last level for a single tap.
        streams: Decoder streams that receive the residual at each tap: ``image`` (default, the
            paper: the image tokens), ``pose_token`` (the pose token prepended to them: pooled
            guidance through its own ZeroConv) and ``state`` (the state tokens: pooled guidance
            through its own ZeroConv, broadcast over them); see ``gcut3r/guidance/placement.py``.
        encoder_fusion: Also (or, with ``taps: []``, only) add the guidance, through a ZeroConv to
            the encoder width, to the image encoder's output f_i before the decoder's input
            projection; the pose-memory query, both decoders (so the state update) and the
            heads' first input then read the guided f_i.
        fusion: ``"zeroconv"`` (paper: zero-initialised 1x1 conv per tap on the summed features),
            ``"conv"`` (same layer with PyTorch's default init: the paper's "w/o ZeroConv"
            ablation) or ``"pow3r"`` (Pow3R-style: per-modality patch-MLP embeddings, no modality
            ViT, a per-tap per-modality MLP added inside the image-decoder block after
            cross-attention and before its MLP, default init; see ``gcut3r/guidance/fusion.py``).
        shared_encoder: One ViT encoder for all modalities (each keeps its own stem; stems of the
            present priors are summed, then encoded once) instead of one per modality.
        zero_conv: ``"per_tap"`` (default: one zero-initialised 1x1 conv per tap and stream) or
            ``"shared"`` (one conv per stream applied at every tap). The paper speaks of "a
            ZeroConv layer" and fuses five times, which reads either way; ControlNet, which it
            cites, uses one per injection. The encoder fusion always has its own layer.
        stem_pre_conv: Channels of a full-resolution 3x3 conv + GELU before each modality's
            16x16 patch stem (0 = none, the default: one patch conv per modality). The paper's
            stems output F in R^{C x H x W}, which may mean a full-resolution layer before the ViT.
        depth: Deprecated name of ``encoder_depth`` (still read from old recipes and checkpoints).

    Limits: fields must have their annotated types (see :func:`gcut3r.backbone.config.check_fields`)
    within :data:`GUIDANCE_LIMITS`: ``embed_dim`` 1..8192, ``num_heads`` 1..256, ``encoder_depth``
    0..64, ``stem_pre_conv`` 0..4096, ``mlp_ratio`` in (0, 64] (taps and tap levels are bounded by
    the decoder and the encoder depth).
    :meth:`from_dict` (what checkpoints are read with) also checks ``modality_args`` against the
    arguments each modality's class accepts (:func:`check_modality_args`).
    """

    modalities: tuple[str, ...]
    modality_args: dict[str, dict[str, Any]] = field(default_factory=dict)
    embed_dim: int | None = None
    encoder_depth: int = 4
    num_heads: int | None = None
    mlp_ratio: float = 4.0
    taps: tuple[int, ...] = (0, 1, 2, 3, 4)
    fusion: FusionKind = "zeroconv"
    shared_encoder: bool = False
    zero_conv: Literal["per_tap", "shared"] = "per_tap"
    stem_pre_conv: int = 0
    streams: tuple[str, ...] = (IMAGE,)
    encoder_fusion: bool = False
    tap_levels: tuple[int, ...] | None = None
    depth: int | None = None

    def __post_init__(self) -> None:
        if self.depth is not None:
            warnings.warn(
                "GuidanceConfig.depth (ViT blocks per modality) is now 'encoder_depth'",
                DeprecationWarning,
                stacklevel=3,
            )
            self.encoder_depth, self.depth = int(self.depth), None
        if isinstance(self.modalities, str):
            self.modalities = tuple(m.strip() for m in self.modalities.split(",") if m.strip())
        if isinstance(self.streams, str):
            self.streams = check_streams(self.streams)
        check_fields(self, GUIDANCE_LIMITS)
        self.modalities = tuple(self.modalities)
        self.taps = tuple(int(t) for t in self.taps)
        self.modality_args = {k: dict(v) for k, v in self.modality_args.items()}
        if len(set(self.modalities)) != len(self.modalities):
            raise ConfigError(f"modalities has duplicates: {self.modalities}")
        if not self.modalities:
            raise ConfigError("modalities is empty; a G-CUT3R model needs at least one prior (or use plain CUT3R)")
        self.streams = check_streams(self.streams)
        self.encoder_fusion = bool(self.encoder_fusion)
        if self.tap_levels is not None:
            self.tap_levels = tuple(int(t) for t in self.tap_levels)
        if not self.taps and not self.encoder_fusion:
            raise ConfigError("taps is empty: give decoder positions, or set encoder_fusion true for early fusion only")
        if list(self.taps) != sorted(set(self.taps)) or (self.taps and self.taps[0] < 0):
            raise ConfigError(f"taps must be sorted, unique and >= 0, got {self.taps}")
        if self.fusion not in ("zeroconv", "conv", "pow3r"):
            raise ConfigError(f"fusion must be 'zeroconv', 'conv' or 'pow3r', got {self.fusion!r}")
        if self.fusion == "pow3r" and self.shared_encoder:
            raise ConfigError("fusion='pow3r' has no modality encoder to share; set shared_encoder False")
        if self.zero_conv not in ("per_tap", "shared"):
            raise ConfigError(f"zero_conv must be 'per_tap' or 'shared', got {self.zero_conv!r}")
        if self.stem_pre_conv < 0:
            raise ConfigError(f"stem_pre_conv must be >= 0 channels, got {self.stem_pre_conv}")
        if self.stem_pre_conv and self.fusion == "pow3r":
            raise ConfigError("fusion='pow3r' embeds priors with its own patch MLPs; set stem_pre_conv 0")
        if self.encoder_depth < 0:
            raise ConfigError(f"encoder_depth must be >= 0, got {self.encoder_depth}")
        check_tap_levels(self.tap_levels, self.taps, self.encoder_depth)
        check_combination(self.fusion, self.streams, self.encoder_fusion, self.tap_levels, self.taps)

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out.pop("depth")
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GuidanceConfig:
        """A config from :meth:`to_dict` output (checkpoints written before the rename store the
        block count as ``depth``: read silently as ``encoder_depth``; those written before the
        placement fields ``streams``, ``encoder_fusion`` and ``tap_levels`` get their defaults,
        which are what those models did)."""
        data = dict(data)
        if "depth" in data and "encoder_depth" not in data:
            data["encoder_depth"] = data.pop("depth")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown GuidanceConfig keys {unknown}; known keys: {sorted(known)}")
        if "modalities" not in data:
            raise ConfigError("a guidance config needs 'modalities' (names from gcut3r.list_modalities())")
        config = cls(**data)
        check_modality_args(config.modality_args)
        return config


#: Inclusive ranges of the integer fields (and of the integers in tuple fields) and ``(low,
#: high]`` ranges of the float fields of :class:`GuidanceConfig`; also applied to the
#: modality arguments of the same names (``modality_args.NAME.encoder_depth`` ...).
GUIDANCE_LIMITS: dict[str, tuple[float, float]] = {
    "embed_dim": (1, 8192),
    "encoder_depth": (0, 64),
    "depth": (0, 64),
    "num_heads": (1, 256),
    "mlp_ratio": (0.0, 64.0),
    "stem_pre_conv": (0, 4096),
    "pre_conv": (0, 4096),
    "patch_size": (1, 64),
}


def modality_arguments(cls: type) -> dict[str, Any]:
    """The keyword arguments a modality class accepts, with their annotations (``Any`` where
    unknown): its ``__init__``'s and, through ``**kwargs``, those of its bases up to ``Modality``."""
    accepted: dict[str, Any] = {}
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        try:
            hints = typing.get_type_hints(init)
        except (NameError, TypeError, AttributeError):  # a plugin annotation that does not resolve: names only
            hints = {}
        params = inspect.signature(init).parameters.values()
        for p in params:
            if p.name != "self" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
                accepted.setdefault(p.name, hints.get(p.name, Any))
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    return accepted


def check_modality_args(modality_args: dict[str, dict[str, Any]]) -> None:
    """Each entry of registered modalities names arguments its class accepts, with values of
    their annotated types (integers of the names in :data:`GUIDANCE_LIMITS` within those limits).
    Names that are not registered are left to the model build (which lists the registered ones).

    Raises:
        ConfigError: one line, e.g. ``modality_args.NAME.bogus: not an argument of modality 'NAME'; it
            accepts: ...``.
    """
    from gcut3r.guidance.registry import get_modality_class, list_modalities

    registered = set(list_modalities())
    for name, args in modality_args.items():
        if name not in registered:
            continue
        accepted = modality_arguments(get_modality_class(name))
        for key, value in args.items():
            where = f"modality_args.{name}.{key}"
            if key not in accepted:
                raise ConfigError(
                    f"{where}: not an argument of modality {name!r}; it accepts: {', '.join(sorted(accepted))}"
                )
            problem = value_problem(value, accepted[key], GUIDANCE_LIMITS.get(key))
            if problem is not None:
                raise ConfigError(f"{where} = {value!r}: expected {problem}")
