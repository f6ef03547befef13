"""A run's logged metrics as a JSON file, written when fit, validate or test ends.

``MetricsFile`` writes ``<dirpath>/<stage>.json`` (``fit``, ``validate`` or ``test``)::

    {"stage": "validate", "global_step": 0, "epoch": 0, "ckpt_path": "runs/x/checkpoints/last.ckpt",
     "metrics": {"val/none/L2": 0.81, ...}, "finite": true}

(``global_step`` is the trainer's: the step reached by ``fit``; ``validate`` and ``test`` do not
restore it, ``ckpt_path`` says which weights they ran.)

``metrics`` holds every scalar in ``trainer.callback_metrics`` as a float: after ``validate`` /
``test`` the epoch means of what the module logged (``val/<combination>/<metric>``,
``val/<dataset>/<combination>/<metric>``, ``val/L2``); after ``fit`` the last logged training
values and the metrics of the last validation. The fit file is written when ``Trainer.fit``
returns normally (after the last checkpoint is saved; also when a run resumed from a finished
checkpoint has nothing left to train), never when it is interrupted or fails, so its presence
says that the run finished. Files are
replaced atomically (a reader never sees half a file); only global rank 0 writes.

In a recipe::

    trainer:
      callbacks:
        - class_path: gcut3r.train.results.MetricsFile
          init_args: {dirpath: runs/x/metrics}   # null: <trainer.default_root_dir>/metrics
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import Callback


def scalar_metrics(metrics: dict[str, Any]) -> dict[str, float]:
    """The scalar entries of a metrics dict (0-d tensors, one-element tensors, numbers) as floats,
    sorted by key; non-finite values are kept (NaN, inf) so that a diverged run shows as such."""
    out: dict[str, float] = {}
    for key in sorted(metrics):
        value = metrics[key]
        if isinstance(value, torch.Tensor):
            if value.numel() != 1:
                continue
            value = value.detach().float().cpu().item()
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        out[key] = float(value)
    return out


def write_json_atomic(path: Path, payload: Any) -> None:
    """Write ``payload`` as JSON to ``path`` through ``<path>.tmp`` and ``os.replace``. NaN and
    infinities are written as ``NaN`` / ``Infinity`` (Python's json reads them back)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1, allow_nan=True))
    os.replace(tmp, path)


class MetricsFile(Callback):
    """Write the logged metrics to ``<dirpath>/<stage>.json`` when fit, validate or test ends.

    Args:
        dirpath: Folder of the files (None: ``<trainer.default_root_dir>/metrics``).
    """

    def __init__(self, dirpath: str | None = None) -> None:
        self.dirpath = dirpath

    def path(self, trainer: pl.Trainer, stage: str) -> Path:
        """Where the file of ``stage`` goes."""
        root = Path(self.dirpath) if self.dirpath is not None else Path(trainer.default_root_dir) / "metrics"
        return root / f"{stage}.json"

    def _write(self, trainer: pl.Trainer, stage: str) -> None:
        if not trainer.is_global_zero:
            return
        metrics = scalar_metrics(dict(trainer.callback_metrics))
        payload = {
            "stage": stage,
            "global_step": int(trainer.global_step),
            "epoch": int(trainer.current_epoch),
            "ckpt_path": str(trainer.ckpt_path) if trainer.ckpt_path else None,
            "metrics": metrics,
            "finite": all(math.isfinite(v) for v in metrics.values()),
        }
        write_json_atomic(self.path(trainer, stage), payload)

    def on_fit_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._write(trainer, "fit")

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.sanity_checking or trainer.state.fn != "validate":
            return  # validation inside fit ends up in fit.json
        self._write(trainer, "validate")

    def on_test_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._write(trainer, "test")
