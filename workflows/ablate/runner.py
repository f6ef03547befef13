"""``gcut3r ablate``: plan the cells, run those not finished, aggregate, write the report.

1. **Plan.** Every combination of axis values x seed is a cell (:mod:`workflows.ablate.plan`).
   The recipe files of each combination are composed with the real ``gcut3r fit`` parser (a bad
   overlay key fails here, before anything trains) and each cell gets its output overlay
   (:mod:`workflows.ablate.compose`).
2. **Run.** Cells whose ``results.json`` matches are skipped; the others fit (resuming from
   ``checkpoints/last.ckpt`` when a run was killed) and are measured (:mod:`workflows.ablate.cells`),
   here or on SLURM (:mod:`workflows.ablate.launch`). W&B groups the cells of an ablation:
   ``WANDB_RUN_GROUP`` = the ablation's name, ``WANDB_JOB_TYPE`` = the cell's axis values.
3. **Report.** Mean ± 95 % interval per cell, combination and metric, paired differences against
   the reference (:mod:`workflows.ablate.stats`), written as ``ablation.md``, ``ablation.csv``,
   ``ablation_seeds.csv``, ``ablation.json`` and two plots.
"""

from __future__ import annotations

import fnmatch
import json
import os
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import yaml

from workflows.ablate.cells import CellOutcome, CellTask, finished
from workflows.ablate.compose import check_overlay, compose, output_overlay
from workflows.ablate.launch import SlurmOptions, import_submitit, run_local, run_submitit
from workflows.ablate.measures import Measure, get_measure
from workflows.ablate.plan import (
    Cell,
    cell_id,
    fit_fingerprint,
    identity,
    measure_fingerprint,
    plan_cells,
    seed_arguments,
)
from workflows.ablate.reuse import finished_cells, reusable, reuse
from workflows.ablate.spec import AblationSpec, Direction


@dataclass
class AblateOptions:
    """How ``gcut3r ablate`` runs a spec.

    Args:
        spec: The ablation.
        out: Output folder (cells, tables, plots).
        jobs: Cells run at the same time (local: subprocess chains in parallel on this machine;
            submitit: the SLURM array's parallelism).
        dry_run: Print the cells' command lines and exit (nothing written, nothing run).
        overwrite: Reuse an output folder made by another ablation (its stale cells are rerun).
        launcher: ``local`` or ``submitit``.
        slurm: SLURM settings of the submitit launcher.
        reuse: Output folders of other ablations whose finished cells with the same fingerprint
            are copied in instead of trained again (:mod:`workflows.ablate.reuse`).
    """

    spec: AblationSpec
    out: Path
    jobs: int = 1
    dry_run: bool = False
    overwrite: bool = False
    launcher: Literal["local", "submitit"] = "local"
    slurm: SlurmOptions = field(default_factory=SlurmOptions)
    reuse: list[Path] = field(default_factory=list)


def log(msg: str) -> None:
    print(f"[gcut3r ablate] {msg}", flush=True)


def recipe_args(spec: AblationSpec, cell: Cell) -> tuple[str, ...]:
    """The cell's recipe arguments (no verb): its files, the fit arguments, its output overlay,
    its folder and its seed."""
    configs = [x for c in cell.configs for x in ("--config", str(c))]
    return (
        *configs,
        *spec.fit_args,
        "--config",
        str(cell.root / "ablate.yaml"),
        f"--trainer.default_root_dir={cell.root}",
        *seed_arguments(spec, cell.seed),
    )


def plan_tasks(spec: AblationSpec, cells: list[Cell], measure: Measure) -> list[CellTask]:
    """A task per cell; the recipe of every combination of axis values is composed once."""
    composed: dict[str, dict] = {}
    tasks = []
    for cell in cells:
        if cell.id not in composed:
            args = [x for c in cell.configs for x in ("--config", str(c))]
            composed[cell.id] = compose([*args, *spec.fit_args, *seed_arguments(spec, cell.seed)], f"cell {cell.id}")
        overlay = output_overlay(composed[cell.id], cell.root, run_name=cell.label)
        tasks.append(
            CellTask(
                cell=cell,
                recipe_args=recipe_args(spec, cell),
                fit_fingerprint=fit_fingerprint(spec, cell),
                measure_fingerprint=measure_fingerprint(spec, cell),
                measure=measure,
                measure_args=tuple(spec.measure_args),
                overlay=yaml.safe_dump(overlay, sort_keys=False),
                env={"WANDB_RUN_GROUP": spec.name, "WANDB_JOB_TYPE": cell.id},
                cwd=os.getcwd(),
            )
        )
    return tasks


