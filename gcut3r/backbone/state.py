"""The recurrent state that CUT3R carries from view to view.

Letter legend: B batch, S state tokens, D decoder width, L pose-memory slots.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import torch
from torch import Tensor


def state_positions(size: int, mode: str, batch: int, device: torch.device | str | None = None) -> Tensor | None:
    """RoPE positions of the S state tokens.

    ``"2d"``: token i sits at (i // w, i % w) with ``w = floor(sqrt(S))``, plus one if that is odd
    (S = 768 gives w = 28). ``"1d"``: (i, i). ``"none"``: no positions (returns None).

    Returns:
        (B, S, 2) int64, or None.
    """
    if mode == "none":
        return None
    i = torch.arange(size, device=device)
    if mode == "1d":
        pos = torch.stack((i, i), dim=-1)
    elif mode == "2d":
        width = math.isqrt(size)
        width += width % 2
        pos = torch.stack((i // width, i % width), dim=-1)
    else:
        raise ValueError(f"unknown state_pe {mode!r}; expected '2d', '1d' or 'none'")
    return pos[None].expand(batch, -1, -1).contiguous()


@dataclass(frozen=True)
class RecurrentState:
    """Everything CUT3R remembers about a sequence after some views (immutable; each step returns
    a new one, so memory stays flat however long the stream is).

    Attributes:
        state_feat: (B, S, D) state tokens in decoder space.
        state_pos: (B, S, 2) int64 RoPE positions of the state tokens, or None (``state_pe='none'``).
        mem: (B, L, 2D) pose memory.
        init_state_feat: (B, S, D) the initial state, restored by ``reset``.
        init_mem: (B, L, 2D) the initial pose memory, restored by ``reset``.
        num_views: Views processed so far (view 0 uses the learned pose token, later views read
            their pose token from ``mem``).
        context: Per-sample sequence values of extensions (G-CUT3R keeps e.g. the reference pose
            of pose priors here); name -> tensor with leading dimension B.
        fresh: (B,) bool, samples whose state is still the initial one (no view written since
            the state was created or since their last ``reset``); None: every sample is fresh
            exactly when ``num_views == 0``. A rate-based update (TTT3R) starts each fresh
            sample from the decoder output (rate 1), as on a new state.
    """

    state_feat: Tensor
    state_pos: Tensor | None
    mem: Tensor
    init_state_feat: Tensor
    init_mem: Tensor
    num_views: int = 0
    context: Mapping[str, Tensor] = field(default_factory=dict)
    fresh: Tensor | None = None

    @property
    def batch(self) -> int:
        return int(self.state_feat.shape[0])

    def fresh_mask(self) -> Tensor:
        """(B,) bool: the samples whose state is still the initial one (see ``fresh``)."""
        if self.fresh is not None:
            return self.fresh
        return torch.full((self.batch,), self.num_views == 0, dtype=torch.bool, device=self.state_feat.device)

    def detach(self) -> RecurrentState:
        """The same state cut from the autograd graph (truncated back-propagation): every tensor,
        the reset targets and the context included."""
        return replace(
            self,
            state_feat=self.state_feat.detach(),
            mem=self.mem.detach(),
            init_state_feat=self.init_state_feat.detach(),
            init_mem=self.init_mem.detach(),
            context={k: v.detach() for k, v in self.context.items()},
        )

    def to(self, device: torch.device | str) -> RecurrentState:
        """The state on another device."""
        move = lambda t: None if t is None else t.to(device)  # noqa: E731
        return RecurrentState(
            move(self.state_feat),
            move(self.state_pos),
            move(self.mem),
            move(self.init_state_feat),
            move(self.init_mem),
            self.num_views,
            {k: move(v) for k, v in self.context.items()},
            move(self.fresh),
        )

    def updated(
        self, new_state_feat: Tensor, new_mem: Tensor, update: Tensor, reset: Tensor, rate: Tensor | None = None
    ) -> RecurrentState:
        """The state after a view.

        Args:
            new_state_feat: (B, S, D) state decoder output for the view.
            new_mem: (B, L, 2D) memory after writing the view.
            update: (B,) bool, samples whose state is replaced (``img_mask & update``).
            reset: (B,) bool, samples reset to the initial state afterwards.
            rate: (B, S) per-token update rate in [0, 1] (TTT3R), or None: the decoder output
                replaces the state (CUT3R). Fresh samples (``fresh_mask``) take rate 1.
        """
        fresh = self.fresh_mask()
        if rate is not None and self.num_views > 0:  # TTT3R: S_t = b S_new + (1 - b) S_{t-1}, per token
            r_ = torch.where(fresh[:, None], torch.ones_like(rate), rate)[:, :, None].to(new_state_feat.dtype)
            new_state_feat = r_ * new_state_feat + (1 - r_) * self.state_feat
        u = update[:, None, None].to(new_state_feat.dtype)
        state_feat = new_state_feat * u + self.state_feat * (1 - u)
        mem = new_mem * u + self.mem * (1 - u)
        r = reset[:, None, None].to(state_feat.dtype)
        state_feat = self.init_state_feat * r + state_feat * (1 - r)
        mem = self.init_mem * r + mem * (1 - r)
        fresh = (fresh & ~update.to(fresh.device)) | reset.to(fresh.device)
        return replace(self, state_feat=state_feat, mem=mem, num_views=self.num_views + 1, fresh=fresh)
