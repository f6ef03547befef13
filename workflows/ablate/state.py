"""The ablation's record in its output folder, ``<out>/ablation.json``, and the refusal to mix
ablations: a folder made by one ablation is not reused by another unless ``--overwrite``.

``ablation.json`` is written before any cell runs (with the spec's settings and identity, see
:func:`workflows.ablate.plan.identity`) and rewritten with the aggregated results at the end.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from gcut3r.errors import ConfigError
from gcut3r.train.results import write_json_atomic
from workflows.ablate.spec import AblationSpec

RECORD = "ablation.json"


def spec_settings(spec: AblationSpec) -> dict[str, Any]:
    """The spec as plain data (recorded in ``ablation.json``)."""
    return {
        "name": spec.name,
        "source": str(spec.source) if spec.source else None,
        "base": [str(p) for p in spec.base],
        "axes": {a.name: {v.name: [str(p) for p in v.overlays] for v in a.values} for a in spec.axes},
        "seeds": list(spec.seeds),
        "reference": dict(spec.reference),
        "fit_args": list(spec.fit_args),
        "seed_args": list(spec.seed_args),
        "measure": spec.measure,
        "measure_args": list(spec.measure_args),
        "metrics": spec.metrics,
        "combos": spec.combos,
        "directions": dict(spec.directions),
    }


def _first_difference(old: Any, new: Any, key: str = "") -> str:
    if isinstance(old, dict) and isinstance(new, dict):
        for k in list(old) + [k for k in new if k not in old]:
            if old.get(k) != new.get(k):
                return _first_difference(old.get(k), new.get(k), f"{key}.{k}" if key else str(k))
    return key or "settings"


def trained_cells(out: Path) -> list[Path]:
    """Cell folders under ``out`` that hold a checkpoint or results (work a rerun would discard)."""
    cells = out / "cells"
    if not cells.is_dir():
        return []
    return sorted(
        c for c in cells.glob("*/*") if (c / "results.json").is_file() or (c / "checkpoints" / "last.ckpt").is_file()
    )


def claim(out: Path, spec: AblationSpec, identity: dict[str, Any], overwrite: bool) -> None:
    """Make ``out`` this ablation's folder, or refuse: a folder of another ablation (other recipe
    files or contents, axes, fit or seed arguments) that holds trained cells, or a non-empty
    folder that no ablation made, is used only with ``overwrite``. Writes the record."""
    record = out / RECORD
    if record.is_file():
        try:
            old = json.loads(record.read_text())
        except json.JSONDecodeError:
            old = {}
        if old.get("identity") != identity and not overwrite and trained_cells(out):
            what = _first_difference(old.get("identity", {}), identity)
            raise ConfigError(
                f"--out {out} holds the ablation {old.get('spec', {}).get('name')!r} with other settings ({what} "
                "differs, recipe contents included); pass --overwrite to rerun its cells or choose another --out"
            )
    elif out.exists() and (not out.is_dir() or any(out.iterdir())) and not overwrite:
        raise ConfigError(
            f"--out {out} exists and no ablation made it (no {RECORD}); choose another --out or pass --overwrite"
        )
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(record, {"spec": spec_settings(spec), "identity": identity, "status": "running"})


def finish(out: Path, spec: AblationSpec, identity: dict[str, Any], extra: dict[str, Any]) -> None:
    """Rewrite the record with the results (``extra``: cells, aggregates)."""
    write_json_atomic(out / RECORD, {"spec": spec_settings(spec), "identity": identity, **extra})
