"""What an ablation runs: a base recipe, axes of overlay files, seeds, a reference cell, extra
``gcut3r fit`` arguments and a measure.

A spec comes from a YAML file (:func:`load_spec`, keys below) and/or the command line
(:func:`parse_axis`, :func:`parse_seeds`); every problem is a one-line :class:`ConfigError` (a
missing file a :class:`MissingFileError`) that names the key and the fix.

.. code-block:: yaml

    name: demo_fusion                 # default: the file's stem (folder and W&B group name)
    base: [recipes/demo.yaml]         # recipe files every cell starts from
    axes:                             # one cell per combination of values (the grid)
      fusion:
        zeroconv: base                # `base` (or [] / null): no overlay
        conv: [recipes/ablations/demo_fusion_conv.yaml]
    seeds: [0, 1, 2]
    reference: {fusion: zeroconv}     # default: the first value of every axis
    fit_args: [--trainer.max_steps=400]
    seed_args: ["--seed_everything={seed}", "--model.init_args.seed={seed}"]
    measure: validate                 # validate | test | demo | eval:<suite>
    measure_args: []                  # appended to the measure's command lines
    metrics: [L2, trans_err]          # table metrics (fnmatch patterns); default: the measure's
    combos: [none, KPD]               # table prior combinations; default: all measured
    directions: {"*delta*": higher}   # per metric pattern; default: the measure's (errors: lower)

Relative paths are read from the current folder, like ``gcut3r fit --config``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from gcut3r.errors import ConfigError, MissingFileError
from gcut3r.recipes import resolve_recipe

Direction = Literal["lower", "higher"]

#: Names of ablations, axes and values: they become folder names and W&B groups.
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")

#: Arguments that give each cell its seed; ``{seed}`` is replaced by the seed.
DEFAULT_SEED_ARGS = ("--seed_everything={seed}", "--model.init_args.seed={seed}")

#: ``gcut3r fit`` options that the ablation sets per cell and a spec must leave alone.
RESERVED_ARGS = ("--trainer.default_root_dir", "--ckpt_path", "--print_config")

KEYS = (
    "name",
    "base",
    "axes",
    "seeds",
    "reference",
    "fit_args",
    "seed_args",
    "measure",
    "measure_args",
    "metrics",
    "combos",
    "directions",
)


@dataclass(frozen=True)
class AxisValue:
    """One value of an axis.

    Attributes:
        name: The value's name in folder names and tables (letters, digits, ``_ . -``).
        overlays: Recipe files applied after the base recipe for this value, in order (empty:
            the base alone).
    """

    name: str
    overlays: tuple[Path, ...] = ()


@dataclass(frozen=True)
class Axis:
    """One factor of the grid: a name and its values (at least one)."""

    name: str
    values: tuple[AxisValue, ...]

    def value(self, name: str) -> AxisValue:
        """The value called ``name``; a :class:`ConfigError` lists the axis' values otherwise."""
        for v in self.values:
            if v.name == name:
                return v
        raise ConfigError(f"axis {self.name!r} has no value {name!r}; its values: {', '.join(self.names)}")

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.values]


