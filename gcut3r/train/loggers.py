"""Loggers with gcut3r's defaults."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from lightning.pytorch.loggers import CSVLogger as _LightningCSVLogger
from lightning.pytorch.loggers import WandbLogger as _LightningWandbLogger


def wandb_key_configured() -> bool:
    """True when W&B can log online: ``WANDB_API_KEY`` is set or ``wandb login`` stored a key."""
    if os.environ.get("WANDB_API_KEY"):
        return True
    netrc = Path(os.environ.get("NETRC", Path.home() / ".netrc"))
    return netrc.is_file() and "api.wandb.ai" in netrc.read_text(errors="ignore")


class WandbLogger(_LightningWandbLogger):
    """Lightning's WandbLogger, online when an API key is configured and offline otherwise (the
    run can be synced later with ``wandb sync``). ``WANDB_MODE=disabled`` turns it off (tests).
    In a recipe, a null ``save_dir`` / ``name`` become ``trainer.default_root_dir`` and its last
    folder name (:func:`gcut3r.train.cli.place_outputs`).

    Args:
        name: Run name (None: W&B picks one).
        save_dir: Folder of the local W&B files (None: the current folder).
        offline: Force offline (True) or online (False); None decides from the key.
        **kwargs: Lightning's WandbLogger arguments (project, version, log_model, ...).
    """

    def __init__(
        self, name: str | None = None, save_dir: str | None = None, offline: bool | None = None, **kwargs: Any
    ) -> None:
        offline = (not wandb_key_configured()) if offline is None else offline
        super().__init__(name=name, save_dir=save_dir if save_dir is not None else ".", offline=offline, **kwargs)


class CSVLogger(_LightningCSVLogger):
    """Lightning's CSVLogger whose ``save_dir`` may be left out of a recipe: it then becomes the
    trainer's ``default_root_dir`` (:func:`gcut3r.train.cli.place_outputs`), so that an overlay
    moves a whole run by setting that one key.

    Args:
        save_dir: Folder of the ``<name>/version_<n>/metrics.csv`` files (None: the current
            folder when used outside the CLI).
        name: Sub-folder name (``csv`` in the recipes).
        **kwargs: Lightning's CSVLogger arguments.
    """

    def __init__(self, save_dir: str | None = None, name: str = "csv", **kwargs: Any) -> None:
        super().__init__(save_dir=save_dir if save_dir is not None else ".", name=name, **kwargs)
