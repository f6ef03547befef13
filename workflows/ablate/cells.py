"""Running one cell: fit (resumed from its last checkpoint when there is one), then measure.

The files of a cell folder say how far it got:

* ``cell.json`` — what the cell runs (fit fingerprint, command lines); written first.
* ``checkpoints/last.ckpt`` — the latest checkpoint; a killed fit restarts from it (``--ckpt_path``).
* ``metrics/fit.json`` — written when training ends normally (not when interrupted): the fit is done.
* ``results.json`` — the measure's results, written atomically last: the cell is finished and
  is skipped on a re-run (while its fingerprint matches).

Logs: ``fit.log`` and ``measure.log`` (every command line, then its output).
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from workflows.ablate.measures import Launch, Measure, MeasureContext, gcut3r_command
from workflows.ablate.plan import Cell, CellFailed


@dataclass(frozen=True)
class CellTask:
    """Everything a worker (a thread here, or a SLURM job) needs to run a cell.

    Attributes:
        cell: The cell.
        recipe_args: Its recipe arguments without the verb (see :class:`MeasureContext`).
        fit_fingerprint: Digest of what decides its weights (:func:`workflows.ablate.plan.fit_fingerprint`).
        measure_fingerprint: Digest of that and the measure.
        measure: The measure.
        measure_args: The spec's measure arguments.
        overlay: The output overlay (YAML text) written to ``<cell>/ablate.yaml``.
        env: Environment variables added to the subprocesses' (W&B group and job type).
        cwd: Folder the subprocesses run in.
    """

    cell: Cell
    recipe_args: tuple[str, ...]
    fit_fingerprint: str
    measure_fingerprint: str
    measure: Measure
    measure_args: tuple[str, ...] = ()
    overlay: str = ""
    env: Mapping[str, str] = field(default_factory=dict)
    cwd: str = "."

    @property
    def context(self) -> MeasureContext:
        return MeasureContext(self.cell, self.recipe_args, self.measure_args)

    def fit_command(self, resume: bool) -> list[str]:
        """``gcut3r fit`` of the cell, ``--ckpt_path`` to its last checkpoint when ``resume``."""
        cmd = gcut3r_command("fit", *self.recipe_args)
        return [*cmd, f"--ckpt_path={self.cell.checkpoint}"] if resume else cmd


@dataclass
class CellOutcome:
    """What happened to a cell that ran: ``status`` is ``done`` or ``failed`` (``message`` says why)."""

    label: str
    status: str
    message: str = ""
    seconds: float = 0.0
    commands: list[list[str]] = field(default_factory=list)


def finished(task: CellTask) -> bool:
    """True when the cell's results exist and match the task (nothing to run)."""
    path = task.cell.root / "results.json"
    if not path.is_file():
        return False
    try:
        return json.loads(path.read_text()).get("fingerprint") == task.measure_fingerprint
    except json.JSONDecodeError:
        return False


def _tail(log: Path, lines: int = 1) -> str:
    if not log.is_file():
        return ""
    text = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    return " | ".join(text[-lines:])


def local_launch(env: Mapping[str, str], cwd: str, record: list[list[str]]) -> Launch:
    """A :data:`Launch` running commands as subprocesses with ``env`` added to this process's
    environment, in ``cwd``; every command is appended to ``record``."""

    def launch(cmd: list[str], log: Path) -> None:
        record.append(list(cmd))
        log.parent.mkdir(parents=True, exist_ok=True)
        with log.open("a") as f:
            f.write(f"$ {shlex.join(cmd)}\n")
            f.flush()
            rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env={**os.environ, **env}, cwd=cwd).returncode
        if rc != 0:
            raise CellFailed(f"exit status {rc}; see {log}: {_tail(log)}")

    return launch


def _prepare(task: CellTask) -> None:
    """Create the cell folder; a folder left by other settings (other fingerprint) is emptied."""
    root = task.cell.root
    record = root / "cell.json"
    if record.is_file():
        try:
            old = json.loads(record.read_text()).get("fit_fingerprint")
        except json.JSONDecodeError:
            old = None
        if old != task.fit_fingerprint:
            shutil.rmtree(root)  # the ablation's own folder (it has our cell.json), other settings
    root.mkdir(parents=True, exist_ok=True)
    write_cell_record(task)
    (root / "ablate.yaml").write_text(task.overlay)


def write_cell_record(task: CellTask, **extra: str) -> None:
    """``<cell>/cell.json``: what the cell runs (its identity, fit fingerprint, command lines),
    plus ``extra`` fields (e.g. ``reused_from``)."""
    from gcut3r.train.results import write_json_atomic

    write_json_atomic(
        task.cell.root / "cell.json",
        {
            "cell": task.cell.id,
            "seed": task.cell.seed,
            "values": dict(task.cell.values),
            "fit_fingerprint": task.fit_fingerprint,
            "fit": shlex.join(task.fit_command(False)),
            "measure": [shlex.join(c) for c in task.measure.commands(task.context)],
            **extra,
        },
    )


def _check_checkpoint(task: CellTask, fit: dict) -> None:
    """The last checkpoint must exist and hold the step the fit ended at (the output overlay's
    final checkpoint writes it when training ends)."""
    from gcut3r.train.checkpoint_io import load_training_checkpoint

    ckpt = task.cell.checkpoint
    if not ckpt.is_file():
        raise CellFailed(f"cell {task.cell.label}: the fit wrote no {ckpt}; see {task.cell.root / 'fit.log'}")
    step = int(load_training_checkpoint(ckpt).get("global_step", -1))
    if step != int(fit["global_step"]):
        raise CellFailed(
            f"cell {task.cell.label}: {ckpt} holds step {step} but training ended at step {fit['global_step']}"
        )


def run_cell(task: CellTask, launch: Launch | None = None) -> CellOutcome:
    """Fit (or resume) and measure one cell; write ``results.json``. Returns the outcome; a
    failing subprocess gives a ``failed`` outcome (the message names the log), a bug raises."""
    from gcut3r.train.results import write_json_atomic

    t0 = time.perf_counter()
    commands: list[list[str]] = []
    launch = launch or local_launch(task.env, task.cwd, commands)
    cell = task.cell
    try:
        _prepare(task)
        fit_file = cell.root / "metrics" / "fit.json"
        if not fit_file.is_file():
            launch(task.fit_command(resume=cell.checkpoint.is_file()), cell.root / "fit.log")
            if not fit_file.is_file():
                raise CellFailed(f"the fit ended without {fit_file} (interrupted?); see {cell.root / 'fit.log'}")
        fit = json.loads(fit_file.read_text())
        _check_checkpoint(task, fit)
        table = task.measure.run(task.context, launch)
    except CellFailed as err:
        return CellOutcome(cell.label, "failed", str(err), time.perf_counter() - t0, commands)
    seconds = time.perf_counter() - t0
    write_json_atomic(
        cell.root / "results.json",
        {
            "cell": cell.id,
            "values": dict(cell.values),
            "seed": cell.seed,
            "measure": task.measure.name,
            "fingerprint": task.measure_fingerprint,
            "global_step": int(fit["global_step"]),
            "metrics": table,
            "seconds": round(seconds, 1),
        },
    )
    return CellOutcome(cell.label, "done", "", seconds, commands)
