"""Where cells run: here (``local``: ``--jobs`` cells at a time, each a sequence of subprocesses)
or on a SLURM cluster (``submitit``: one array job per ablation, one task per cell, at most
``--jobs`` at a time; needs ``pip install 'gcut3r[cluster]'``).

Either way a cell runs :func:`workflows.ablate.cells.run_cell`, the same ``gcut3r fit`` and
measure command lines; on a cluster that function runs inside the job, so the cell folders must be
on a file system the nodes share.
"""

from __future__ import annotations

import dataclasses
import importlib
import re
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from gcut3r.errors import ConfigError
from workflows.ablate.cells import CellOutcome, CellTask, run_cell

Progress = Callable[[CellOutcome], None]


@dataclass(frozen=True)
class SlurmOptions:
    """SLURM settings of the submitit launcher (None: the cluster's default).

    Attributes:
        partition: ``--partition``.
        gpus_per_node: GPUs of each cell's job.
        time_min: Time limit per cell in minutes.
        cpus_per_task: CPU cores per cell.
        folder: Where submitit keeps its job files and logs.
    """

    partition: str | None = None
    gpus_per_node: int | None = None
    time_min: int | None = None
    cpus_per_task: int | None = None
    folder: Path = Path("submitit")


def parse_time(text: str) -> int:
    """A SLURM time limit in whole minutes (seconds round up): ``90`` (minutes), ``1:30:00``
    (H:MM:SS) or ``2-00:00:00`` (D-HH:MM:SS)."""
    text = text.strip()
    if text.isdigit():
        return int(text)
    m = re.fullmatch(r"(?:(\d+)-)?(\d+):(\d{2}):(\d{2})", text)
    if not m:
        raise ConfigError(f"--slurm-time {text!r}: write minutes (90), H:MM:SS (1:30:00) or D-HH:MM:SS")
    days, hours, minutes, seconds = (int(x or 0) for x in m.groups())
    return (days * 24 + hours) * 60 + minutes + (1 if seconds else 0)


def run_local(tasks: Sequence[CellTask], jobs: int, progress: Progress | None = None) -> list[CellOutcome]:
    """Run the cells here, ``jobs`` at a time; outcomes in the order of ``tasks``."""

    def one(task: CellTask) -> CellOutcome:
        outcome = run_cell(task)
        if progress is not None:
            progress(outcome)
        return outcome

    if jobs <= 1:
        return [one(t) for t in tasks]
    pool = ThreadPoolExecutor(max_workers=jobs)
    try:
        futures = [pool.submit(one, t) for t in tasks]
        return [f.result() for f in futures]
    except KeyboardInterrupt:  # the running cells' processes got the signal too: start no new ones
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        pool.shutdown(wait=True)


def import_submitit():
    """The submitit module, or a one-line ConfigError saying how to install it."""
    try:
        return importlib.import_module("submitit")
    except ImportError:
        raise ConfigError("--launcher submitit needs the submitit package: pip install 'gcut3r[cluster]'") from None


def run_submitit(
    tasks: Sequence[CellTask], jobs: int, options: SlurmOptions, progress: Progress | None = None
) -> list[CellOutcome]:
    """Submit the cells as one SLURM array (at most ``jobs`` running), wait for them; outcomes in
    the order of ``tasks``. A job that dies (time limit, node failure) gives a ``failed`` outcome;
    rerunning the ablation resumes it from its last checkpoint."""
    submitit = import_submitit()
    executor = submitit.AutoExecutor(folder=str(options.folder))
    params: dict[str, object] = {"slurm_array_parallelism": max(jobs, 1), "name": "gcut3r-ablate"}
    if options.partition is not None:
        params["slurm_partition"] = options.partition
    if options.gpus_per_node is not None:
        params["gpus_per_node"] = options.gpus_per_node
    if options.time_min is not None:
        params["timeout_min"] = options.time_min
    if options.cpus_per_task is not None:
        params["cpus_per_task"] = options.cpus_per_task
    executor.update_parameters(**params)
    # a cell's `gcut3r fit` is a plain process inside the job: with SLURM's variables Lightning would
    # take the job's single task for the whole world and refuse devices > 1; as an "interactive" job
    # it launches its own DDP processes on the node, as on a workstation
    jobs_tasks = [dataclasses.replace(t, env={**t.env, "SLURM_JOB_NAME": "interactive"}) for t in tasks]
    submitted = executor.map_array(run_cell, jobs_tasks)
    outcomes = []
    for task, job in zip(tasks, submitted, strict=True):
        try:
            outcome = job.result()
        except Exception as err:  # the job itself failed: its log says why
            outcome = CellOutcome(task.cell.label, "failed", f"SLURM job {job.job_id}: {str(err).splitlines()[0]}")
        if progress is not None:
            progress(outcome)
        outcomes.append(outcome)
    return outcomes
