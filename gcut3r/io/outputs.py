"""Where verbs write: never over an input, never over existing files unless asked (``--overwrite``).

Paths are compared after resolving symlinks and ``..``; "inside" means one path is the other or
one of its parent folders (so an output folder that holds the input images, or lies inside them,
is refused, and so is an output file inside an input folder). A missing folder of an output is
created by the writer; it is checked here that it can be (no file in the way, writable).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from gcut3r.errors import InputError


def _overlap(a: Path, b: Path) -> bool:
    return a == b or a in b.parents or b in a.parents


def _check_creatable(out: Path, option: str) -> None:
    """The nearest existing folder above ``out`` is a writable folder (so ``out``'s missing
    folders can be created)."""
    existing = next(p for p in out.absolute().parents if p.exists())
    if not existing.is_dir():
        raise InputError(f"{option} {out}: {existing} is a file, so the folder cannot be created; choose another path")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(f"{option} {out}: {existing} is not writable; choose another path")


def check_output_file(out: str | Path, inputs: Iterable[str | Path], overwrite: bool, option: str = "--out") -> Path:
    """An output file: not a folder, not one of ``inputs`` nor inside an input folder, new unless
    ``overwrite``, in a folder that exists or can be created (the writer creates it)."""
    out = Path(out)
    target = out.resolve()
    for inp in inputs:
        if not Path(inp).exists():
            continue
        source = Path(inp).resolve()
        if target == source:
            raise InputError(f"{option} {out} is the input {inp}; write the output to another file")
        if source in target.parents:
            raise InputError(
                f"{option} {out} lies inside the input {inp} (it would be written among what is read); "
                "write it outside that folder"
            )
    if out.is_dir():
        raise InputError(f"{option} {out} is a folder; give a file name")
    if out.exists() and not overwrite:
        raise InputError(f"{option} {out} exists; pass --overwrite to replace it or choose another name")
    _check_creatable(out, option)
    return out


def check_output_dir(out: str | Path, inputs: Iterable[str | Path], overwrite: bool, option: str = "--out") -> Path:
    """An output folder: not a file, not overlapping any of ``inputs`` (input folders, prior files
    and folders), and empty or absent unless ``overwrite``. Nothing is created here."""
    out = Path(out)
    target = out.resolve()
    for inp in inputs:
        if _overlap(target, Path(inp).resolve()):
            raise InputError(
                f"{option} {out} overlaps the input {inp} (the outputs would be written over or among the inputs); "
                "choose an output folder outside the capture"
            )
    if out.exists() and not out.is_dir():
        raise InputError(f"{option} {out} is a file; give a folder (it is created if missing)")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise InputError(f"{option} {out} is not empty; pass --overwrite to write into it or choose a new folder")
    if not out.exists():
        _check_creatable(out, option)
    return out
