"""The cells of an ablation: one training run per combination of axis values and seed.

A cell's folder is ``<out>/cells/<axis=value,...>/seed<S>``; everything the cell's runs write goes
there (logs, ``checkpoints/last.ckpt``, ``metrics/*.json``, ``results.json``).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workflows.ablate.spec import AblationSpec


class CellFailed(RuntimeError):
    """A cell's run ended without a result (its subprocess failed, or left no checkpoint or
    metrics); the message names the cell and its log."""


Values = tuple[tuple[str, str], ...]


def cell_id(values: Values) -> str:
    """``(("fusion", "conv"), ("lr", "low"))`` -> ``"fusion=conv,lr=low"``."""
    return ",".join(f"{a}={v}" for a, v in values)


@dataclass(frozen=True)
class Cell:
    """One training run of the grid.

    Attributes:
        values: (axis, value) per axis, in axis order.
        seed: The run's seed.
        root: The cell's folder (absolute).
        configs: Recipe files: the base, then each value's overlays in axis order (absolute).
    """

    values: Values
    seed: int
    root: Path
    configs: tuple[Path, ...]

    @property
    def id(self) -> str:
        """The axis values, ``fusion=conv,lr=low`` (equal for every seed)."""
        return cell_id(self.values)

    @property
    def label(self) -> str:
        """``fusion=conv,lr=low,seed=0``."""
        return f"{self.id},seed={self.seed}"

    @property
    def checkpoint(self) -> Path:
        """The checkpoint the cell resumes from and is measured with."""
        return self.root / "checkpoints" / "last.ckpt"


def file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes (hex, first 16 characters)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def digest(payload: Any) -> str:
    """SHA-256 of a JSON-serialisable value (hex, first 16 characters)."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def grid(spec: AblationSpec) -> list[Values]:
    """Every combination of axis values, the first axis varying slowest."""
    return [
        tuple((axis.name, v.name) for axis, v in zip(spec.axes, combo, strict=True))
        for combo in itertools.product(*(axis.values for axis in spec.axes))
    ]


def configs_of(spec: AblationSpec, values: Values) -> tuple[Path, ...]:
    """The recipe files of the cell with ``values`` (absolute paths)."""
    files = list(spec.base)
    for axis_name, value in values:
        files += spec.axis(axis_name).value(value).overlays
    return tuple(p.resolve() for p in files)


def plan_cells(spec: AblationSpec, out: Path) -> list[Cell]:
    """Every cell of the grid and seed, grouped by axis values (seeds innermost)."""
    out = out.resolve()
    return [
        Cell(values, seed, out / "cells" / cell_id(values) / f"seed{seed}", configs_of(spec, values))
        for values in grid(spec)
        for seed in spec.seeds
    ]


def identity(spec: AblationSpec) -> dict[str, Any]:
    """What makes two ablations the same: the recipe files (as given, with their content digests),
    the axes, and the fit and seed arguments. Seeds, the reference, the measure and the table
    settings may change between runs into one folder (finished cells stay valid)."""
    return {
        "base": [[str(p), file_digest(p)] for p in spec.base],
        "axes": {a.name: {v.name: [[str(p), file_digest(p)] for p in v.overlays] for v in a.values} for a in spec.axes},
        "fit_args": list(spec.fit_args),
        "seed_args": list(spec.seed_args),
    }


def fit_fingerprint(spec: AblationSpec, cell: Cell) -> str:
    """Digest of everything that decides a cell's trained weights."""
    return digest(
        {
            "configs": [[str(p), file_digest(p)] for p in cell.configs],
            "fit_args": list(spec.fit_args),
            "seed_args": list(spec.seed_args),
            "seed": cell.seed,
        }
    )


def measure_fingerprint(spec: AblationSpec, cell: Cell) -> str:
    """Digest of the trained weights' fingerprint and the measure (name and arguments)."""
    return digest({"fit": fit_fingerprint(spec, cell), "measure": spec.measure, "args": list(spec.measure_args)})


def seed_arguments(spec: AblationSpec, seed: int) -> list[str]:
    """The seed arguments with ``{seed}`` replaced."""
    return [a.replace("{seed}", str(seed)) for a in spec.seed_args]
