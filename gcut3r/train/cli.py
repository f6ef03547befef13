"""``gcut3r fit | validate | test --config recipes/X.yaml``: LightningCLI in subclass mode."""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import lightning.pytorch as pl
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI

from gcut3r.train.checkpoint_io import SPECIAL_CKPT_PATHS, check_training_checkpoint, load_training_checkpoint
from gcut3r.train.module import GCUT3RModule


def recipe_error_summary(message: str) -> str:
    """The cause of a jsonargparse error in one line: the innermost key path and its complaint,
    e.g. ``model.guidance.fusion: Expected a typing.Literal['zeroconv', 'conv', 'pow3r']. Got value: bogus``."""
    keys = re.findall(r'Parser key "([^"]+)"', message)
    noise = ("Does not validate", "Subtypes:", "Errors:", "Given value", "Problem with given class_path")
    reason = ""
    for line in (ln.strip().lstrip("- ") for ln in message.splitlines()):
        tail = re.sub(r'^Parser key "[^"]+":\s*', "", line)
        if not tail or tail.startswith(noise) or tail == "Expected a <class 'NoneType'>":
            continue
        reason = tail
        break
    return f"{'.'.join(keys)}: {reason}" if keys and reason else reason or message.strip().splitlines()[-1]


def _items(value: Any) -> list[Any]:
    if value is None or isinstance(value, bool):
        return []
    return list(value) if isinstance(value, list | tuple) else [value]


def place_outputs(config: Any) -> None:
    """Put a run's outputs under ``trainer.default_root_dir`` where a recipe leaves them open.

    In the parsed config of one subcommand (a jsonargparse namespace): loggers whose ``save_dir``
    is null or absent get the root (``gcut3r.train.loggers.CSVLogger`` / ``WandbLogger``; a W&B
    ``name`` left null becomes the root's last folder name), and ``ModelCheckpoint`` callbacks whose
    ``dirpath`` is null get ``<root>/checkpoints``. Paths a recipe states are kept. The root is
    the current folder when ``default_root_dir`` is null (Lightning's default). So an overlay
    that sets only ``trainer.default_root_dir`` moves logs and checkpoints of a whole run, and two
    runs composed from the same recipe never share a checkpoint folder by accident.
    """
    trainer = config.get("trainer")
    if trainer is None:
        return
    root = str(trainer.get("default_root_dir") or os.getcwd())
    for logger in _items(trainer.get("logger")):
        args = logger.get("init_args") if hasattr(logger, "get") else None
        if args is None or not hasattr(args, "get"):
            continue
        if "save_dir" in args and args.get("save_dir") is None:
            args["save_dir"] = root
        if str(logger.get("class_path", "")).endswith("WandbLogger") and args.get("name") is None:
            args["name"] = Path(root).name
    for callback in _items(trainer.get("callbacks")):
        args = callback.get("init_args") if hasattr(callback, "get") else None
        if args is None or not str(callback.get("class_path", "")).endswith("ModelCheckpoint"):
            continue
        if args.get("dirpath") is None:
            args["dirpath"] = str(Path(root) / "checkpoints")


class RecipeParser(LightningArgumentParser):
    """LightningCLI's parser with errors that put the cause first: one summary line, then the
    full report (without the 50-line usage text)."""

    def error(self, message: str, ex: Exception | None = None) -> NoReturn:
        if not self.exit_on_error:
            super().error(message, ex)
        sys.stderr.write(f"{self.prog.replace(' [options]', '')}: error: {recipe_error_summary(message)}\n")
        sys.stderr.write("details:\n" + "\n".join(f"  {ln}" for ln in message.splitlines()) + "\n")
        sys.stderr.write(f"every key is listed by: {self.prog.replace(' [options]', '')} --help\n")
        self.exit(2)


class GCUT3RCLI(LightningCLI):
    """LightningCLI with gcut3r's defaults: atomic checkpoint writes and weights-only reads
    (:mod:`gcut3r.train.checkpoint_io`), logs and checkpoints a recipe leaves open placed under
    ``trainer.default_root_dir`` (:func:`place_outputs`). ``--ckpt_path`` is checked before the trainer starts: a
    remote URL is refused, a local file must load weights-only (so no CheckpointIO a recipe
    configures ever sees a file that would run code)."""

    def _check_ckpt_path(self) -> None:
        sub = self.config.get("subcommand")
        ckpt_path = self.config.get(sub, {}).get("ckpt_path") if sub else None
        if not ckpt_path or str(ckpt_path) in SPECIAL_CKPT_PATHS:
            return
        ckpt = load_training_checkpoint(ckpt_path)  # refuses URLs and any pickle outside the allow-list
        check_training_checkpoint(ckpt, ckpt_path)

    def _parse_ckpt_path(self) -> None:
        # LightningCLI reads the checkpoint's hyper-parameters here, before instantiating anything:
        # our check comes first, so a refused file gives our one-line message, not an unpickling trace
        self._check_ckpt_path()
        super()._parse_ckpt_path()

    def before_instantiate_classes(self) -> None:
        sub = self.config.get("subcommand")
        place_outputs(self.config[sub] if sub else self.config)

    def before_fit(self) -> None:
        self._check_ckpt_path()

    def before_validate(self) -> None:
        self._check_ckpt_path()

    def before_test(self) -> None:
        self._check_ckpt_path()


def run(args: Sequence[str] | None = None) -> GCUT3RCLI:
    """Run a LightningCLI subcommand (``fit``, ``validate``, ``test``) with ``args``."""
    return GCUT3RCLI(
        GCUT3RModule,
        pl.LightningDataModule,
        parser_class=RecipeParser,
        subclass_mode_model=True,
        subclass_mode_data=True,
        args=list(args) if args is not None else None,
        save_config_kwargs={"overwrite": True},
        trainer_defaults={"plugins": [{"class_path": "gcut3r.train.checkpoint_io.AtomicCheckpointIO"}]},
    )
