"""Guidance: builds the modality plugins and fuses their features into CUT3R's decoder.

Letter legend: B batch (B' the samples that carry at least one prior), N image tokens, S state
tokens, C modality width, E encoder width, D decoder width, p patch size.

Per view, for every tap t (a decoder position) and the samples that carry at least one prior:

    G_t = sum over present modalities m feeding t of  mask_m * F_{m, level(t)}      (B', N, C)

(level 0 = the stem tokens, level j = after block j of the modality's ViT; see ``Guidance.levels``
and ``GuidanceConfig.tap_levels``)

    residual_t = ZeroConv_t(G_t)                                                 (B', N, D)

and the decoder adds residual_t to the image tokens before block t. That is the paper; the
placement axes (``GuidanceConfig.streams``: also or instead the pose token and the state, from
the pooled G_t; ``GuidanceConfig.encoder_fusion``: into the encoder output) are documented with
their shapes in ``gcut3r/guidance/placement.py``. Samples without any prior get no residual.
Fusion variants (``GuidanceConfig.fusion``):

* ``zeroconv`` — the paper: per-modality ViT encoders, per-tap zero-initialised 1x1 convs
  (``GuidanceConfig.zero_conv="shared"``: one conv for every tap);
* ``conv`` — the same with PyTorch's default init (the paper's "w/o ZeroConv" row);
* ``pow3r`` — a Pow3R-style adaptation (from Pow3R's public code): each prior map is embedded
  per patch by an MLP (``Conv p x p`` = pixel-unshuffle + linear to 4D, GELU, linear to D), with no
  modality ViT; at each tap, every present modality's embedding goes through its own
  ``Mlp(D, D, D)`` (default init, no zero-init) and the sum is added *inside* image-decoder block
  t, after cross-attention and before the block's MLP (Pow3R's ``BlockInject`` position). Pow3R
  injects rays/depth into its encoder and a 12-number relative pose into its decoders; here every
  prior, pose included, keeps its plugin's dense encoding and enters CUT3R's image decoder.

``GuidanceConfig.shared_encoder`` replaces the per-modality ViTs by one: the stems of the present
priors are summed and encoded once. ``GuidanceConfig.stem_pre_conv`` puts a full-resolution 3x3
conv before every modality's patch stem.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor, nn

from gcut3r.backbone.config import CUT3RConfig
from gcut3r.backbone.model import DecoderGuidance
from gcut3r.backbone.views import PreparedView
from gcut3r.errors import ConfigError
from gcut3r.guidance.config import GuidanceConfig
from gcut3r.guidance.errors import PriorError
from gcut3r.guidance.modality import PriorContext
from gcut3r.guidance.placement import IMAGE, POSE_TOKEN, STATE, default_levels, last_tap
from gcut3r.guidance.registry import create_modality, get_modality_class, list_modalities
from gcut3r.layers.block import Block
from gcut3r.layers.mlp import Mlp
from gcut3r.layers.patch_embed import grid_positions
from gcut3r.layers.rope import RoPE2D
from gcut3r.layers.zero_conv import ZeroConv

SEQUENCE_INDEX = "guidance/sequence_index"
FIRST_VIEW = "guidance/on_first_view"


class PatchMlp(nn.Module):
    """Pow3R-style patch embedding: ``Linear(GELU(Conv_pxp(x)))``; a p x p stride-p convolution
    is the pixel-unshuffle + linear layer of Pow3R's patch MLP. (B, C_in, H, W) -> (B, N, D)."""

    def __init__(self, in_channels: int, dim: int, patch_size: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(in_channels, 4 * dim, patch_size, stride=patch_size)
        self.act = nn.GELU()
        self.fc = nn.Linear(4 * dim, dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc(self.act(self.proj(x.to(self.proj.weight.dtype)).flatten(2).transpose(1, 2)))


class Guidance(nn.Module):
    """The modalities and the fusion layers of G-CUT3R (state-dict prefix ``guidance.``).

    Args:
        backbone: The CUT3R config (decoder width and depth, patch size).
        config: Which modalities and which fusion.
    """

    def __init__(self, backbone: CUT3RConfig, config: GuidanceConfig) -> None:
        super().__init__()
        self.config = config
        self.patch_size = backbone.patch_size
        dim = backbone.dec_embed_dim
        width = config.embed_dim or dim
        heads = config.num_heads or backbone.dec_num_heads
        limit = last_tap(backbone.dec_depth, config.fusion)
        if config.taps and config.taps[-1] > limit:
            raise ConfigError(
                f"tap position {config.taps[-1]} is beyond the decoder: positions go from 0 (before the first "
                f"block) to {limit} for dec_depth {backbone.dec_depth} and fusion {config.fusion!r}"
            )
        if width % heads or (width // heads) % 4:
            raise ConfigError(f"guidance width {width} with {heads} heads: head dim must be an integer divisible by 4")
        own_encoder = config.fusion != "pow3r"
        typos = sorted(set(config.modality_args) - set(list_modalities()))
        if typos:
            raise ConfigError(
                f"modality_args names unknown modalities {typos}; registered: {', '.join(list_modalities())}"
            )
        modalities = {}
        for name in config.modalities:
            get_modality_class(name)  # an unknown name: the error lists the registered ones
            kwargs: dict[str, Any] = dict(
                embed_dim=width,
                encoder_depth=0 if config.shared_encoder else config.encoder_depth,
                num_heads=heads,
                mlp_ratio=config.mlp_ratio,
                patch_size=backbone.patch_size,
                build_encoder=own_encoder,
                rope_base=backbone.rope_base,
            )
            if config.stem_pre_conv:  # only then: plugins written before the option still build
                kwargs["pre_conv"] = config.stem_pre_conv
            kwargs.update(config.modality_args.get(name, {}))
            modalities[name] = create_modality(name, **kwargs)
            bad = [t for t in (modalities[name].taps or ()) if t not in config.taps]
            if bad:
                raise ConfigError(
                    f"modality {name!r} feeds taps {bad} that are not among the model's taps {config.taps}"
                )
        self.modalities = nn.ModuleDict(modalities)
        if config.shared_encoder:
            rope = RoPE2D(backbone.rope_base)
            self.shared_blocks = nn.ModuleList(
                Block(width, heads, config.mlp_ratio, rope) for _ in range(config.encoder_depth)
            )
        if config.fusion == "pow3r":
            self.pow3r_embed = nn.ModuleDict(
                {n: PatchMlp(m.in_channels, dim, backbone.patch_size) for n, m in modalities.items()}
            )
            self.pow3r_inject = nn.ModuleDict(
                {n: nn.ModuleList(Mlp(dim, dim, dim) for _ in config.taps) for n in modalities}
            )
        else:
            zero = config.fusion == "zeroconv"
            count = len(config.taps) if config.zero_conv == "per_tap" else min(1, len(config.taps))

            def convs(stream: str) -> nn.ModuleList:
                n = count if stream in config.streams else 0
                return nn.ModuleList(ZeroConv(width, dim, zero_init=zero) for _ in range(n))

            self.zero_convs = convs(IMAGE)  # empty when the image tokens get no residual
            if POSE_TOKEN in config.streams:
                self.pose_token_convs = convs(POSE_TOKEN)
            if STATE in config.streams:
                self.state_convs = convs(STATE)
            if config.encoder_fusion:
                self.encoder_conv = ZeroConv(width, backbone.enc_embed_dim, zero_init=zero)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Xavier-uniform linear layers with zero bias and unit LayerNorms in the modality
        encoders (like the backbone), PyTorch defaults for convolutions and the Pow3R MLPs, and
        zeros for the ZeroConvs of the ``zeroconv`` fusion."""
        pow3r = set(self.pow3r_inject.modules()) if hasattr(self, "pow3r_inject") else set()
        for m in self.modules():
            if isinstance(m, ZeroConv):
                m.reset_parameters()
            elif isinstance(m, nn.Linear) and m not in pow3r:
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.Linear | nn.Conv2d):
                m.reset_parameters()
            elif isinstance(m, nn.LayerNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    # ------------------------------------------------------------------ per view
    def _present(self, view: PreparedView) -> tuple[dict[str, Mapping[str, Any]], dict[str, Tensor]]:
        raw = view.raw.get("priors")
        if raw is None:
            return {}, {}
        if not isinstance(raw, Mapping):
            raise PriorError(
                f"view {view.index}: 'priors' must be a dict {{modality name: {{key: tensor}}}}, got {type(raw).__name__}"
            )
        priors, present = {}, {}
        for name, prior in raw.items():
            if name not in self.modalities:
                known = ", ".join(self.modalities)
                registered = ", ".join(list_modalities())
                raise PriorError(
                    f"view {view.index}: unknown prior {name!r}; this model reads {known} (registered modalities: {registered})"
                )
            if not isinstance(prior, Mapping):
                raise PriorError(
                    f"view {view.index}, prior '{name}': expected a dict of tensors, got {type(prior).__name__}"
                )
            mask = prior.get("mask")
            if mask is None:
                mask = torch.ones(view.batch, dtype=torch.bool, device=view.device)
            mask = torch.as_tensor(mask, device=view.device)
            if mask.dtype != torch.bool or mask.shape not in ((), (view.batch,)):
                raise PriorError(
                    f"view {view.index}, prior '{name}': 'mask' must be bool of shape ({view.batch},), got "
                    f"{tuple(mask.shape)} {mask.dtype}"
                )
            priors[name] = prior
            present[name] = mask.expand(view.batch)
        return priors, present

    def forward(
        self, view: PreparedView, sequence: Mapping[str, Tensor], advance: bool = True
    ) -> tuple[DecoderGuidance | None, dict[str, Tensor] | None]:
        """Decoder residuals for one view and the updated per-sample sequence context.

        Args:
            view: The validated view; priors are read from ``view.raw["priors"]``.
            sequence: The state's context from the previous views.
            advance: Update the sequence context (False for queries that do not change the state).
        """
        b, device = view.batch, view.device
        priors, present = self._present(view)
        seq_index = sequence.get(SEQUENCE_INDEX, torch.zeros(b, dtype=torch.long, device=device))
        ctx = PriorContext(view.index, view.size, b, present, seq_index, dict(sequence), {})
        active = {n: p for n, p in priors.items() if bool(present[n].any())}
        for name, prior in active.items():
            self.modalities[name].validate(prior, ctx)
        self._first_view_rule(active, present, ctx)
        for name, modality in self.modalities.items():
            modality.prepare(active.get(name), ctx)
        new_context = None
        if advance:
            new_context = dict(ctx.sequence)
            new_context[SEQUENCE_INDEX] = torch.where(view.reset, torch.zeros_like(seq_index), seq_index + 1)
        if not active:
            return None, new_context
        maps = {n: self.modalities[n].encode(p, ctx)[present[n]] for n, p in active.items()}
        any_prior = torch.stack([present[n] for n in active]).any(dim=0)
        if self.config.fusion == "pow3r":
            return DecoderGuidance(inside=self._pow3r(maps, present, b)), new_context
        grid = (view.size[0] // self.patch_size, view.size[1] // self.patch_size)
        return self._zeroconv(maps, present, any_prior, grid), new_context

    def _first_view_rule(self, active: Mapping[str, Any], present: dict[str, Tensor], ctx: PriorContext) -> None:
        """Refuse a prior with ``needs_first_view`` on a later view of a sample whose first view
        (view 0 or the first after a ``reset``) did not carry it; remember which samples did."""
        b, device = ctx.batch, ctx.sequence_index.device
        first = ctx.sequence_index == 0
        none = torch.zeros(b, dtype=torch.bool, device=device)
        for name, modality in self.modalities.items():
            if not modality.needs_first_view:
                continue
            key = f"{FIRST_VIEW}/{name}"
            here = present[name] if name in active else none
            carried = (ctx.sequence.get(key, none) & ~first) | (first & here)
            orphan = here & ~carried
            if bool(orphan.any()):
                raise PriorError(
                    f"{ctx.where(name)}: samples {orphan.nonzero().flatten().tolist()} give this prior but the first "
                    f"view of their sequence did not; {name!r} is relative to the first view (it defines the "
                    "reconstruction's frame), so give it on the first view too"
                )
            ctx.sequence[key] = carried

    def levels(self) -> list[int]:
        """Feature level read by each tap: ``GuidanceConfig.tap_levels``, or by default spread
        evenly over the encoder so that every block is used, ``round(k * depth / (T - 1))`` for the
        k-th of T taps (T = 1: the last level). With the paper's 5 taps and 4 blocks: levels 0
        (stem), 1, 2, 3, 4."""
        if self.config.tap_levels is not None:
            return list(self.config.tap_levels)
        return default_levels(self.config.encoder_depth, len(self.config.taps))

    def used_levels(self) -> int:
        """How many feature levels a view computes: the taps' and, with encoder fusion, the last."""
        top = self.levels() + ([self.config.encoder_depth] if self.config.encoder_fusion else [])
        return max(top) + 1

    def _feeds(self, name: str, tap: int) -> bool:
        taps = self.modalities[name].taps
        return taps is None or tap in taps

    def _feeds_encoder(self, name: str) -> bool:
        """Whether modality ``name`` feeds the early (encoder-output) fusion: unless it is restricted
        to some decoder taps."""
        return self.modalities[name].taps is None

    def _zeroconv(
        self, maps: dict[str, Tensor], present: dict[str, Tensor], any_prior: Tensor, grid: tuple[int, int]
    ) -> DecoderGuidance:
        """Residuals of every stream from the dense maps of the present samples.

        Args:
            maps: {modality: (B_m, C_in, H, W)} the maps of the samples that carry it.
            present: {modality: (B,) bool}.
            any_prior: (B,) bool, the B' samples that carry at least one prior.
            grid: (h, w) token grid, N = h w.
        """
        b = any_prior.shape[0]
        levels = self.levels()
        n_levels = self.used_levels()
        top = self.config.encoder_depth
        if self.config.shared_encoder:
            stems = {n: self.modalities[n].features(x, 1)[0] for n, x in maps.items()}
            summed = _scatter_sum(stems, present, b)[any_prior]
            feats = _run_blocks(self.shared_blocks, summed, n_levels, grid)
            per_tap: list[Tensor | None] = [feats[lvl] for lvl in levels]
            early: Tensor | None = feats[top] if self.config.encoder_fusion else None
        else:
            per_modality = {n: self.modalities[n].features(x, n_levels) for n, x in maps.items()}

            def summed_at(level: int, names: list[str]) -> Tensor | None:
                chosen = {n: per_modality[n][level] for n in names}
                return _scatter_sum(chosen, present, b)[any_prior] if chosen else None

            per_tap = [
                summed_at(levels[k], [n for n in per_modality if self._feeds(n, tap)])
                for k, tap in enumerate(self.config.taps)
            ]
            early = None
            if self.config.encoder_fusion:
                early = summed_at(top, [n for n in per_modality if self._feeds_encoder(n)])
        out = DecoderGuidance()
        pooled_streams = {
            stream: getattr(self, f"{stream}_convs") for stream in (POSE_TOKEN, STATE) if stream in self.config.streams
        }
        for k, tap in enumerate(self.config.taps):
            g = per_tap[k]
            if g is None:
                continue
            if len(self.zero_convs):
                out.before[tap] = _expand_rows(self.zero_convs[k % len(self.zero_convs)](g), any_prior, b)
            pooled = g.mean(dim=1, keepdim=True) if pooled_streams else None  # (B', 1, C)
            for stream, convs in pooled_streams.items():
                residual = _expand_rows(convs[k % len(convs)](pooled), any_prior, b)  # (B, 1, D)
                getattr(out, stream)[tap] = residual
        if early is not None:
            out.encoder = _expand_rows(self.encoder_conv(early), any_prior, b)  # (B, N, E)
        return out

    def _pow3r(self, maps: dict[str, Tensor], present: dict[str, Tensor], b: int) -> dict[int, Tensor]:
        embeds = {n: self.pow3r_embed[n](x) for n, x in maps.items()}
        out = {}
        for k, tap in enumerate(self.config.taps):
            chosen = {n: self.pow3r_inject[n][k](e) for n, e in embeds.items() if self._feeds(n, tap)}
            if chosen:
                out[tap] = _scatter_sum(chosen, present, b)
        return out


def _scatter_sum(features: dict[str, Tensor], present: dict[str, Tensor], b: int) -> Tensor:
    """Sum per-modality features of their present samples into a full batch: (B, N, C)."""
    total: Tensor | None = None
    for name, f in features.items():
        full = f.new_zeros(b, *f.shape[1:]).index_put((present[name],), f) if f.shape[0] != b else f
        total = full if total is None else total + full
    assert total is not None
    return total


def _expand_rows(x: Tensor, rows: Tensor, b: int) -> Tensor:
    """(B', N, D) rows of the samples where ``rows`` (B,) is True -> (B, N, D) with zeros elsewhere."""
    if x.shape[0] == b:
        return x
    return x.new_zeros(b, *x.shape[1:]).index_put((rows,), x)


def _run_blocks(blocks: nn.ModuleList, tokens: Tensor, levels: int, grid: tuple[int, int]) -> list[Tensor]:
    """Shared encoder on (B', N, C) tokens of an h x w grid: level 0 = the input, level k = after block k."""
    pos = grid_positions(tokens.shape[0], grid[0], grid[1], tokens.device)
    out = [tokens]
    for blk in blocks[: max(0, levels - 1)]:
        tokens = blk(tokens, pos)
        out.append(tokens)
    return out
