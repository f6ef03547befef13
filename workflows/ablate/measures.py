"""How a trained cell is measured: a small registry of measures.

Every measure runs the normal entry points as subprocesses on the cell's checkpoint
(``<cell>/checkpoints/last.ckpt``) and returns ``{prior combination: {metric: value}}``, the
combinations as table labels (``none``, ``K``, ``KPD``; ``overall`` for metrics over every
combination, such as ``val/L2``):

* ``validate`` / ``test``: ``gcut3r validate|test`` with the cell's recipe files and
  ``--ckpt_path``; every metric the module logs (``L2``, ``L2/1`` .. ``L2/V``, ``trans_err``,
  ``rot_err_deg``, ``loss``, per dataset ``<dataset>/L2`` ...), read from the file that
  :class:`gcut3r.train.results.MetricsFile` writes.
* ``demo``: the synthetic demo's evaluation (:func:`workflows.demo.evaluate.evaluate_combinations`)
  on the recipe's test datasets: ``L2/1`` .. ``L2/V``, ``L2``, ``L2_scale_free``, ``ATE`` (m),
  ``rot_err_deg`` (:mod:`workflows.ablate.demo_measure`).
* ``eval:<suite>``: ``gcut3r export`` then ``gcut3r eval <suite> --priors all`` (its arguments,
  ``--data`` at least, in the spec's ``measure_args``); the clean rows of ``<suite>.json``, one
  metric per table column (``<benchmark> <metric>``).

Lower is better for every metric unless the measure says otherwise (:meth:`Measure.direction`;
the eval suites mark their higher-is-better columns) or the spec's ``directions`` does.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from gcut3r.errors import ConfigError
from workflows.ablate.plan import Cell, CellFailed
from workflows.ablate.spec import Direction

#: Runs one command line, its output appended to a log file; raises CellFailed when it fails.
Launch = Callable[[list[str], Path], None]

#: The "combination" of metrics logged over every combination (``val/L2``, ``val/skipped_samples``).
ALL = "overall"


def gcut3r_command(*args: str) -> list[str]:
    """``gcut3r ARGS`` as run by this interpreter (``python -m workflows.cli ARGS``)."""
    return [sys.executable, "-m", "workflows.cli", *args]


@dataclass(frozen=True)
class MeasureContext:
    """What a measure needs of a cell.

    Attributes:
        cell: The cell (its folder and checkpoint).
        recipe_args: The cell's recipe arguments without the verb (``--config`` files, extra
            fit arguments, its output overlay, seed arguments).
        measure_args: The spec's ``measure_args``.
    """

    cell: Cell
    recipe_args: tuple[str, ...]
    measure_args: tuple[str, ...] = ()


@dataclass(frozen=True)
class Measure:
    """A way to measure a trained cell (subclasses below)."""

    name: str = ""
    default_metrics: tuple[str, ...] = ()

    def check(self, measure_args: Sequence[str]) -> None:
        """Refuse measure arguments that cannot work, before anything runs."""

    def commands(self, ctx: MeasureContext) -> list[list[str]]:
        """The command lines, in order."""
        raise NotImplementedError

    def run(self, ctx: MeasureContext, launch: Launch) -> dict[str, dict[str, float]]:
        """Run the commands and read their results: {combination: {metric: value}}."""
        raise NotImplementedError

    def direction(self, metric: str) -> Direction:
        """Which way is better for ``metric``."""
        return "lower"


def _read(path: Path, cell: Cell, what: str) -> dict:
    if not path.is_file():
        raise CellFailed(f"cell {cell.label}: {what} wrote no {path}")
    return json.loads(path.read_text())


def metrics_by_combination(metrics: dict[str, float], prefix: str) -> dict[str, dict[str, float]]:
    """Split the module's logged keys into combinations: ``val/KPD/L2/1`` -> (``KPD``, ``L2/1``),
    ``val/<dataset>/KPD/L2`` -> (``KPD``, ``<dataset>/L2``), ``val/L2`` -> (``overall``, ``L2``).
    The combinations are those with a ``<prefix>/<combination>/loss`` key (the module logs one
    per combination)."""
    keys = {k[len(prefix) + 1 :]: v for k, v in metrics.items() if k.startswith(prefix + "/")}
    combos = {k.split("/")[0] for k in keys if k.count("/") == 1 and k.endswith("/loss")}
    out: dict[str, dict[str, float]] = {}
    for key, value in keys.items():
        parts = key.split("/")
        if parts[0] in combos and len(parts) > 1:
            combo, name = parts[0], "/".join(parts[1:])
        elif len(parts) > 2 and parts[1] in combos:
            combo, name = parts[1], "/".join([parts[0], *parts[2:]])
        else:
            combo, name = ALL, key
        out.setdefault(combo, {})[name] = float(value)
    return out


@dataclass(frozen=True)
class LightningMeasure(Measure):
    """``gcut3r validate`` or ``gcut3r test`` on the cell's checkpoint (``stage``)."""

    stage: str = "validate"
    default_metrics: tuple[str, ...] = ("L2", "trans_err", "rot_err_deg")

    def commands(self, ctx: MeasureContext) -> list[list[str]]:
        args = [*ctx.recipe_args, "--trainer.logger=false", *ctx.measure_args, f"--ckpt_path={ctx.cell.checkpoint}"]
        return [gcut3r_command(self.stage, *args)]

    def run(self, ctx: MeasureContext, launch: Launch) -> dict[str, dict[str, float]]:
        path = ctx.cell.root / "metrics" / f"{self.stage}.json"
        path.unlink(missing_ok=True)
        for cmd in self.commands(ctx):
            launch(cmd, ctx.cell.root / "measure.log")
        if not path.is_file():
            raise CellFailed(
                f"cell {ctx.cell.label}: gcut3r {self.stage} wrote no {path}: did it run any batch? "
                f"(trainer.limit_{'val' if self.stage == 'validate' else 'test'}_batches, measure_args)"
            )
        payload = _read(path, ctx.cell, f"gcut3r {self.stage}")
        table = metrics_by_combination(payload["metrics"], "val" if self.stage == "validate" else "test")
        if not [c for c in table if c != ALL]:
            raise CellFailed(
                f"cell {ctx.cell.label}: gcut3r {self.stage} logged no metric per prior combination ({path})"
            )
        return table