@dataclass
class AblationSpec:
    """An ablation: every combination of axis values, trained once per seed, then measured.

    Attributes:
        name: Name of the ablation (default output folder ``runs/ablate/<name>``, W&B group).
        base: Recipe files of every cell (``gcut3r fit --config`` order).
        axes: The grid's factors; a cell takes one value of each.
        seeds: Seeds; every cell is trained once per seed (paired comparisons use equal seeds).
        reference: The cell the others are compared with, {axis: value} (default: the first
            value of every axis).
        fit_args: Extra ``gcut3r fit`` arguments of every cell (after the recipe files).
        seed_args: Arguments giving a cell its seed, ``{seed}`` replaced by the seed.
        measure: How a trained cell is measured: ``validate``, ``test``, ``demo`` or
            ``eval:<suite>`` (:mod:`workflows.ablate.measures`).
        measure_args: Extra arguments of the measure's command lines.
        metrics: Metric name patterns (``fnmatch``) shown in the Markdown table (None: the
            measure's defaults); the CSV and JSON files hold every metric.
        combos: Prior combinations shown in the table (None: every measured one).
        directions: {metric pattern: ``lower`` | ``higher``}, which way is better, over the
            measure's defaults (errors: lower).
        source: The spec file, when there is one.
    """

    name: str
    base: list[Path]
    axes: list[Axis]
    seeds: list[int] = field(default_factory=lambda: [0])
    reference: dict[str, str] = field(default_factory=dict)
    fit_args: list[str] = field(default_factory=list)
    seed_args: list[str] = field(default_factory=lambda: list(DEFAULT_SEED_ARGS))
    measure: str = "validate"
    measure_args: list[str] = field(default_factory=list)
    metrics: list[str] | None = None
    combos: list[str] | None = None
    directions: dict[str, Direction] = field(default_factory=dict)
    source: Path | None = None

    def axis(self, name: str) -> Axis:
        for a in self.axes:
            if a.name == name:
                return a
        raise ConfigError(f"reference: no axis {name!r}; the axes: {', '.join(a.name for a in self.axes)}")

    def reference_values(self) -> tuple[tuple[str, str], ...]:
        """(axis, value) of the reference cell, in axis order."""
        return tuple((a.name, self.reference.get(a.name, a.values[0].name)) for a in self.axes)

    def check(self) -> AblationSpec:
        """Raise a one-line :class:`ConfigError` / :class:`MissingFileError` for the first problem;
        fill the reference's defaults. Returns ``self``."""
        where = f"spec {self.source}: " if self.source else ""
        _check_name(self.name, f"{where}name")
        if not self.base:
            raise ConfigError(f"{where}base: no recipe file; give at least one (e.g. base: [recipes/demo.yaml])")
        for path in self.base:
            _check_file(path, f"{where}base")
        if not self.axes:
            raise ConfigError(
                f"{where}axes: no axis; give one, e.g. axes: {{fusion: {{zeroconv: base, conv: [x.yaml]}}}}"
            )
        seen: set[str] = set()
        for axis in self.axes:
            _check_name(axis.name, f"{where}axes")
            if axis.name in seen:
                raise ConfigError(f"{where}axes: axis {axis.name!r} is given twice")
            seen.add(axis.name)
            if not axis.values:
                raise ConfigError(f"{where}axes.{axis.name}: no value; give at least one (value: [overlay.yaml])")
            if len(set(axis.names)) != len(axis.names):
                raise ConfigError(f"{where}axes.{axis.name}: a value is given twice ({', '.join(axis.names)})")
            for v in axis.values:
                _check_name(v.name, f"{where}axes.{axis.name}")
                for path in v.overlays:
                    _check_file(path, f"{where}axes.{axis.name}.{v.name}")
        if not self.seeds:
            raise ConfigError(f"{where}seeds: no seed; give at least one (seeds: [0, 1, 2])")
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"{where}seeds: {self.seeds} repeats a seed; give each once")
        if any(s < 0 for s in self.seeds):
            raise ConfigError(f"{where}seeds: {self.seeds} has a negative seed; seeds are integers >= 0")
        for name, value in self.reference.items():
            try:
                self.axis(name).value(value)
            except ConfigError as err:
                raise ConfigError(f"{where}reference: {err}") from None
        self.reference = dict(self.reference_values())
        for key in ("fit_args", "seed_args", "measure_args"):
            _check_args(getattr(self, key), f"{where}{key}")
        if not any("{seed}" in a for a in self.seed_args):
            raise ConfigError(f"{where}seed_args: no argument holds {{seed}}; e.g. --seed_everything={{seed}}")
        for pattern, direction in self.directions.items():
            if direction not in ("lower", "higher"):
                raise ConfigError(
                    f"{where}directions.{pattern}: {direction!r}; write lower or higher (which is better)"
                )
        return self


def _check_name(name: Any, key: str) -> None:
    if not isinstance(name, str) or not NAME_PATTERN.match(name):
        raise ConfigError(f"{key}: {name!r} is not a usable name; use letters, digits and _ . - (it names folders)")


def _check_file(path: Path, key: str) -> None:
    if not path.is_file():
        raise MissingFileError(f"{key}: {path} does not exist (relative paths are read from {Path.cwd()})")


def _check_args(args: Sequence[str], key: str) -> None:
    for a in args:
        if not isinstance(a, str) or not a.startswith("--"):
            raise ConfigError(f"{key}: {a!r} is not an option; write --key=value strings")
        option = a.split("=", 1)[0]
        if option in RESERVED_ARGS:
            raise ConfigError(f"{key}: {option} is set per cell by gcut3r ablate; remove it")
        if option == "--config":
            raise ConfigError(f"{key}: --config here is ambiguous; list recipe files under base or an axis value")


def _str_list(value: Any, key: str) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
        raise ConfigError(f"{key}: expected a list of strings, got {value!r}")
    return list(value)


def _overlays(value: Any, key: str) -> tuple[Path, ...]:
    if value is None or value == "base":
        return ()
    return tuple(Path(resolve_recipe(p)) for p in _str_list(value, key))


def parse_axes(value: Any, key: str = "axes") -> list[Axis]:
    """``{axis: {value: [overlay files] | overlay | base | null}}`` -> axes, in the given order."""
    if not isinstance(value, Mapping):
        raise ConfigError(f"{key}: expected a mapping {{axis: {{value: [overlay files]}}}}, got {value!r}")
    axes = []
    for name, values in value.items():
        if not isinstance(values, Mapping):
            raise ConfigError(f"{key}.{name}: expected a mapping {{value: [overlay files]}}, got {values!r}")
        axes.append(
            Axis(
                str(name),
                tuple(AxisValue(str(v), _overlays(files, f"{key}.{name}.{v}")) for v, files in values.items()),
            )
        )
    return axes


