"""CUT3R: a recurrent reconstruction model with a persistent state (Wang et al., CVPR 2025).

Letter legend: B batch, V views, N = h * w image tokens, S state tokens, L pose-memory slots,
E encoder width, D decoder width, H x W pixels (multiples of the patch size p).

Per view i (see ``_decode_view``):

1. **Encode.** The image goes through the ViT image encoder (``patch_embed``, ``enc_blocks``,
   ``enc_norm``), a ray map through the 2-block ray-map encoder; the view's feature f_i (B, N, E)
   is the image tokens, the ray tokens or their sum.
2. **Pose token.** View 0 uses the learned ``pose_token``; later views read one from the pose
   memory with the mean of f_i. It is prepended to the projected image tokens at RoPE position
   (-1, -1).
3. **Decode.** The image decoder (``dec_blocks``: image tokens read the state) and the state decoder
   (``dec_blocks_state``: the state reads the image tokens) run layer by layer *in parallel*, each
   layer consuming both streams' previous-layer outputs.
4. **Heads.** Point maps in the view's own frame and in the first view's frame, confidences,
   colour and the camera pose (see :mod:`gcut3r.backbone.heads.outputs`).
5. **Update.** The state and pose memory take the decoder's new values where ``img_mask & update``,
   and are reset to their initial values after the view where ``reset``.

Two ways to run a sequence, both official: ``mode="batched"`` (the official ``forward``, what the
demo and training use: all views encoded in one batch; once any view of the batch carries a ray
map, every token gets ``masked_img_token`` / ``masked_ray_map_token`` where it lacks an image / a
ray map) and ``mode="recurrent"`` (the official ``forward_recurrent``: views encoded one at a
time, no masked tokens). Streaming: :meth:`CUT3R.init_state`, :meth:`CUT3R.step`,
:meth:`CUT3R.query`.

Parameter names and shapes equal those of the official checkpoints.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import torch
from torch import Tensor, nn
from torch.utils.checkpoint import checkpoint

from gcut3r.backbone.config import CUT3RConfig
from gcut3r.backbone.heads import build_head
from gcut3r.backbone.pose_memory import PoseMemory
from gcut3r.backbone.state import RecurrentState, state_positions
from gcut3r.backbone.views import PreparedView, ViewError, prepare_view, prepare_views
from gcut3r.errors import ConfigError
from gcut3r.layers.block import Block
from gcut3r.layers.decoder_block import DecoderBlock
from gcut3r.layers.patch_embed import PatchEmbed, grid_positions
from gcut3r.layers.rope import RoPE2D

#: The recurrent state rules of :meth:`CUT3R.set_state_update`.
STATE_UPDATES = ("cut3r", "ttt3r")

Mode = Literal["batched", "recurrent"]
Output = dict[str, Tensor]


class CUT3R(nn.Module):
    """The CUT3R backbone and heads, checkpoint-compatible with the official release.

    Args:
        config: Architecture and numerics (see :class:`CUT3RConfig`); build named ones with
            :func:`gcut3r.create_model`.
    """

    def __init__(self, config: CUT3RConfig) -> None:
        super().__init__()
        self.config = config
        #: How the state takes a view's decoder output: ``"cut3r"`` (replaced, the official rule) or
        #: ``"ttt3r"`` (a per-token rate, :meth:`set_state_update`). Not part of the checkpoint.
        self.state_update = "cut3r"
        self._state_rate: Tensor | None = None
        c = config
        E, D = c.enc_embed_dim, c.dec_embed_dim
        # registration order reproduces the official state-dict key order
        self.pose_token = nn.Parameter(torch.randn(1, 1, D) * 0.02)
        self.masked_img_token = nn.Parameter(torch.randn(1, E) * 0.02)
        self.masked_ray_map_token = nn.Parameter(torch.randn(1, E) * 0.02)
        self.patch_embed = PatchEmbed(3, E, c.patch_size)
        self.patch_embed_ray_map = PatchEmbed(6, E, c.patch_size)
        self.rope = RoPE2D(c.rope_base)
        self.enc_blocks = nn.ModuleList(
            Block(E, c.enc_num_heads, c.mlp_ratio, self.rope, qk_fp16_rope=c.encoder_qk_fp16, norm_eps=c.norm_eps)
            for _ in range(c.enc_depth)
        )
        self.enc_norm = nn.LayerNorm(E, eps=c.norm_eps)
        self.decoder_embed = nn.Linear(E, D)
        self.dec_blocks = nn.ModuleList(
            DecoderBlock(D, c.dec_num_heads, c.mlp_ratio, self.rope, c.norm_im2_in_dec, c.norm_eps)
            for _ in range(c.dec_depth)
        )
        self.dec_norm = nn.LayerNorm(D, eps=c.norm_eps)
        self.enc_blocks_ray_map = nn.ModuleList(
            Block(E, c.ray_enc_num_heads, c.mlp_ratio, self.rope, norm_eps=c.norm_eps) for _ in range(c.ray_enc_depth)
        )
        self.enc_norm_ray_map = nn.LayerNorm(E, eps=c.norm_eps)
        self.pose_retriever = PoseMemory(c.local_mem_size, E, D, c.dec_num_heads, 2, c.mlp_ratio, c.norm_eps)
        self.register_tokens = nn.Embedding(c.state_size, E)
        self.decoder_embed_state = nn.Linear(E, D)
        self.dec_blocks_state = nn.ModuleList(
            DecoderBlock(D, c.state_dec_num_heads, c.mlp_ratio, self.rope, c.norm_im2_in_dec, c.norm_eps)
            for _ in range(c.dec_depth)
        )
        self.dec_norm_state = nn.LayerNorm(D, eps=c.norm_eps)
        self.downstream_head = build_head(c, self.rope)
        self._checkpointing = {"encoder": False, "ray_encoder": False, "decoder": False}
        #: Batched mode runs the heads of several views in one call of at most this many samples
        #: (1 = one call per view, as the official code does; the outputs are the same).
        self.max_head_batch = 64
        self.reset_parameters()

    # ------------------------------------------------------------------------------ set-up
    def reset_parameters(self) -> None:
        """Random initialisation in the style of the official code: Xavier-uniform linear layers
        with zero biases, unit LayerNorms, Xavier-uniform patch embeddings; convolutions (heads) and
        ``register_tokens`` keep the PyTorch defaults, the learned tokens N(0, 0.02) from
        ``__init__``. Only matters for models not loaded from a checkpoint."""
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.LayerNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        for pe in (self.patch_embed, self.patch_embed_ray_map):
            w = pe.proj.weight
            nn.init.xavier_uniform_(w.view(w.shape[0], -1))

    def set_gradient_checkpointing(
        self, encoder: bool = True, ray_encoder: bool = True, decoder: bool = True, head: bool = True
    ) -> None:
        """Recompute activations in the backward pass, per stage (only while training with grad).

        Args:
            encoder: Every image-encoder block.
            ray_encoder: Every ray-map encoder block.
            decoder: Every (state block, image block) layer pair of the decoders.
            head: Every DPT adapter (the linear head has nothing worth checkpointing).
        """
        self._checkpointing = {"encoder": encoder, "ray_encoder": ray_encoder, "decoder": decoder}
        self.downstream_head.gradient_checkpointing = head

    def _ckpt(self, stage: str) -> bool:
        return self._checkpointing[stage] and self.training and torch.is_grad_enabled()

    @property
    def dtype(self) -> torch.dtype:
        return self.pose_token.dtype

    @property
    def device(self) -> torch.device:
        return self.pose_token.device

    # ------------------------------------------------------------------------------ encoders
    def _run_blocks(self, blocks: nn.ModuleList, x: Tensor, pos: Tensor, stage: str) -> Tensor:
        for blk in blocks:
            x = checkpoint(blk, x, pos, use_reentrant=False) if self._ckpt(stage) else blk(x, pos)
        return x

    def encode_images(self, img: Tensor) -> tuple[Tensor, Tensor]:
        """Image encoder. img (B, 3, H, W) in [-1, 1] -> tokens (B, N, E), positions (B, N, 2)."""
        x, pos = self.patch_embed(img)
        return self.enc_norm(self._run_blocks(self.enc_blocks, x, pos, "encoder")), pos

    def encode_ray_maps(self, ray_map: Tensor) -> tuple[Tensor, Tensor]:
        """Ray-map encoder. ray_map (B, 6, H, W) channels-first -> tokens (B, N, E), positions."""
        x, pos = self.patch_embed_ray_map(ray_map)
        return self.enc_norm_ray_map(self._run_blocks(self.enc_blocks_ray_map, x, pos, "ray_encoder")), pos

    @staticmethod
    def _encode_where(encode: Callable[[Tensor], tuple[Tensor, Tensor]], x: Tensor, mask: Tensor) -> Tensor:
        """Encode the samples of x (B, C, H, W) where mask (B,) is True; zeros elsewhere -> (B, N, E)."""
        if bool(mask.all()):
            return encode(x)[0]
        tokens = encode(x[mask])[0]
        full = tokens.new_zeros(x.shape[0], *tokens.shape[1:])
        full[mask] = tokens
        return full

    def _features_recurrent(self, view: PreparedView) -> Tensor:
        """f_i of one view without masked tokens: image tokens + ray tokens where present. (B, N, E)"""
        feat: Tensor | None = None
        if view.img is not None:
            feat = self._encode_where(self.encode_images, view.img, view.img_mask)
        if view.ray_map is not None:
            ray = self._encode_where(self.encode_ray_maps, view.ray_map, view.ray_mask)
            feat = ray if feat is None else feat + ray
        assert feat is not None  # prepare_view guarantees an image or a ray map per sample
        return feat

    def _features_batched(self, views: list[PreparedView]) -> list[Tensor]:
        """f_i of all views, encoded together, with the official masked-token rule: V tensors (B, N, E)."""
        B = views[0].batch
        img_mask = torch.stack([v.img_mask for v in views]).flatten()  # (V B,) view-major
        ray_mask = torch.stack([v.ray_mask for v in views]).flatten()
        if not bool(img_mask.any()):
            raise ViewError(
                "mode='batched' needs at least one image in the sequence (as the official forward); "
                "use mode='recurrent' or model.query() for ray-map-only inputs"
            )
        imgs = torch.cat([v.img if v.img is not None else _nan_like_batch(views, v) for v in views])
        feat = self._encode_where(self.encode_images, imgs, img_mask)
        if bool(ray_mask.any()):
            rays = torch.cat([v.ray_map if v.ray_map is not None else _zeros_ray(views, v) for v in views])
            ray = self._encode_where(self.encode_ray_maps, rays, ray_mask)
            m_img = img_mask[:, None, None]
            m_ray = ray_mask[:, None, None]
            feat = torch.where(m_img, feat, self.masked_img_token) + torch.where(m_ray, ray, self.masked_ray_map_token)
        return list(feat.split(B))

    # ------------------------------------------------------------------------------ state
    def init_state(self, batch: int, device: torch.device | str | None = None) -> RecurrentState:
        """The initial state of a new sequence: ``decoder_embed_state(register_tokens)`` and the
        learned pose memory, for ``batch`` samples."""
        device = self.device if device is None else device
        tokens = self.register_tokens.weight[None].expand(batch, -1, -1).to(device)
        state_feat = self.decoder_embed_state(tokens)
        mem = self.pose_retriever.initial(batch).to(device)
        pos = state_positions(self.config.state_size, self.config.state_pe, batch, device)
        return RecurrentState(state_feat, pos, mem, state_feat, mem, 0)

    # ------------------------------------------------------------------------------ decoder
    def decode(
        self,
        state: RecurrentState,
        feat: Tensor,
        pos: Tensor,
        pose_feat: Tensor,
        need_state: bool = True,
        guidance: DecoderGuidance | None = None,
    ) -> tuple[Tensor | None, list[Tensor]]:
        """Run both decoders on one view.

        Args:
            state: Current state (its ``state_feat`` (B, S, D) and ``state_pos`` are read).
            feat: (B, N, E) encoder features f_i.
            pos: (B, N, 2) their grid positions.
            pose_feat: (B, 1, D) pose token.
            need_state: Compute the new state. The state decoder's last layer feeds only the new
                state, so it is skipped when False (the last view of a sequence whose state is
                not returned).
            guidance: Residuals at decoder positions (see :class:`DecoderGuidance`): for the image
                tokens ``before[p]`` (B, N, D) is added before block p (p = depth: after the last
                block, before ``dec_norm``), ``inside[p]`` inside block p after cross-attention;
                ``pose_token[p]`` (B, 1, D) to the pose token and ``state[p]`` (B, 1 or S, D) to
                the state tokens before block p. Its ``encoder`` entry is applied by the caller.
                Plain CUT3R passes None.

        Returns:
            new state tokens (B, S, D) (``dec_norm_state`` applied; None if not needed) and the
            decoder outputs ``[f_i (B, N, E), layer 1 (B, 1 + N, D), ..., layer depth normalised
            (B, 1 + N, D)]``.
        """
        B = feat.shape[0]
        pose_pos = torch.full((B, 1, 2), -1, dtype=pos.dtype, device=pos.device)
        x = torch.cat([pose_feat, self.decoder_embed(feat)], dim=1)
        xpos = torch.cat([pose_pos, pos], dim=1)
        s, spos = state.state_feat, state.state_pos
        outputs: list[Tensor] = [feat]
        g = guidance if guidance is not None else DecoderGuidance()
        before, inside, pose_res, state_res = g.before, g.inside, g.pose_token, g.state
        last = len(self.dec_blocks) - 1
        rates = self.state_update == "ttt3r" and need_state
        for blk in self.dec_blocks_state:
            blk.cross_attn.record_logits = rates
        for layer, (blk_state, blk_img) in enumerate(zip(self.dec_blocks_state, self.dec_blocks, strict=True)):
            if layer in before or layer in pose_res:
                x = _add_to_tokens(x, before.get(layer), pose_res.get(layer))
            if layer in state_res:
                s = s + state_res[layer]
            inject = _pad_pose_token(inside[layer]) if layer in inside else None
            run_state = need_state or layer < last
            if self._ckpt("decoder"):
                s_new = checkpoint(blk_state, s, x, spos, xpos, use_reentrant=False) if run_state else s
                x = checkpoint(blk_img, x, s, xpos, spos, inject, use_reentrant=False)
            else:
                s_new = blk_state(s, x, spos, xpos) if run_state else s
                x = blk_img(x, s, xpos, spos, inject)
            s = s_new
            outputs.append(x)
        if last + 1 in before or last + 1 in pose_res:
            x = _add_to_tokens(x, before.get(last + 1), pose_res.get(last + 1))
        if need_state and last + 1 in state_res:
            s = s + state_res[last + 1]
        if rates:  # TTT3R: sigmoid of the state's mean pre-softmax logit to the view's tokens
            logits = torch.stack([blk.cross_attn.logit_mean for blk in self.dec_blocks_state]).mean(0)
            self._state_rate = torch.sigmoid(logits.float())
            for blk in self.dec_blocks_state:
                blk.cross_attn.record_logits, blk.cross_attn.logit_mean = False, None
        outputs[-1] = self.dec_norm(x)
        return (self.dec_norm_state(s) if need_state else None), outputs

    def _decode_view(
        self,
        feat: Tensor,
        pos: Tensor,
        view: PreparedView,
        state: RecurrentState,
        learned_pose_token: bool,
        update_state: bool = True,
    ) -> tuple[Output, RecurrentState]:
        """Pose token, decoders, heads and (optionally) the state update for one encoded view.

        Args:
            learned_pose_token: Use ``pose_token`` (the first view of a sequence) instead of
                reading the pose token from the memory.
            update_state: Compute the next state; if False the input state is returned as is.
        """
        head_input, new_state = self._decode_tokens(feat, pos, view, state, learned_pose_token, update_state)
        return self.downstream_head(head_input, view.size, pos), new_state

    def _decode_tokens(
        self,
        feat: Tensor,
        pos: Tensor,
        view: PreparedView,
        state: RecurrentState,
        learned_pose_token: bool,
        update_state: bool = True,
    ) -> tuple[list[Tensor], RecurrentState]:
        """Steps 2, 3 and 5 of one view: the heads' input tokens and the next state. The view's
        guidance (:meth:`view_guidance`) is computed first: its ``encoder`` residual, if any, is
        added to f_i before the pose-memory query is taken, so the pose token, both decoders, the
        memory write and the heads all read the guided f_i.

        Returns:
            ``[f_i (B, N, E), mid (B, N, D), late (B, N, D), last (B, 1 + N, D)]`` and the new state
            (the input state if ``update_state`` is False).
        """
        guidance, context = self.view_guidance(view, state, advance=update_state)
        if guidance is not None and guidance.encoder is not None:
            feat = feat + guidance.encoder  # early fusion: everything below reads the guided f_i
        query = feat.mean(dim=1, keepdim=True)
        if learned_pose_token:
            pose_feat = self.pose_token.expand(feat.shape[0], -1, -1)
        else:
            pose_feat = self.pose_retriever.inquire(query, state.mem)
        new_state_feat, dec = self.decode(state, feat, pos, pose_feat, need_state=update_state, guidance=guidance)
        depth = self.config.dec_depth
        head_input = [dec[0], dec[depth * 2 // 4][:, 1:], dec[depth * 3 // 4][:, 1:], dec[depth]]
        if not update_state:
            return head_input, state
        assert new_state_feat is not None
        new_mem = self.pose_retriever.update_mem(state.mem, query, dec[depth][:, 0:1])
        rate = None
        if self.state_update == "ttt3r":  # fresh samples (new state, or just reset) take rate 1
            rate, self._state_rate = self._state_rate, None
        new_state = state.updated(new_state_feat, new_mem, view.update, view.reset, rate=rate)
        return head_input, (new_state if context is None else replace(new_state, context=context))

    def _heads_over_views(
        self, head_inputs: list[list[Tensor]], positions: list[Tensor], size: tuple[int, int]
    ) -> list[Output]:
        """Run the heads on several views of equal size in as few calls as ``max_head_batch`` allows.

        The heads act on each sample independently, so stacking the V views along the batch (V
        inputs of B samples -> calls of up to ``max_head_batch`` samples) gives the per-view
        outputs in fewer, larger kernels. ``head_inputs[v]`` as returned by :meth:`_decode_tokens`.
        """
        b = positions[0].shape[0]
        per_call = max(1, self.max_head_batch // max(b, 1))
        outputs: list[Output] = []
        for start in range(0, len(head_inputs), per_call):
            group = head_inputs[start : start + per_call]
            if len(group) == 1:
                outputs.append(self.downstream_head(group[0], size, positions[start]))
                continue
            stacked = [torch.cat([h[k] for h in group]) for k in range(len(group[0]))]
            out = self.downstream_head(stacked, size, torch.cat(positions[start : start + len(group)]))
            pieces = {k: v.split(b) for k, v in out.items()}
            outputs.extend({k: pieces[k][i] for k in out} for i in range(len(group)))
        return outputs

    def view_guidance(
        self, view: PreparedView, state: RecurrentState, advance: bool = True
    ) -> tuple[DecoderGuidance | None, Mapping[str, Tensor] | None]:
        """Extension point for prior guidance (G-CUT3R overrides it): decoder residuals for one
        view and the state's new ``context``. Plain CUT3R ignores priors: (None, None)."""
        return None, None

    # ------------------------------------------------------------------------------ public API
    def forward_sequence(
        self,
        views: Sequence[Mapping[str, Any]],
        mode: Mode = "batched",
        return_state: bool = False,
        state: RecurrentState | None = None,
    ) -> list[Output] | tuple[list[Output], list[RecurrentState]]:
        """Reconstruct a sequence of views.

        Args:
            views: V per-view dicts with the official keys (see :mod:`gcut3r.backbone.views`).
            mode: ``"batched"`` = official ``forward`` (all views encoded together, masked tokens when
                any ray map is present; needs at least one image); ``"recurrent"`` = official
                ``forward_recurrent`` (one view at a time, no masked tokens).
            return_state: Also return the V + 1 states (entry 0 initial, entry i + 1 after view i).
            state: Continue from this state instead of starting a new sequence (e.g. the next
                chunk of a long sequence in truncated back-propagation).

        Returns:
            V output dicts (see :func:`gcut3r.backbone.heads.outputs.assemble_outputs`), and the
            states if requested.
        """
        if mode not in ("batched", "recurrent"):
            raise ValueError(f"mode must be 'batched' or 'recurrent', got {mode!r}")
        prepared = prepare_views(views, self.config.patch_size, same_size=mode == "batched")
        if state is None:
            state = self.init_state(prepared[0].batch, prepared[0].device)
        elif state.batch != prepared[0].batch:
            raise ViewError(f"the views have batch size {prepared[0].batch} but the given state has {state.batch}")
        states = [state]
        feats = self._features_batched(prepared) if mode == "batched" else None
        outputs: list[Output] = []
        head_inputs: list[list[Tensor]] = []
        positions: list[Tensor] = []
        for i, view in enumerate(prepared):
            feat = feats[i] if feats is not None else self._features_recurrent(view)
            pos = _grid(view, self.config.patch_size)
            # the last view's new state is only computed when it is returned
            keep = return_state or i < len(prepared) - 1
            first = state.num_views == 0
            if mode == "batched":  # heads later, over all views at once (same sizes)
                head_input, state = self._decode_tokens(feat, pos, view, state, first, update_state=keep)
                head_inputs.append(head_input)
                positions.append(pos)
            else:
                out, state = self._decode_view(feat, pos, view, state, learned_pose_token=first, update_state=keep)
                outputs.append(out)
            if return_state:
                states.append(state)
        if head_inputs:
            outputs = self._heads_over_views(head_inputs, positions, prepared[0].size)
        return (outputs, states) if return_state else outputs

    def forward(
        self,
        views: Sequence[Mapping[str, Any]],
        mode: Mode = "batched",
        return_state: bool = False,
        state: RecurrentState | None = None,
    ) -> list[Output] | tuple[list[Output], list[RecurrentState]]:
        """Alias of :meth:`forward_sequence` (so ``model(views)`` works)."""
        return self.forward_sequence(views, mode=mode, return_state=return_state, state=state)

    def set_state_update(self, mode: str) -> CUT3R:
        """``"cut3r"`` (default, the official rule: the state decoder's output replaces the state)
        or ``"ttt3r"`` (training-free, after TTT3R: S_t = b * S_new + (1 - b) * S_{t-1} with a
        per-token rate b = sigmoid of the mean over state-decoder layers, heads and the view's
        tokens of the state tokens' pre-softmax cross-attention logits; b = 1 on a state's first
        view; the pose memory keeps its own rule). Returns the model."""
        if mode not in STATE_UPDATES:
            raise ConfigError(f"state update must be 'cut3r' or 'ttt3r', got {mode!r}")
        self.state_update = mode
        return self

    def compile_blocks(self, mode: str = "default", dynamic: bool | None = None) -> CUT3R:
        """The compiled fast path: ``torch.compile`` of every repeated block in place (encoder,
        decoder and head blocks, and the prior encoders of G-CUT3R); names and checkpoints are
        unchanged (:mod:`gcut3r.backbone.compile`). Returns the model."""
        from gcut3r.backbone.compile import compile_blocks

        compile_blocks(self, mode, dynamic)
        return self

    def step(self, view: Mapping[str, Any], state: RecurrentState | None = None) -> tuple[Output, RecurrentState]:
        """Process one view of a stream (official ``forward_recurrent`` semantics).

        Args:
            view: One view dict.
            state: The state after the previous view, or None to start a new sequence.

        Returns:
            The view's outputs and the new state. Memory does not grow with the stream length.
        """
        prepared = prepare_view(view, state.num_views if state is not None else 0, self.config.patch_size)
        if state is None:
            state = self.init_state(prepared.batch, prepared.device)
        elif state.batch != prepared.batch:
            raise ViewError(f"the view has batch size {prepared.batch} but the state has {state.batch}")
        feat = self._features_recurrent(prepared)
        pos = _grid(prepared, self.config.patch_size)
        return self._decode_view(feat, pos, prepared, state, learned_pose_token=state.num_views == 0)

    def query(self, view: Mapping[str, Any], state: RecurrentState) -> Output:
        """Predict what a camera given only by its ray map sees, from a state, without changing it
        (official ``inference_step``: e.g. to render novel views of the reconstructed scene).

        Args:
            view: Dict with ``ray_map`` (B, H, W, 6); ``ray_mask`` must be True for every sample.
            state: The state to read (e.g. after the last view of a sequence).
        """
        prepared = prepare_view({**view, "img_mask": False, "img": None}, state.num_views, self.config.patch_size)
        if not bool(prepared.ray_mask.all()):
            raise ViewError("query: every sample needs a ray map (ray_mask True)")
        if state.batch != prepared.batch:
            raise ViewError(f"query: the view has batch size {prepared.batch} but the state has {state.batch}")
        assert prepared.ray_map is not None
        feat, pos = self.encode_ray_maps(prepared.ray_map)
        return self._decode_view(feat, pos, prepared, state, learned_pose_token=False, update_state=False)[0]


