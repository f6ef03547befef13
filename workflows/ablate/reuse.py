"""Cells shared between ablations: ``gcut3r ablate --reuse OTHER_OUT``.

Two ablations often contain the same run: the reference of a placement ablation (the base recipe
alone, seeds 0-2) is the ZeroConv cell of a fusion ablation on the same base. A cell's measure
fingerprint (:func:`workflows.ablate.plan.measure_fingerprint`) digests everything that decides
its results — the recipe files and their contents, the fit and seed arguments, the seed and the
measure — and nothing about the ablation it belongs to, so a finished cell of another ablation
with the same fingerprint *is* this cell's run. Reusing copies that cell folder into this one
(checkpoints, logs, metrics) and rewrites its ``results.json`` and ``cell.json`` for this cell,
with ``reused_from`` naming the source; the logs inside keep the source's paths.

Only regular files and folders are copied, never through a link: a symbolic link (to a file, to
a folder outside the cell, or a loop back into it), a named pipe or a device in the source cell is
skipped and counted with a warning, and a cell folder or ``results.json`` that is itself a link is
not a finished cell of that ablation.

Only cells with nothing of their own (no results, no checkpoint) are filled this way: a cell
that trained here is resumed or kept, never replaced.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import warnings
from collections.abc import Sequence
from pathlib import Path

from gcut3r.errors import ConfigError
from workflows.ablate.cells import CellTask, write_cell_record


def finished_cells(sources: Sequence[Path]) -> dict[str, Path]:
    """``{measure fingerprint: cell folder}`` of the finished cells under each ablation folder in
    ``sources`` (``<source>/cells/*/seed*/results.json``); the first source wins a tie."""
    found: dict[str, Path] = {}
    for source in sources:
        cells = Path(source) / "cells"
        if not cells.is_dir():
            raise ConfigError(f"--reuse {source}: no ablation there (no {cells}); give an ablation's output folder")
        for results in sorted(cells.glob("*/seed*/results.json")):
            if _linked(results, cells):
                continue
            try:
                fingerprint = json.loads(results.read_text()).get("fingerprint")
            except json.JSONDecodeError:
                continue
            if fingerprint and fingerprint not in found:
                found[fingerprint] = results.parent
    return found


def _linked(path: Path, top: Path) -> bool:
    """True when ``path`` or one of its folders below ``top`` is a symbolic link."""
    while path != top and path != path.parent:
        if path.is_symlink():
            return True
        path = path.parent
    return False


def copy_regular(source: Path, dest: Path) -> int:
    """Copy the folder ``source`` to ``dest`` (created), regular files and folders only, without
    following any link; returns how many other entries (links, pipes, devices...) were skipped."""
    dest.mkdir(parents=True)
    skipped = 0
    with os.scandir(source) as entries:
        for entry in entries:
            mode = entry.stat(follow_symlinks=False).st_mode
            if stat.S_ISDIR(mode):
                skipped += copy_regular(Path(entry.path), dest / entry.name)
            elif stat.S_ISREG(mode):
                shutil.copy2(entry.path, dest / entry.name, follow_symlinks=False)
            else:
                skipped += 1
    return skipped


def reusable(task: CellTask, found: dict[str, Path]) -> Path | None:
    """The source cell folder for ``task``, or None (no match, or the cell has work of its own)."""
    root = task.cell.root
    own = (root / "results.json").is_file() or task.cell.checkpoint.is_file()
    source = found.get(task.measure_fingerprint)
    if own or source is None or source.resolve() == root.resolve():
        return None
    return source


def reuse(task: CellTask, source: Path) -> int:
    """Copy the finished cell ``source`` into ``task``'s folder as this cell's run; returns how
    many entries that are not regular files or folders were skipped (and warns when any were)."""
    from gcut3r.train.results import write_json_atomic

    root = task.cell.root
    if root.is_symlink():
        root.unlink()  # a link in this ablation's own folder: removed, never followed
    elif root.exists():
        shutil.rmtree(root)  # holds at most the ablation's own overlay (no results, no checkpoint)
    skipped = copy_regular(source, root)
    if skipped:
        warnings.warn(
            f"--reuse {source}: skipped {skipped} entries that are not regular files or folders (symbolic links, "
            "pipes...); only regular files are copied",
            stacklevel=2,
        )
    results = json.loads((root / "results.json").read_text())
    write_cell_record(task, reused_from=str(source))
    (root / "ablate.yaml").write_text(task.overlay)
    write_json_atomic(
        root / "results.json",
        {**results, "cell": task.cell.id, "values": dict(task.cell.values), "reused_from": str(source)},
    )
    return skipped
