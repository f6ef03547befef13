"""Where the guidance enters CUT3R: the placement axes of :class:`GuidanceConfig` and their checks.

Letter legend: B batch (B' the samples that carry at least one prior), N image tokens, S state
tokens, C modality width, E encoder width, D decoder width, L prior-encoder levels.

G_t (B', N, C) is the summed prior feature read at decoder tap t (``gcut3r/guidance/fusion.py``).
Every residual below is zero for samples without a prior, and every layer that produces one is a
``ZeroConv`` (zero-initialised unless ``fusion="conv"``), so a fresh ``zeroconv`` model equals
CUT3R bit for bit whatever the placement.

* ``streams`` — which decoder stream receives the residual at each tap:

  - ``image`` (the paper, eq. 5): ``ZeroConv_t(G_t)`` (B', N, D) is added to the N image tokens
    before image-decoder block t.
  - ``pose_token``: the pooled guidance g_t = mean over the N tokens of G_t (B', 1, C) goes through
    its own ``ZeroConv`` C -> D and is added to the pose token (B, 1, D) that CUT3R prepends to
    the image tokens (t = dec_depth: before ``dec_norm``, i.e. into the pose head's token and the
    pose-memory write).
  - ``state``: the same pooled g_t through another ``ZeroConv`` C -> D, (B', 1, D), broadcast over
    the S state tokens and added to the state before state-decoder block t (both decoders read
    the shifted state in layer t; t = dec_depth: to the new state before ``dec_norm_state``).
    The state tokens are learned memory slots without pixel correspondence, so there is no
    token-to-token map from G_t; the pooled residual is the minimal permutation-invariant one, and
    token-level guidance reaches the state anyway through the image tokens its cross-attention
    reads. The state persists: a view's residual acts on every later view. The state update
    rule (``img_mask & update``, ``reset``) is unchanged.

* ``encoder_fusion`` — early fusion: G_E = sum of the present modalities' last level L =
  ``encoder_depth`` (the full prior ViT; modalities restricted to some decoder taps do not feed
  it), ``ZeroConv_E`` C -> E, added to the encoder output f_i (B, N, E) (after ``enc_norm``, the
  ray-map sum and the masked tokens of batched mode; before ``decoder_embed``). Everything CUT3R
  derives from f_i then sees the guided f'_i: the pose-memory query mean_N f'_i (B, 1, E) that
  reads the pose token of views > 0 and is written to the memory with the decoder's pose output,
  both decoders (hence the new state), and the DPT head's first input. With ``taps: []`` it is
  the only fusion ("instead of" the decoder taps), otherwise it adds to them.

* ``zero_conv`` — ``per_tap`` (one layer per tap and stream) or ``shared`` (one per stream for
  every tap); the encoder layer is always its own (its width is E, not D).

* ``tap_levels`` — the prior-encoder level each tap reads (0 = stem tokens, j = after block j),
  one per tap; None = :func:`default_levels`. Applies to the per-modality and the shared encoder.
"""

from __future__ import annotations

import math

from gcut3r.errors import ConfigError

IMAGE, POSE_TOKEN, STATE = "image", "pose_token", "state"
#: Decoder streams a tap can feed, in the order they are stored.
STREAMS = (IMAGE, POSE_TOKEN, STATE)


#: The paper's decoder taps: before the first block and after each of the next four.
PAPER_TAPS = (0, 1, 2, 3, 4)


def last_tap(dec_depth: int, fusion: str) -> int:
    """The last decoder position a tap can have: ``dec_depth`` (after the last block), or
    ``dec_depth - 1`` for ``pow3r`` (which injects inside a block)."""
    return dec_depth - 1 if fusion == "pow3r" else dec_depth


def default_taps(dec_depth: int, fusion: str = "zeroconv") -> tuple[int, ...]:
    """The paper's taps (0..4) that a decoder of ``dec_depth`` blocks has: (0, 1, 2, 3) for a
    3-block decoder, (0, 1, 2) with ``pow3r`` there."""
    return tuple(t for t in PAPER_TAPS if t <= last_tap(dec_depth, fusion))


def default_levels(encoder_depth: int, taps: int) -> list[int]:
    """Levels spread evenly over the encoder so that every block is used: ``round(k * depth /
    (T - 1))`` for the k-th of T taps (T = 1: the last level). The paper's 5 taps and 4 blocks:
    levels 0 (stem), 1, 2, 3, 4."""
    if taps == 0:
        return []
    if taps == 1:
        return [encoder_depth]
    return [math.floor(k * encoder_depth / (taps - 1) + 0.5) for k in range(taps)]


def check_streams(streams: tuple[str, ...] | str) -> tuple[str, ...]:
    """The streams in their stored order; a one-line :class:`ConfigError` for unknown or repeated
    names or an empty list."""
    if isinstance(streams, str):
        streams = tuple(s.strip() for s in streams.split(",") if s.strip())
    streams = tuple(str(s) for s in streams)
    unknown = [s for s in streams if s not in STREAMS]
    if unknown or not streams or len(set(streams)) != len(streams):
        raise ConfigError(
            f"streams must be a non-empty list of distinct names from {list(STREAMS)} (default [image]), got {list(streams)}"
        )
    return tuple(s for s in STREAMS if s in streams)


def check_tap_levels(tap_levels: tuple[int, ...] | None, taps: tuple[int, ...], encoder_depth: int) -> None:
    """One level per tap, each in 0..encoder_depth (a one-line :class:`ConfigError` otherwise)."""
    if tap_levels is None:
        return
    if len(tap_levels) != len(taps):
        raise ConfigError(
            f"tap_levels needs one prior-encoder level per tap ({len(taps)} taps {list(taps)}), got {list(tap_levels)}; "
            f"e.g. {[encoder_depth] * len(taps)} for the last level everywhere, or null for the default spread"
        )
    bad = [lvl for lvl in tap_levels if not 0 <= lvl <= encoder_depth]
    if bad:
        raise ConfigError(
            f"tap_levels {bad} are not levels of a {encoder_depth}-block prior encoder: use 0 (stem tokens) to "
            f"{encoder_depth} (after the last block)"
        )


def check_combination(
    fusion: str,
    streams: tuple[str, ...],
    encoder_fusion: bool,
    tap_levels: tuple[int, ...] | None,
    taps: tuple[int, ...],
) -> None:
    """Refuse placements that a fusion variant or the tap list cannot honour."""
    if fusion == "pow3r":
        if streams != (IMAGE,):
            raise ConfigError(
                f"fusion='pow3r' injects into the image tokens only; set streams [image] (got {list(streams)})"
            )
        if encoder_fusion:
            raise ConfigError("fusion='pow3r' has no prior encoder to fuse early; set encoder_fusion false")
        if tap_levels is not None:
            raise ConfigError("fusion='pow3r' has no prior-encoder levels; set tap_levels null")
    if not taps and streams != (IMAGE,):
        raise ConfigError(
            f"streams {list(streams)} need decoder taps, but taps is empty (encoder fusion only); set streams [image] "
            "or give taps"
        )
