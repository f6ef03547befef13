"""Where recipe files are found: as given (a checkout, or the user's own files), else among the
recipes shipped with the package.

The repository's top-level ``recipes/`` folder is the editable source; installed from a wheel it
is the package ``recipes`` (its YAML files as package data), found with :mod:`importlib.resources`.
So ``gcut3r fit --config demo`` (or ``recipes/demo.yaml``, or ``paper/table3_data``) works from
any folder: a name that is not a file here is looked up in the shipped recipes, with an optional
leading ``recipes/`` and ``.yaml`` suffix. A file that exists where it is given always wins.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Sequence
from pathlib import Path

#: The importable package that holds the shipped recipes.
PACKAGE = "recipes"
#: A file every copy of the shipped recipes has (tells ours from another package of that name).
MARKER = "demo.yaml"
_CONFIG_FLAGS = ("--config", "-c")


def shipped_recipes() -> Path | None:
    """The folder of the shipped recipes (the checkout's ``recipes/`` or the installed package),
    or None when there is none."""
    spec = importlib.util.find_spec(PACKAGE)
    locations = list(spec.submodule_search_locations or []) if spec is not None else []
    # a checkout whose editable install predates the recipes package: the folder beside gcut3r/
    locations.append(str(Path(__file__).resolve().parents[1] / PACKAGE))
    for location in locations:
        root = Path(location)
        if (root / MARKER).is_file():
            return root
    return None


def resolve_recipe(text: str | Path) -> str:
    """``text`` when it names an existing file (or is absolute); else the shipped recipe it names
    (``demo``, ``demo.yaml``, ``recipes/ablations/demo_fusion_conv.yaml``); else ``text`` unchanged
    (the reader then reports the missing file)."""
    given = Path(text)
    if given.exists() or given.is_absolute():
        return str(text)
    root = shipped_recipes()
    if root is None:
        return str(text)
    parts = given.parts[1:] if given.parts[:1] == (PACKAGE,) else given.parts
    if not parts:
        return str(text)
    candidate = root.joinpath(*parts)
    if not candidate.suffix:
        candidate = candidate.with_suffix(".yaml")
    return str(candidate) if candidate.is_file() else str(text)


def resolve_config_args(argv: Sequence[str]) -> list[str]:
    """``argv`` with the value of every ``--config X`` / ``--config=X`` / ``-c X`` passed through
    :func:`resolve_recipe` (everything else unchanged)."""
    out: list[str] = []
    take = False
    for arg in argv:
        if take:
            out.append(resolve_recipe(arg))
            take = False
        elif arg in _CONFIG_FLAGS:
            out.append(arg)
            take = True
        elif arg.startswith("--config="):
            out.append("--config=" + resolve_recipe(arg.split("=", 1)[1]))
        else:
            out.append(arg)
    return out