@dataclass(frozen=True)
class DemoMeasure(Measure):
    """The synthetic demo's held-out evaluation of every validated prior combination."""

    name: str = "demo"
    default_metrics: tuple[str, ...] = ("L2", "ATE", "L2_scale_free")

    def commands(self, ctx: MeasureContext) -> list[list[str]]:
        out = ctx.cell.root / "metrics" / "demo.json"
        head = [sys.executable, "-m", "workflows.ablate.demo_measure", "--ckpt", str(ctx.cell.checkpoint)]
        return [[*head, "--out", str(out), "--", *ctx.recipe_args, "--trainer.logger=false", *ctx.measure_args]]

    def run(self, ctx: MeasureContext, launch: Launch) -> dict[str, dict[str, float]]:
        path = ctx.cell.root / "metrics" / "demo.json"
        path.unlink(missing_ok=True)
        for cmd in self.commands(ctx):
            launch(cmd, ctx.cell.root / "measure.log")
        return _read(path, ctx.cell, "the demo evaluation")["combinations"]


@dataclass(frozen=True)
class EvalMeasure(Measure):
    """``gcut3r export`` and ``gcut3r eval <suite> --priors all`` on the cell's checkpoint."""

    suite: str = "relpose"
    default_metrics: tuple[str, ...] = ("*",)
    directions: dict[str, Direction] = field(default_factory=dict)

    def check(self, measure_args: Sequence[str]) -> None:
        if not any(a == "--data" or a.startswith("--data=") for a in measure_args):
            raise ConfigError(f"measure {self.name}: measure_args need --data=ROOT (the benchmarks' folder)")
        for a in measure_args:
            if a.split("=", 1)[0] in ("--ckpt", "--out", "--priors"):
                raise ConfigError(f"measure {self.name}: measure_args: {a.split('=', 1)[0]} is set per cell; remove it")

    def commands(self, ctx: MeasureContext) -> list[list[str]]:
        model = ctx.cell.root / "measure" / "model.pth"
        out = ctx.cell.root / "measure" / "eval"
        export = gcut3r_command("export", str(ctx.cell.checkpoint), str(model), "--overwrite")
        run = gcut3r_command(
            "eval", self.suite, "--ckpt", str(model), "--priors", "all", "--out", str(out), "--overwrite"
        )
        return [export, [*run, *ctx.measure_args]]

    def run(self, ctx: MeasureContext, launch: Launch) -> dict[str, dict[str, float]]:
        path = ctx.cell.root / "measure" / "eval" / f"{self.suite}.json"
        path.unlink(missing_ok=True)
        for cmd in self.commands(ctx):
            launch(cmd, ctx.cell.root / "measure.log")
        payload = _read(path, ctx.cell, f"gcut3r eval {self.suite}")
        table: dict[str, dict[str, float]] = {}
        for row in payload["table"]:
            if row.get("noise") != "clean":
                continue
            values = {k: float(v) for k, v in row.items() if k not in ("priors", "noise") and v is not None}
            table[str(row["priors"])] = values
        return table

    def direction(self, metric: str) -> Direction:
        for label, direction in self.directions.items():
            if metric == label or metric.endswith(" " + label):
                return direction
        return "lower"


def _eval_measure(suite: str) -> EvalMeasure:
    from gcut3r.eval.suites import SUITES

    if suite not in SUITES:
        raise ConfigError(f"measure eval:{suite}: no such suite; choose eval:{', eval:'.join(SUITES)}")
    directions: dict[str, Direction] = {
        m.label: "lower" if m.lower_is_better else "higher" for m in SUITES[suite]().metrics
    }
    return EvalMeasure(name=f"eval:{suite}", suite=suite, directions=directions)


#: name -> factory of the measure (``eval`` takes the suite after a colon).
MEASURES: dict[str, Callable[[str], Measure]] = {
    "validate": lambda _: LightningMeasure(name="validate", stage="validate"),
    "test": lambda _: LightningMeasure(name="test", stage="test"),
    "demo": lambda _: DemoMeasure(),
    "eval": _eval_measure,
}


def get_measure(name: str) -> Measure:
    """The measure called ``name`` (``validate``, ``test``, ``demo``, ``eval:<suite>``)."""
    kind, _, arg = name.partition(":")
    if kind not in MEASURES or (kind == "eval") != bool(arg):
        raise ConfigError(
            f"measure {name!r}: choose validate, test, demo or eval:<suite> (mv_recon, video_depth, relpose)"
        )
    return MEASURES[kind](arg)
