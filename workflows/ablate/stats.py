"""Across seeds: mean and confidence interval per cell, and paired differences against the reference.

For a cell, prior combination and metric with per-seed values x_1..x_n:

* mean ± 95 % confidence interval: x̄ ± t_{0.975, n-1} · s / √n (Student's t, ``scipy.stats.t``;
  s the sample standard deviation). With one seed the interval is undefined (reported as such).
* paired difference against the reference cell, over the seeds both have: d_i = x_i − r_i, its
  mean and t interval as above (seeds pair the runs: same data order, same prior draws), the
  relative change 100 · d̄ / |r̄| (%), and a verdict: ``inconclusive`` when the interval contains 0
  (or is undefined), else ``better`` / ``worse`` by the metric's direction (lower is better for
  errors).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from workflows.ablate.spec import Direction

CONFIDENCE = 0.95


@dataclass(frozen=True)
class Interval:
    """Mean and two-sided t confidence interval of ``n`` values (``low`` / ``high`` / ``half``
    are NaN when n < 2; ``std`` is the sample standard deviation, ddof 1)."""

    mean: float
    low: float
    high: float
    half: float
    std: float
    n: int

    @property
    def defined(self) -> bool:
        return self.n >= 2 and math.isfinite(self.half)

    def contains(self, x: float) -> bool:
        return self.defined and self.low <= x <= self.high


def mean_interval(values: Sequence[float], confidence: float = CONFIDENCE) -> Interval:
    """Mean and t interval of ``values``: x̄ ± t.ppf((1 + confidence) / 2, n − 1) · s / √n."""
    from scipy import stats

    x = np.asarray(list(values), dtype=np.float64)
    n = len(x)
    if n == 0:
        nan = float("nan")
        return Interval(nan, nan, nan, nan, nan, 0)
    mean = float(x.mean())
    if n < 2:
        nan = float("nan")
        return Interval(mean, nan, nan, nan, nan, 1)
    std = float(x.std(ddof=1))
    half = float(stats.t.ppf((1 + confidence) / 2, n - 1) * std / math.sqrt(n))
    return Interval(mean, mean - half, mean + half, half, std, n)


def verdict(difference: Interval, direction: Direction) -> str:
    """``better`` / ``worse`` when the interval of the difference (cell − reference) excludes 0,
    else ``inconclusive`` (also when it is undefined: one seed)."""
    if not difference.defined or difference.contains(0.0) or not math.isfinite(difference.mean):
        return "inconclusive"
    lower = difference.high < 0
    return "better" if lower == (direction == "lower") else "worse"


@dataclass(frozen=True)
class PairedDifference:
    """Cell minus reference over the seeds both have.

    Attributes:
        difference: Mean and interval of the per-seed differences.
        reference_mean: Mean of the reference over those seeds.
        relative: 100 · mean difference / |reference mean| (%; NaN when the reference is 0).
        verdict: ``better`` / ``worse`` / ``inconclusive``.
        seeds: The paired seeds.
    """

    difference: Interval
    reference_mean: float
    relative: float
    verdict: str
    seeds: tuple[int, ...]


def paired_difference(
    cell: Mapping[int, float], reference: Mapping[int, float], direction: Direction, confidence: float = CONFIDENCE
) -> PairedDifference:
    """Paired comparison of per-seed values {seed: value} of a cell and the reference."""
    seeds = tuple(sorted(set(cell) & set(reference)))
    diff = mean_interval([cell[s] - reference[s] for s in seeds], confidence)
    ref = float(np.mean([reference[s] for s in seeds])) if seeds else float("nan")
    relative = 100.0 * diff.mean / abs(ref) if seeds and ref != 0 and math.isfinite(ref) else float("nan")
    return PairedDifference(diff, ref, relative, verdict(diff, direction), seeds)


@dataclass
class Row:
    """One cell, prior combination and metric across seeds.

    Attributes:
        cell: Cell id (``fusion=conv``).
        values: {axis: value}.
        combo: Prior combination label (``none``, ``KPD``, ``overall``).
        metric: Metric name (``L2``, ``L2/1``, ``ATE``, ...).
        direction: Which way is better.
        per_seed: {seed: value}.
        interval: Mean and interval over the seeds.
        paired: Against the reference cell (None for the reference itself or when it lacks the metric).
        reference: The reference cell's id.
    """

    cell: str
    values: dict[str, str]
    combo: str
    metric: str
    direction: Direction
    per_seed: dict[int, float]
    interval: Interval
    paired: PairedDifference | None = None
    reference: str = ""

    @property
    def is_reference(self) -> bool:
        return self.cell == self.reference


def aggregate(
    results: Iterable[Mapping[str, Any]],
    reference: str,
    direction_of: Callable[[str], Direction],
    confidence: float = CONFIDENCE,
) -> list[Row]:
    """Rows of every (cell, combination, metric) in ``results`` (the cells' ``results.json``
    payloads: ``cell``, ``values``, ``seed``, ``metrics`` {combination: {metric: value}}), with
    paired differences against the cell ``reference``; in order of first appearance."""
    per: dict[tuple[str, str, str], dict[int, float]] = {}
    values: dict[str, dict[str, str]] = {}
    for r in results:
        values[r["cell"]] = dict(r["values"])
        for combo, metrics in r["metrics"].items():
            for metric, value in metrics.items():
                per.setdefault((r["cell"], combo, metric), {})[int(r["seed"])] = float(value)
    rows = []
    for (cell, combo, metric), seeds in per.items():
        direction = direction_of(metric)
        ordered = dict(sorted(seeds.items()))
        interval = mean_interval(list(ordered.values()), confidence)
        row = Row(cell, values[cell], combo, metric, direction, ordered, interval, reference=reference)
        ref = per.get((reference, combo, metric))
        if cell != reference and ref:
            row.paired = paired_difference(seeds, ref, direction, confidence)
        rows.append(row)
    return rows
