"""Training checkpoints: writes that never leave a half-written file (temporary name, then rename),
and reads that never run code (every resume goes through :func:`gcut3r.checkpoint.safe_load`)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO

from gcut3r.checkpoint import CheckpointError, safe_load

#: ``--ckpt_path`` values Lightning resolves to a local file itself.
SPECIAL_CKPT_PATHS = ("last", "best", "hpc", "registry")


def local_checkpoint_path(path: str | os.PathLike) -> Path:
    """A checkpoint path as a local file path (``file://`` stripped).

    Raises:
        CheckpointError: A remote URL (``http://``, ``s3://``, ...): remote checkpoints are never
            loaded (a pickle from the network is the easiest way to run someone else's code);
            download it and pass the local file, which is then loaded weights-only.
    """
    text = str(path)
    if text.startswith("file://"):
        return Path(text[len("file://") :])
    if "://" in text:
        raise CheckpointError(
            f"refused to load the remote checkpoint {text!r}: gcut3r loads checkpoints from local files only; "
            "download it first (curl -O / aws s3 cp / gsutil cp) and pass the local path"
        )
    return Path(text)


def load_training_checkpoint(path: str | os.PathLike, map_location: Any = "cpu") -> dict[str, Any]:
    """A Lightning checkpoint of ``gcut3r fit``, read weights-only whatever the environment says
    (``TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD`` cannot switch it off: ``weights_only`` is explicit)."""
    return safe_load(local_checkpoint_path(path), map_location=map_location)


def check_training_checkpoint(ckpt: dict[str, Any], path: str | os.PathLike) -> None:
    """Refuse a checkpoint Lightning cannot resume from (an inference checkpoint of ``gcut3r
    export``, an official CUT3R file): it has no ``pytorch-lightning_version`` / ``state_dict``."""
    if "pytorch-lightning_version" in ckpt and isinstance(ckpt.get("state_dict"), dict):
        return
    raise CheckpointError(
        f"--ckpt_path {str(path)!r} is not a training checkpoint (it has no Lightning trainer state: it is an "
        "inference or official checkpoint); --ckpt_path resumes a `gcut3r fit` run from its .ckpt files. To start "
        "training from these weights, set model.init_args.init_checkpoint to the file "
        f"(--model.init_args.init_checkpoint={path})"
    )


class AtomicCheckpointIO(TorchCheckpointIO):
    """Local checkpoints are written to ``<name>.tmp`` and renamed with ``os.replace`` (atomic on
    POSIX), so a killed run keeps the previous complete file. Remote paths (``s3://`` ...) use
    Lightning's default writer. Every read is :func:`load_training_checkpoint` (local, weights-only)."""

    def load_checkpoint(
        self, path: str | os.PathLike, map_location: Any | None = None, weights_only: bool | None = None
    ) -> dict[str, Any]:
        return load_training_checkpoint(path, map_location if map_location is not None else "cpu")

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | os.PathLike, storage_options: Any | None = None
    ) -> None:
        if "://" in str(path) and not str(path).startswith("file://"):
            return super().save_checkpoint(checkpoint, path, storage_options)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        torch.save(checkpoint, tmp)
        os.replace(tmp, path)
