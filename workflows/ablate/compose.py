"""A cell's outputs under its own folder: the composed recipe, and the overlay that moves its paths.

Recipes may state their log and checkpoint folders (``recipes/demo.yaml`` writes to
``runs/demo``), so ``--trainer.default_root_dir`` alone would let every cell write into the same
folder. The ablation therefore composes each cell's recipe files with the real ``gcut3r fit``
parser (:func:`compose`, the ``--print_config`` output) and writes one more overlay,
``<cell>/ablate.yaml`` (:func:`output_overlay`), last among the cell's ``--config`` files:

* ``trainer.default_root_dir``: the cell's folder;
* every logger with a ``save_dir``: the cell's folder (a W&B logger also gets the cell as its name);
* the first ``ModelCheckpoint``: ``<cell>/checkpoints`` with ``save_last`` on (one is added when
  the recipe has none), so that a killed run resumes from its latest save; further ones
  ``<cell>/checkpoints/<i>``; and one more (:func:`final_checkpoint`) so that ``last.ckpt`` holds the
  last step when training ends;
* :class:`gcut3r.train.results.MetricsFile` writing ``<cell>/metrics/{fit,validate,test}.json``.

Lists are restated whole, so the overlay replaces the recipe's loggers and callbacks with the
same entries and the paths changed.
"""

from __future__ import annotations

import contextlib
import copy
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gcut3r.errors import ConfigError

METRICS_FILE = "gcut3r.train.results.MetricsFile"
MODEL_CHECKPOINT = "lightning.pytorch.callbacks.ModelCheckpoint"


def compose(args: Sequence[str], what: str) -> dict[str, Any]:
    """The configuration ``gcut3r fit ARGS`` would run (parsed by the real LightningCLI parser,
    nothing instantiated), as plain data. A recipe error becomes a one-line :class:`ConfigError`
    starting with ``what``."""
    import yaml

    from gcut3r.train.cli import run

    out, err = io.StringIO(), io.StringIO()
    code: int | str | None = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            run(["fit", *args, "--print_config"])
        except SystemExit as exit_:
            code = exit_.code
    if code not in (0, None):
        lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
        first = next((ln for ln in lines if ": error: " in ln), lines[0] if lines else f"exit status {code}")
        raise ConfigError(f"{what}: {first.split(': error: ', 1)[-1]}")
    config = yaml.safe_load(out.getvalue())
    if not isinstance(config, dict) or "trainer" not in config:
        raise RuntimeError(f"{what}: --print_config printed no configuration:\n{out.getvalue()[:2000]}")
    return config


def _entries(value: Any) -> list[dict[str, Any]]:
    if value is None or isinstance(value, bool):
        return []
    return [copy.deepcopy(v) for v in (value if isinstance(value, list) else [value])]


def _is(entry: dict[str, Any], class_path: str) -> bool:
    name = str(entry.get("class_path", ""))
    return name == class_path or name.rsplit(".", 1)[-1] == class_path.rsplit(".", 1)[-1]


def final_checkpoint(root: Path) -> dict[str, Any]:
    """A ModelCheckpoint that writes only ``<root>/checkpoints/last.ckpt``, once, when training
    ends: Lightning saves ``last.ckpt`` whenever a ModelCheckpoint saves (e.g. after a
    validation) and at the end only if that callback never saved, so without this one
    ``last.ckpt`` could hold the last validated step instead of the last step."""
    args = {
        "dirpath": str(root / "checkpoints"),
        "save_last": True,
        "save_top_k": 0,
        "every_n_train_steps": 0,
        "every_n_epochs": 0,
        "enable_version_counter": False,
    }
    return {"class_path": MODEL_CHECKPOINT, "init_args": args}


def output_overlay(config: dict[str, Any], root: Path, run_name: str) -> dict[str, Any]:
    """The overlay that puts the outputs of the composed ``config`` under ``root`` (module
    docstring). ``run_name`` names the cell's W&B run."""
    trainer = config.get("trainer") or {}
    overlay: dict[str, Any] = {"default_root_dir": str(root)}
    logger = trainer.get("logger")
    if isinstance(logger, list | dict):
        loggers = _entries(logger)
        for entry in loggers:
            args = entry.setdefault("init_args", {})
            if "save_dir" in args:
                args["save_dir"] = str(root)
            if str(entry.get("class_path", "")).endswith("WandbLogger"):
                args["name"] = run_name
        overlay["logger"] = loggers
    callbacks = [c for c in _entries(trainer.get("callbacks")) if not _is(c, METRICS_FILE)]
    checkpoints = [c for c in callbacks if _is(c, MODEL_CHECKPOINT)]
    if not checkpoints:
        primary = {"class_path": MODEL_CHECKPOINT, "init_args": {"save_top_k": 0}}
        callbacks.append(primary)
        checkpoints = [primary]
    for i, entry in enumerate(checkpoints):
        args = entry.setdefault("init_args", {})
        args["dirpath"] = str(root / "checkpoints") if i == 0 else str(root / "checkpoints" / str(i))
        if i == 0:
            args["save_last"] = args.get("save_last") or True
            args["enable_version_counter"] = False  # always last.ckpt, never last-v1.ckpt
    callbacks.append(final_checkpoint(root))
    callbacks.insert(0, {"class_path": METRICS_FILE, "init_args": {"dirpath": str(root / "metrics")}})
    overlay["callbacks"] = callbacks
    if trainer.get("enable_checkpointing") is False:
        overlay["enable_checkpointing"] = True
    return {"trainer": overlay}


def check_overlay(config: dict[str, Any], root: Path) -> None:
    """Raise when the composed configuration of a cell (its overlay included) does not put the
    checkpoints and metrics where the ablation reads them: a bug, not a user error."""
    trainer = config["trainer"]
    callbacks = _entries(trainer.get("callbacks"))
    dirs = [c.get("init_args", {}).get("dirpath") for c in callbacks if _is(c, MODEL_CHECKPOINT)]
    metrics = [c.get("init_args", {}).get("dirpath") for c in callbacks if _is(c, METRICS_FILE)]
    if str(trainer.get("default_root_dir")) != str(root) or not dirs or dirs[0] != str(root / "checkpoints"):
        raise RuntimeError(f"the overlay of {root} did not take effect: root {trainer.get('default_root_dir')}, {dirs}")
    if metrics != [str(root / "metrics")]:
        raise RuntimeError(f"the overlay of {root} did not add one MetricsFile callback: {metrics}")