def parse_axis(text: str) -> Axis:
    """``NAME=VALUE_A:a.yaml[+b.yaml],VALUE_B:base`` (a bare ``base`` is the value ``base`` with no
    overlay) -> an :class:`Axis`."""
    name, sep, rest = text.partition("=")
    if not sep or not name or not rest:
        raise ConfigError(f"--axis {text!r}: write NAME=VALUE:overlay.yaml[+overlay2.yaml],VALUE2:base")
    values = []
    for item in rest.split(","):
        value, sep, files = item.partition(":")
        if not sep:
            if value != "base":
                raise ConfigError(
                    f"--axis {name}: value {value!r} has no overlay; write {value}:file.yaml or {value}:base"
                )
            files = "base"
        overlays = () if files == "base" else tuple(Path(resolve_recipe(f)) for f in files.split("+") if f)
        values.append(AxisValue(value, overlays))
    return Axis(name, tuple(values))


def parse_seeds(text: str) -> list[int]:
    """``"0,1,2"`` -> ``[0, 1, 2]``."""
    seeds = []
    for part in text.split(","):
        try:
            seeds.append(int(part.strip()))
        except ValueError:
            raise ConfigError(
                f"--seeds {text!r}: {part.strip()!r} is not an integer; write e.g. --seeds 0,1,2"
            ) from None
    return seeds


def parse_reference(text: str) -> dict[str, str]:
    """``"fusion=zeroconv,lr=base"`` -> ``{"fusion": "zeroconv", "lr": "base"}``."""
    out = {}
    for part in text.split(","):
        axis, sep, value = part.partition("=")
        if not sep or not axis or not value:
            raise ConfigError(f"--reference {text!r}: write AXIS=VALUE[,AXIS2=VALUE2]")
        out[axis.strip()] = value.strip()
    return out


def spec_from_mapping(data: Any, source: Path | None = None, default_name: str = "ablation") -> AblationSpec:
    """A spec from the parsed YAML of a spec file (checked with :meth:`AblationSpec.check` later)."""
    where = f"spec {source}" if source else "spec"
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping with the keys {', '.join(KEYS)}")
    unknown = [k for k in data if k not in KEYS]
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; the keys are {', '.join(KEYS)}")
    seeds = data.get("seeds", [0])
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        seeds = [seeds]
    if not isinstance(seeds, list) or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise ConfigError(f"{where}: seeds: expected a list of integers, got {seeds!r}")
    reference = data.get("reference") or {}
    if not isinstance(reference, Mapping):
        raise ConfigError(f"{where}: reference: expected a mapping {{axis: value}}, got {reference!r}")
    directions = data.get("directions") or {}
    if not isinstance(directions, Mapping):
        raise ConfigError(
            f"{where}: directions: expected a mapping {{metric pattern: lower|higher}}, got {directions!r}"
        )
    measure = data.get("measure", "validate")
    if not isinstance(measure, str):
        raise ConfigError(f"{where}: measure: expected a string (validate, test, demo, eval:<suite>), got {measure!r}")
    metrics = data.get("metrics")
    combos = data.get("combos")
    seed_args = data.get("seed_args")
    return AblationSpec(
        name=str(data.get("name") or default_name),
        base=[Path(resolve_recipe(p)) for p in _str_list(data.get("base"), f"{where}: base")],
        axes=parse_axes(data.get("axes") or {}, f"{where}: axes"),
        seeds=list(seeds),
        reference={str(k): str(v) for k, v in reference.items()},
        fit_args=_str_list(data.get("fit_args"), f"{where}: fit_args"),
        seed_args=_str_list(seed_args, f"{where}: seed_args") if seed_args is not None else list(DEFAULT_SEED_ARGS),
        measure=measure,
        measure_args=_str_list(data.get("measure_args"), f"{where}: measure_args"),
        metrics=_str_list(metrics, f"{where}: metrics") if metrics is not None else None,
        combos=[str(c) for c in _str_list(combos, f"{where}: combos")] if combos is not None else None,
        directions={str(k): v for k, v in directions.items()},
        source=source,
    )


def load_spec(path: Path) -> AblationSpec:
    """Read a spec file (not yet checked: see :meth:`AblationSpec.check`)."""
    import yaml

    path = Path(resolve_recipe(path))  # recipes/ablate/x.yaml: the shipped spec from any folder
    if not path.is_file():
        raise MissingFileError(f"--spec {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f" (line {mark.line + 1})" if mark is not None else ""
        raise ConfigError(f"spec {path}: not valid YAML{at}: {getattr(err, 'problem', err)}") from None
    return spec_from_mapping(data, source=path, default_name=path.stem)