def verify_overlays(tasks: list[CellTask]) -> None:
    """Compose the first cell of every axis combination with its overlay and check that the
    outputs land in the cell (writes the overlay file; a failure is a bug)."""
    seen: set[str] = set()
    for task in tasks:
        if task.cell.id in seen or finished(task):
            continue
        seen.add(task.cell.id)
        task.cell.root.mkdir(parents=True, exist_ok=True)
        (task.cell.root / "ablate.yaml").write_text(task.overlay)
        check_overlay(compose(task.recipe_args, f"cell {task.cell.label}"), task.cell.root)


def _state(task: CellTask) -> str:
    if finished(task):
        return "finished, skipped"
    if (task.cell.root / "metrics" / "fit.json").is_file():
        return "trained, to measure"
    if task.cell.checkpoint.is_file():
        return "to resume from checkpoints/last.ckpt"
    return "to run"


def dry_run(tasks: list[CellTask], found: dict[str, Path] | None = None) -> None:
    """Print every cell's command lines (``found``: the reusable cells of ``--reuse``)."""
    from workflows.ablate.reuse import reusable

    for task in tasks:
        source = reusable(task, found or {})
        state = f"to reuse from {source}" if source is not None else _state(task)
        print(f"# {task.cell.label}: {state}  ({task.cell.root})")
        resume = task.cell.checkpoint.is_file() and not (task.cell.root / "metrics" / "fit.json").is_file()
        print(shlex.join(task.fit_command(resume)))
        for cmd in task.measure.commands(task.context):
            print(shlex.join(cmd))
    print(f"# every cell first writes its output overlay, ablate.yaml; that of {tasks[0].cell.label}:")
    print("\n".join(f"#   {ln}" for ln in tasks[0].overlay.splitlines()))


def direction_function(spec: AblationSpec, measure: Measure):
    """metric -> lower | higher: the spec's ``directions`` patterns first, then the measure's."""

    def direction(metric: str) -> Direction:
        for pattern, value in spec.directions.items():
            if fnmatch.fnmatchcase(metric, pattern):
                return value
        return measure.direction(metric)

    return direction


def report(
    options: AblateOptions,
    tasks: list[CellTask],
    measure: Measure,
    outcomes: dict[str, CellOutcome],
    recorded: dict,
) -> str | None:
    """Aggregate the finished cells and write the tables, plots and ``ablation.json``; returns
    the first table (None when no cell has results). ``recorded``: the ablation's identity as
    claimed before the cells ran."""
    from workflows.ablate import plots
    from workflows.ablate import report as tables
    from workflows.ablate.state import finish
    from workflows.ablate.stats import aggregate

    spec, out = options.spec, options.out
    results = [json.loads((t.cell.root / "results.json").read_text()) for t in tasks if finished(t)]
    missing = [t for t in tasks if not finished(t)]
    reference = cell_id(spec.reference_values())
    rows = aggregate(results, reference, direction_function(spec, measure))
    axes = [a.name for a in spec.axes]
    metrics = tables.table_metrics(rows, spec.metrics or measure.default_metrics)
    grid = " × ".join(f"{a.name} ({', '.join(a.names)})" for a in spec.axes)
    seeds = ", ".join(str(s) for s in spec.seeds)
    header = [
        f"Grid: {grid}; seeds {seeds}; measure `{spec.measure}`; reference `{reference}`.",
        "",
        "Mean ± half-width of the 95 % confidence interval over seeds (Student's t; none with one seed). "
        "Δ: cell − reference, paired by seed, with the 95 % t interval of the per-seed differences; Δ %: relative to "
        "the reference's mean; verdict: better / worse when that interval excludes 0, else inconclusive.",
    ]
    notes = [
        f"- not measured: {t.cell.label} ({outcomes[t.cell.label].message if t.cell.label in outcomes else 'not run'})"
        for t in missing
    ]
    title = f"Ablation `{spec.name}`"
    figures = [
        name
        for name, written in (
            ("ablation_views.png", plots.plot_views(out / "ablation_views.png", rows, title.replace("`", ""))),
            ("ablation_bars.png", plots.plot_bars(out / "ablation_bars.png", rows, metrics, title.replace("`", ""))),
        )
        if written
    ]
    listing = f"; plots: {', '.join(f'`{f}`' for f in figures)}" if figures else ""
    notes = (["", "Missing cells:", *notes] if notes else []) + [
        "",
        f"Every metric and combination: `ablation.csv`; per-seed values: `ablation_seeds.csv`{listing}.",
    ]
    text = tables.markdown(rows, metrics, spec.combos, title, header, notes)
    (out / "ablation.md").write_text(text)
    tables.write_csv(out / "ablation.csv", rows, axes)
    tables.write_seeds_csv(out / "ablation_seeds.csv", rows, axes)
    cells = [
        {
            "label": t.cell.label,
            "cell": t.cell.id,
            "seed": t.cell.seed,
            "folder": str(t.cell.root),
            "status": "finished" if finished(t) else "missing",
            "message": outcomes[t.cell.label].message if t.cell.label in outcomes else "",
        }
        for t in tasks
    ]
    aggregates = [{**tables.row_record(r, axes), "per_seed": {str(k): v for k, v in r.per_seed.items()}} for r in rows]
    finish(
        out,
        spec,
        recorded,
        {
            "status": "complete" if not missing else "incomplete",
            "reference": reference,
            "cells": cells,
            "rows": aggregates,
        },
    )
    if not rows:
        return None
    return tables.markdown(rows, metrics[:1], spec.combos, title)