@dataclass
class DecoderGuidance:
    """Residuals that prior guidance adds to CUT3R's streams for one view (B batch, N image tokens,
    S state tokens, E encoder width, D decoder width; position p = before decoder block p, p =
    depth: after the last block). Every entry is optional; None or empty = plain CUT3R there.

    Attributes:
        before: {p: (B, N, D)} added to the image tokens before block p (p = depth: after the last).
        inside: {p: (B, N, D)} added inside block p after cross-attention, before its MLP.
        pose_token: {p: (B, 1, D)} added to the pose token before block p (p = depth: before
            ``dec_norm``).
        state: {p: (B, 1, D) or (B, S, D)} added to the state tokens (broadcast over S) before
            state-decoder block p, so both decoders read it in layer p (p = depth: the new state,
            before ``dec_norm_state``).
        encoder: (B, N, E) added to the encoder features f_i before anything reads them (the
            pose-memory query, ``decoder_embed``, the heads' first input).
    """

    before: dict[int, Tensor] = field(default_factory=dict)
    inside: dict[int, Tensor] = field(default_factory=dict)
    pose_token: dict[int, Tensor] = field(default_factory=dict)
    state: dict[int, Tensor] = field(default_factory=dict)
    encoder: Tensor | None = None


def _add_to_tokens(x: Tensor, image: Tensor | None, pose: Tensor | None) -> Tensor:
    """x (B, 1 + N, D) with the pose token first; image (B, N, D) and pose (B, 1, D) residuals
    (either may be None) -> x with those tokens shifted."""
    head = x[:, :1] if pose is None else x[:, :1] + pose
    tail = x[:, 1:] if image is None else x[:, 1:] + image
    return torch.cat([head, tail], dim=1)


def _pad_pose_token(residual: Tensor) -> Tensor:
    """(B, N, D) -> (B, 1 + N, D) with zeros for the pose token."""
    return torch.cat([residual.new_zeros(residual.shape[0], 1, residual.shape[2]), residual], dim=1)


def _grid(view: PreparedView, patch: int) -> Tensor:
    """(B, N, 2) token grid positions of a view."""
    return grid_positions(view.batch, view.size[0] // patch, view.size[1] // patch, view.device)


def _nan_like_batch(views: list[PreparedView], view: PreparedView) -> Tensor:
    """Placeholder image batch for a view without images (never encoded: masked out)."""
    ref = next(v.img for v in views if v.img is not None)
    return torch.full((view.batch, *ref.shape[1:]), float("nan"), dtype=ref.dtype, device=ref.device)


def _zeros_ray(views: list[PreparedView], view: PreparedView) -> Tensor:
    """Placeholder ray maps for a view without ray maps (never encoded: masked out)."""
    ref = next(v.ray_map for v in views if v.ray_map is not None)
    return ref.new_zeros(view.batch, *ref.shape[1:])
