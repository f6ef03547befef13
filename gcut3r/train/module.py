"""The LightningModule that fine-tunes (G-)CUT3R.

Batches are lists of V training views (see ``datamodules/views.py``) with leading batch B, or a
:class:`gcut3r.train.batch.ViewBatch` that also carries the data stream's statistics. Each
training step draws which priors every sample gets (:mod:`gcut3r.train.priors`), runs the model in
the official batched mode and applies the official loss (:mod:`gcut3r.train.loss`).
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter
from typing import Any, Literal

import lightning.pytorch as pl
import torch
from lightning.pytorch.utilities import rank_zero_warn
from torch import Tensor

from gcut3r.backbone.config import get_preset
from gcut3r.backbone.heads.quaternion_norm import last_pose_layer, raw_quaternion_norm, rescale_quaternion
from gcut3r.backbone.model import CUT3R
from gcut3r.checkpoint import checkpoint_available, load_model
from gcut3r.errors import ConfigError, InputError, MissingFileError
from gcut3r.guidance.combinations import all_combinations, normalise, short_label
from gcut3r.guidance.config import GuidanceConfig
from gcut3r.guidance.model import GCUT3R
from gcut3r.train.batch import ViewBatch, unpack
from gcut3r.train.dataset_metrics import DatasetMetrics
from gcut3r.train.freeze import FreezePolicy, apply_freeze
from gcut3r.train.images import log_sample_image
from gcut3r.train.loss import CUT3RLoss, LossConfig
from gcut3r.train.metrics import sequence_metrics
from gcut3r.train.optim import OptimConfig, build_optimizer
from gcut3r.train.priors import PriorSampler, PriorSampling


class GCUT3RModule(pl.LightningModule):
    """Fine-tuning of CUT3R / G-CUT3R with the official criterion.

    Args:
        preset: Backbone preset when no ``init_checkpoint`` is given (random weights), e.g.
            ``cut3r_512_dpt``, ``cut3r_tiny_dpt``.
        init_checkpoint: Official CUT3R (e.g. ``cut3r_512_dpt_4_64.pth``) or gcut3r checkpoint to
            start from; its architecture replaces ``preset``.
        guidance: Priors and fusion (see ``recipes/guidance/paper.yaml``); null = plain CUT3R.
        freeze: ``none`` | ``encoder`` (official) | ``backbone`` (only the guidance trains).
        freeze_regex: Also freeze parameters whose name matches one of these regular expressions.
        train_regex: Then un-freeze parameters matching one of these.
        priors: How training draws prior combinations (default: the 2^M combinations uniformly).
        loss: Criterion hyper-parameters (defaults: official).
        optim: AdamW and the warm-up + cosine schedule (defaults: lr 1e-5, paper).
        gradient_checkpointing: Recompute activations of encoder, decoder and DPT blocks.
        mode: ``batched`` (official training forward) or ``recurrent``.
        val_prior_sets: Combinations evaluated in validation, e.g. ``[none, K, P, D, KPD]``
            (default: all).
        val_simulate: Simulated (noisy) priors in validation; False = exact ground truth.
        tbptt_chunk: Views per chunk for truncated back-propagation through the state on long
            sequences (manual optimisation: gradients of all chunks accumulate, state detached
            between chunks, one optimiser step per batch). Set the trainer's
            ``gradient_clip_val`` to null and use ``tbptt_grad_clip``.
        tbptt_grad_clip: Gradient-norm clip in TBPTT mode.
        log_images_every_n_steps: Log a depth / confidence panel of sample 0 every N steps (0 = off).
        seed: Seed of the prior draws and simulation noise (with the step and the rank).
        compile: ``torch.compile`` the repeated blocks (:mod:`gcut3r.backbone.compile`): slower
            first steps while it compiles (one graph per block type and shape class), then
            faster ones; parameter names and checkpoints unchanged.
        quaternion_norm_max: After an optimiser step whose views' mean raw quaternion norm (the
            pose head's output before normalising, logged as ``train/raw_quaternion_norm``)
            exceeds this, rescale the pose head's quaternion rows to norm 1
            (:mod:`gcut3r.backbone.heads.quaternion_norm`: no output changes, the rotation's
            gradient is restored; a head that does not yet see the rotation otherwise drifts
            to |q| >> 1 and stops learning it). None: as the official training (no rescale).
    """

    def __init__(
        self,
        preset: str = "cut3r_512_dpt",
        init_checkpoint: str | None = None,
        guidance: GuidanceConfig | None = None,
        freeze: FreezePolicy = "encoder",
        freeze_regex: list[str] | None = None,
        train_regex: list[str] | None = None,
        priors: PriorSampling | None = None,
        loss: LossConfig | None = None,
        optim: OptimConfig | None = None,
        gradient_checkpointing: bool = False,
        mode: Literal["batched", "recurrent"] = "batched",
        val_prior_sets: list[str] | None = None,
        val_simulate: bool = False,
        tbptt_chunk: int | None = None,
        tbptt_grad_clip: float = 1.0,
        log_images_every_n_steps: int = 0,
        seed: int = 0,
        compile: bool = False,
        quaternion_norm_max: float | None = None,
    ) -> None:
        super().__init__()
        # plain dicts come back from a checkpoint's hyper-parameters (load_from_checkpoint)
        if isinstance(guidance, dict):
            guidance = GuidanceConfig.from_dict(guidance)
        if isinstance(priors, dict):
            priors = PriorSampling(**priors)
        if isinstance(loss, dict):
            loss = LossConfig(**loss)
        if isinstance(optim, dict):
            optim = OptimConfig(**optim)
        if quaternion_norm_max is not None and not quaternion_norm_max >= 1.0:
            raise ConfigError(f"model.init_args.quaternion_norm_max must be >= 1 (or null), got {quaternion_norm_max}")
        self.model = self._build(preset, init_checkpoint, guidance)
        counts = apply_freeze(self.model, freeze, freeze_regex or (), train_regex or ())
        if gradient_checkpointing:
            self.model.set_gradient_checkpointing()
        if compile:
            self.model.compile_blocks()
        self.quaternion_norm_max = quaternion_norm_max
        self._quaternion_norm_sum: Tensor | None = None  # over the training views of this step
        self._quaternion_norm_count = 0
        last_pose_layer(self.model).register_forward_hook(self._record_quaternion_norm)
        self.criterion = CUT3RLoss(loss)
        self.optim_config = optim or OptimConfig()
        self.mode = mode
        self.seed = seed
        self.tbptt_chunk = tbptt_chunk
        self.tbptt_grad_clip = tbptt_grad_clip
        self.log_images_every_n_steps = log_images_every_n_steps
        self.automatic_optimization = tbptt_chunk is None
        modalities = dict(self.model.guidance.modalities) if isinstance(self.model, GCUT3R) else {}
        self.sampler = PriorSampler(modalities, priors) if modalities else None
        policy = (priors or PriorSampling()).non_metric  # validation treats non-metric data as training does
        self.val_sampler = (
            PriorSampler(modalities, PriorSampling(simulate=val_simulate, non_metric=policy)) if modalities else None
        )
        names = list(modalities)
        sets = val_prior_sets if val_prior_sets is not None else all_combinations(names)
        self.val_sets = [normalise(k, names) for k in sets]
        self.prior_mix: Counter[str] = Counter()
        self.stream_skipped: dict[int, int] = {}
        self.dataset_metrics = DatasetMetrics()
        self._start_evaluation()
        self.skipped_steps = 0
        self._last_step_time: float | None = None
        self.parameter_counts = counts
        # plain data only (checkpoints stay loadable with weights_only=True), keyed like __init__
        # so that LightningCLI can re-parse them when resuming with --ckpt_path
        self.save_hyperparameters(
            {
                "preset": preset,
                "init_checkpoint": init_checkpoint,
                "guidance": guidance.to_dict() if guidance is not None else None,
                "freeze": freeze,
                "freeze_regex": freeze_regex,
                "train_regex": train_regex,
                "priors": dataclasses.asdict(priors) if priors is not None else None,
                "loss": dataclasses.asdict(self.criterion.config),
                "optim": dataclasses.asdict(self.optim_config),
                "gradient_checkpointing": gradient_checkpointing,
                "mode": mode,
                "val_prior_sets": val_prior_sets,
                "val_simulate": val_simulate,
                "tbptt_chunk": tbptt_chunk,
                "tbptt_grad_clip": tbptt_grad_clip,
                "log_images_every_n_steps": log_images_every_n_steps,
                "seed": seed,
                "quaternion_norm_max": quaternion_norm_max,
            }
        )

    @staticmethod
    def _build(preset: str, init_checkpoint: str | None, guidance: GuidanceConfig | None) -> CUT3R:
        if init_checkpoint:
            if not checkpoint_available(init_checkpoint):
                raise MissingFileError(
                    f"model.init_args.init_checkpoint: no file {init_checkpoint!r}. The official CUT3R checkpoints "
                    "are linked from https://github.com/CUT3R/CUT3R; set the path or use a preset without it"
                )
            return load_model(init_checkpoint, guidance=guidance).train()
        config = get_preset(preset)
        return GCUT3R(config, guidance) if guidance is not None else CUT3R(config)

    # ------------------------------------------------------------------ helpers
    def _generator(self, batch_counter: int, salt: int = 0) -> torch.Generator:
        """CPU generator for prior draws: a function of (seed, batch counter, rank, salt) only,
        so that a resumed run draws what an uninterrupted one would."""
        rank = self.global_rank if self._trainer is not None else 0
        return torch.Generator().manual_seed(((self.seed * 1_000_003 + batch_counter) * 1009 + rank) * 7 + salt)

    def _batch_counter(self) -> int:
        return int(self.trainer.fit_loop.epoch_loop.batch_progress.total.ready)

    def _all_finite(self, loss: Tensor) -> bool:
        flag = torch.tensor(float(torch.isfinite(loss).item()), device=loss.device)
        return bool(self.trainer.strategy.reduce(flag, reduce_op="min") > 0.5)

    def _log_step(self, loss: Tensor, details: dict[str, float], views: list) -> None:
        b, v = views[0]["img"].shape[0], len(views)
        now = time.perf_counter()
        if self._last_step_time is not None:
            self.log("train/views_per_s", b * v / max(now - self._last_step_time, 1e-9), prog_bar=True, batch_size=b)
        self._last_step_time = now
        self.log("train/loss", loss.detach(), prog_bar=True, batch_size=b)
        self.log_dict({f"train/{k}": val for k, val in details.items() if k != "total"}, batch_size=b)
        if self.prior_mix:
            total = sum(self.prior_mix.values())
            self.log_dict(
                {f"train/prior_mix/{short_label(k)}": n / total for k, n in self.prior_mix.items()}, batch_size=b
            )

    # ------------------------------------------------------------------ training
    def _track_stream(self, stats: Tensor | None, batch_size: int) -> None:
        """Samples the data stream skipped (unreadable shards, missing fields), per worker."""
        if stats is not None:
            self.stream_skipped[int(stats[0])] = int(stats[1])
            self.log("data/skipped_samples", float(sum(self.stream_skipped.values())), batch_size=batch_size)

    def on_train_epoch_end(self) -> None:
        if self.stream_skipped:
            skipped = sum(self.stream_skipped.values())
            if skipped:
                rank_zero_warn(
                    f"the data stream skipped {skipped} unreadable samples so far (see data/skipped_samples)"
                )

    def training_step(self, batch: ViewBatch | list[dict[str, Any]], batch_idx: int) -> Tensor | None:
        views, stats = unpack(batch)
        self._track_stream(stats, views[0]["img"].shape[0])
        if self.sampler is not None:
            views, drawn = self.sampler.apply(views, self._generator(self._batch_counter()))
            self.prior_mix.update(k for row in drawn[:1] for k in row)
        if not self.automatic_optimization:
            return self._tbptt_step(views)
        preds = self.model.forward_sequence(views, mode=self.mode)
        loss, details = self.criterion(views, preds)
        if not self._all_finite(loss):
            self.skipped_steps += 1
            self.log("train/skipped_steps", float(self.skipped_steps), batch_size=views[0]["img"].shape[0])
            return None  # no backward, no optimiser step, on every rank
        self._log_step(loss, details, views)
        self._maybe_log_image(views, preds)
        return loss

    def _record_quaternion_norm(self, module: torch.nn.Module, inputs: Any, output: Tensor) -> None:
        """Forward hook of the pose head's last layer: add up the mean raw quaternion norm of each
        training view (a tensor, constant memory; read once per step in :meth:`on_train_batch_end`)."""
        if module.training:
            norm = raw_quaternion_norm(output.detach()).mean()
            self._quaternion_norm_sum = norm if self._quaternion_norm_sum is None else self._quaternion_norm_sum + norm
            self._quaternion_norm_count += 1

    def on_train_batch_end(self, outputs: Any, batch: Any, batch_idx: int) -> None:
        if self._quaternion_norm_sum is None:
            return
        norm = (self._quaternion_norm_sum / self._quaternion_norm_count).float()
        self._quaternion_norm_sum, self._quaternion_norm_count = None, 0
        if self.quaternion_norm_max is None:
            self.log("train/raw_quaternion_norm", norm, batch_size=1)  # a tensor: no host sync per step
            return
        if self.trainer.world_size > 1:
            norm = self.trainer.strategy.reduce(norm, reduce_op="mean")  # every rank rescales alike
        self.log("train/raw_quaternion_norm", norm, batch_size=1)
        value = float(norm)
        layer = last_pose_layer(self.model)
        if value > self.quaternion_norm_max and layer.weight.requires_grad:
            optimizer = self.optimizers()
            optimizer = optimizer[0] if isinstance(optimizer, list) else optimizer
            rescale_quaternion(layer, 1.0 / value, getattr(optimizer, "optimizer", optimizer))

    def _tbptt_step(self, views: list[dict[str, Any]]) -> Tensor | None:
        opt = self.optimizers()
        sched = self.lr_schedulers()
        chunk = int(self.tbptt_chunk or len(views))
        pieces = [views[i : i + chunk] for i in range(0, len(views), chunk)]
        reference = views[0]["camera_pose"]
        opt.zero_grad()
        state, total, details = None, 0.0, {}
        for piece in pieces:
            preds, states = self.model.forward_sequence(piece, mode=self.mode, return_state=True, state=state)
            loss, details = self.criterion(piece, preds, reference_c2w=reference)
            if not self._all_finite(loss):
                opt.zero_grad()
                self.skipped_steps += 1
                self.log("train/skipped_steps", float(self.skipped_steps), batch_size=views[0]["img"].shape[0])
                return None
            self.manual_backward(loss / len(pieces))
            total = total + loss.detach() / len(pieces)
            state = states[-1].detach()
        self.clip_gradients(opt, gradient_clip_val=self.tbptt_grad_clip, gradient_clip_algorithm="norm")
        if self._grads_finite():
            opt.step()
        sched.step()
        self._log_step(torch.as_tensor(total), details, views)
        return torch.as_tensor(total)

    def _grads_finite(self) -> bool:
        grads = [p.grad for p in self.model.parameters() if p.grad is not None]
        ok = all(bool(torch.isfinite(g).all()) for g in grads)
        if not ok:
            for p in self.model.parameters():
                p.grad = None  # AdamW skips parameters without gradient: nothing non-finite is written
            self.skipped_steps += 1
        return ok

    def on_before_optimizer_step(self, optimizer: torch.optim.Optimizer) -> None:
        if self.automatic_optimization:
            self._grads_finite()

    def _maybe_log_image(self, views: list, preds: list) -> None:
        n = self.log_images_every_n_steps
        if n and self.global_step % n == 0 and self.global_rank == 0:
            log_sample_image(self.trainer, views, preds, self.global_step)

    # ------------------------------------------------------------------ validation / test
    def _evaluate(self, batch: ViewBatch | list[dict[str, Any]], batch_idx: int, stage: str) -> None:
        views, stats = unpack(batch)
        if stats is not None:
            self.eval_skipped[int(stats[0])] = int(stats[1])
            self.eval_notes = self.eval_notes or list(getattr(batch, "notes", []))
        if not views:
            return  # a batch of statistics only (skips after the stream's last full batch)
        self.eval_batches += 1
        batch = views
        b = batch[0]["img"].shape[0]
        l2_all = []
        for k, key in enumerate(self.val_sets):
            views = batch
            if self.val_sampler is not None:
                combos = [[key] * b for _ in batch]
                views, _ = self.val_sampler.apply(batch, self._generator(batch_idx, salt=k + 1), combos=combos)
            preds = self.model.forward_sequence(views, mode=self.mode)
            metrics = sequence_metrics(views, preds)
            loss, _ = self.criterion(views, preds)
            label = short_label(key)
            if isinstance(views[0].get("dataset"), (list, tuple)):
                self.dataset_metrics.add(list(views[0]["dataset"]), label, metrics)
            self.log_dict(
                {f"{stage}/{label}/{name}": value.mean() for name, value in metrics.items()}
                | {f"{stage}/{label}/loss": loss},
                sync_dist=True,
                batch_size=b,
            )
            l2_all.append(metrics["L2"].mean())
        self.log(f"{stage}/L2", torch.stack(l2_all).mean(), sync_dist=True, batch_size=b, prog_bar=stage == "val")

    def validation_step(self, batch: ViewBatch | list[dict[str, Any]], batch_idx: int) -> None:
        self._evaluate(batch, batch_idx, "val")

    def test_step(self, batch: ViewBatch | list[dict[str, Any]], batch_idx: int) -> None:
        self._evaluate(batch, batch_idx, "test")

    def _start_evaluation(self) -> None:
        self.eval_batches, self.eval_skipped, self.eval_notes = 0, {}, []
        self.dataset_metrics.clear()

    def _end_evaluation(self, stage: str) -> None:
        """Log the samples the evaluation stream skipped; refuse an evaluation that saw none (all
        ranks together): metrics of zero batches would silently be absent."""
        device = self.device
        seen = self.trainer.strategy.reduce(torch.tensor(float(self.eval_batches), device=device), reduce_op="sum")
        skipped = self.trainer.strategy.reduce(
            torch.tensor(float(sum(self.eval_skipped.values())), device=device), reduce_op="sum"
        )
        per_dataset = self.dataset_metrics.reduce(device)  # collective: before any early return
        if not self.trainer.sanity_checking:
            self.log(f"{stage}/skipped_samples", skipped, batch_size=1)
            for name, value in per_dataset.items():  # already reduced over ranks
                self.log(f"{stage}/{name}", value, batch_size=1, rank_zero_only=True)
        if float(seen) == 0 and float(skipped) > 0:
            raise InputError(
                f"{stage}: no sample of the {stage} data decodes ({int(skipped)} skipped; first problems: "
                f"{'; '.join(self.eval_notes) or 'unknown'}); rewrite the shards or drop them from the recipe"
            )

    def on_validation_epoch_start(self) -> None:
        self._start_evaluation()

    def on_validation_epoch_end(self) -> None:
        self._end_evaluation("val")

    def on_test_epoch_start(self) -> None:
        self._start_evaluation()

    def on_test_epoch_end(self) -> None:
        self._end_evaluation("test")

    # ------------------------------------------------------------------ optimisation / checkpoints
    def configure_optimizers(self):
        total = int(self.trainer.estimated_stepping_batches)
        opt, sched = build_optimizer(self.model, self.optim_config, max(total, 1))
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        guidance = self.model.guidance_config.to_dict() if isinstance(self.model, GCUT3R) else None
        checkpoint["gcut3r"] = {"config": self.model.config.to_dict(), "guidance": guidance}
        checkpoint["gcut3r_training"] = {"skipped_steps": self.skipped_steps, "prior_mix": dict(self.prior_mix)}

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        state = checkpoint.get("gcut3r_training", {})
        self.skipped_steps = int(state.get("skipped_steps", 0))
        self.prior_mix = Counter(state.get("prior_mix", {}))