def check_dependencies() -> None:
    """The statistics and plots need the ``eval`` extra: say so before any cell trains."""
    import importlib.util

    from gcut3r.errors import ConfigError

    missing = [m for m in ("scipy", "matplotlib") if importlib.util.find_spec(m) is None]
    if missing:
        raise ConfigError(f"gcut3r ablate needs {' and '.join(missing)} for its tables: pip install 'gcut3r[eval]'")


def run_ablation(options: AblateOptions) -> int:
    """Run (or continue) the ablation; returns 0 when every cell is finished, 1 otherwise."""
    from workflows.ablate.state import claim

    check_dependencies()
    spec = options.spec.check()
    measure = get_measure(spec.measure)
    measure.check(spec.measure_args)
    if options.jobs < 1:
        from gcut3r.errors import ConfigError

        raise ConfigError(f"--jobs {options.jobs}: give 1 or more cells at a time")
    if options.launcher == "submitit" and not options.dry_run:
        import_submitit()  # before anything is composed or written: a missing package is one line
    options.out = options.out.resolve()
    cells = plan_cells(spec, options.out)
    recorded = identity(spec)  # recipe digests as the cells are planned (a file edited mid-run shows next time)
    tasks = plan_tasks(spec, cells, measure)  # every recipe parsed before anything is written
    found = finished_cells(options.reuse) if options.reuse else {}
    if not options.dry_run:
        claim(options.out, spec, recorded, options.overwrite)
    if options.dry_run:
        dry_run(tasks, found)
        return 0
    for task in tasks:
        source = reusable(task, found)
        if source is not None:
            reuse(task, source)
            log(f"{task.cell.label}: reused from {source} (same recipes, arguments, seed and measure)")
    verify_overlays(tasks)
    pending = [t for t in tasks if not finished(t)]
    log(f"{len(tasks)} cells in {options.out}: {len(tasks) - len(pending)} finished, {len(pending)} to run")

    def progress(outcome: CellOutcome) -> None:
        extra = f": {outcome.message}" if outcome.message else ""
        log(f"{outcome.label}: {outcome.status} in {outcome.seconds:.0f} s{extra}")

    try:
        if options.launcher == "submitit":
            ran = run_submitit(pending, options.jobs, options.slurm, progress) if pending else []
        else:
            ran = run_local(pending, options.jobs, progress) if pending else []
    except KeyboardInterrupt:
        log("interrupted: rerun the same command to continue (finished cells are kept, killed fits resume)")
        return 130
    outcomes = {o.label: o for o in ran}
    table = report(options, tasks, measure, outcomes, recorded)
    if table:
        print()
        print(table)
        print()
    failed = [o for o in ran if o.status != "done"]
    log(f"wrote {options.out}/ablation.md (.csv, _seeds.csv, .json, plots)")
    if failed:
        log(f"{len(failed)} of {len(tasks)} cells failed (rerun the same command to retry them):")
        for o in failed:
            log(f"  {o.label}: {o.message}")
        return 1
    return 0
