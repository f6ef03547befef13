"""The ablation's tables: ``ablation.md`` (per table metric: every cell and prior combination with
its mean ± 95 % interval and the paired difference against the reference), ``ablation.csv`` (every
metric, one row per cell, combination and metric), ``ablation_seeds.csv`` (every per-seed value).
"""

from __future__ import annotations

import csv
import fnmatch
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gcut3r.guidance.registry import LABEL_PATTERN
from workflows.ablate.measures import ALL
from workflows.ablate.stats import CONFIDENCE, Row, paired_difference

BETTER = {"lower": "lower is better", "higher": "higher is better"}


def combination_order(labels: Sequence[str]) -> list[str]:
    """Prior combinations in table order: ``none``, then by number of priors, each size in the
    modalities' order (read from the longest label: K, P, D, KP, KD, PD, KPD), ``overall`` last."""
    present = list(dict.fromkeys(labels))
    tokens = {c: LABEL_PATTERN.findall(c) for c in present if c not in ("none", ALL)}
    longest = max(tokens.values(), key=len, default=[])
    rank = {t: i for i, t in enumerate(longest)}

    def key(c: str) -> tuple:
        if c == "none":
            return (0, 0, ())
        if c == ALL:
            return (2, 0, ())
        t = tokens[c]
        return (1, len(t), tuple(rank.get(x, len(rank)) for x in t), c)

    return sorted(present, key=key)


def table_metrics(rows: Sequence[Row], patterns: Sequence[str]) -> list[str]:
    """The metrics matching ``patterns`` (``fnmatch``), in pattern order, then name order."""
    names = list(dict.fromkeys(r.metric for r in rows))
    out: list[str] = []
    for p in patterns:
        out += [n for n in names if fnmatch.fnmatchcase(n, p) and n not in out]
    return out


def decimals(values: Sequence[float]) -> int:
    """Decimals that give the median magnitude of ``values`` four significant digits (0..8)."""
    mags = sorted(abs(v) for v in values if math.isfinite(v) and v != 0)
    if not mags:
        return 4
    return min(8, max(0, 3 - math.floor(math.log10(mags[len(mags) // 2]))))


def fmt(x: float, places: int = 4, signed: bool = False) -> str:
    """``x`` with ``places`` decimals (``nan`` for a missing value)."""
    if not math.isfinite(x):
        return "nan"
    return f"{x:+.{places}f}" if signed else f"{x:.{places}f}"


def _mean_cell(row: Row, places: int) -> str:
    iv = row.interval
    if not iv.defined:
        return f"{fmt(iv.mean, places)} (n = 1: no interval)" if iv.n == 1 else fmt(iv.mean, places)
    return f"{fmt(iv.mean, places)} ± {fmt(iv.half, places)}"


def _paired_cells(row: Row, places: int) -> list[str]:
    if row.is_reference:
        return ["—", "—", "—"]
    p = row.paired
    if p is None:
        return ["no reference value", "", ""]
    d = p.difference
    interval = f" [{fmt(d.low, places, True)}, {fmt(d.high, places, True)}]" if d.defined else " (n = 1: no interval)"
    rel = "nan" if not math.isfinite(p.relative) else f"{p.relative:+.1f} %"
    return [f"{fmt(d.mean, places, True)}{interval}", rel, p.verdict]


def markdown(
    rows: Sequence[Row],
    metrics: Sequence[str],
    combos: Sequence[str] | None,
    title: str,
    header: Sequence[str] = (),
    notes: Sequence[str] = (),
) -> str:
    """The Markdown tables: one per metric, rows by prior combination then cell."""
    pct = round(100 * CONFIDENCE)
    lines = [f"# {title}", "", *header, ""] if header else [f"# {title}", ""]
    cells = list(dict.fromkeys(r.cell for r in rows))
    for metric in metrics:
        mrows = [r for r in rows if r.metric == metric]
        if not mrows:
            continue
        order = combination_order([r.combo for r in mrows])
        if combos is not None:
            order = [c for c in order if c in combos]
        places = decimals([r.interval.mean for r in mrows])
        lines += [f"## {metric} ({BETTER[mrows[0].direction]})", ""]
        lines.append(f"| priors | cell | mean ± {pct} % CI | seeds | Δ vs reference [{pct} % CI] | Δ % | verdict |")
        lines.append("|---|---|--:|--:|--:|--:|---|")
        for combo in order:
            for cell in cells:
                row = next((r for r in mrows if r.combo == combo and r.cell == cell), None)
                if row is None:
                    continue
                name = f"{cell} (reference)" if row.is_reference else cell
                cols = [combo, name, _mean_cell(row, places), str(row.interval.n), *_paired_cells(row, places)]
                lines.append("| " + " | ".join(cols) + " |")
        lines.append("")
    lines += within_cells(rows, metrics, combos)
    lines += list(notes)
    return "\n".join(lines).rstrip() + "\n"


def within_cells(rows: Sequence[Row], metrics: Sequence[str], combos: Sequence[str] | None) -> list[str]:
    """Markdown lines: per metric, cell and prior combination, the paired difference against the
    same cell's ``none`` row (same seeds): what the priors buy inside one model."""
    pct = round(100 * CONFIDENCE)
    lines: list[str] = []
    for metric in metrics:
        mrows = [r for r in rows if r.metric == metric]
        nones = {r.cell: r for r in mrows if r.combo == "none"}
        order = [c for c in combination_order([r.combo for r in mrows]) if c not in ("none", ALL)]
        if combos is not None:
            order = [c for c in order if c in combos]
        pairs = [(r, nones[r.cell]) for c in order for r in mrows if r.combo == c and r.cell in nones]
        if not pairs:
            continue
        places = decimals([r.interval.mean for r in mrows])
        lines += [f"## {metric}: each combination against the same cell's no-prior row", ""]
        lines.append(f"| cell | priors | Δ vs none [{pct} % CI] | Δ % | verdict |")
        lines.append("|---|---|--:|--:|---|")
        for cell in dict.fromkeys(r.cell for r, _ in pairs):
            for row, none in ((r, n) for r, n in pairs if r.cell == cell):
                p = paired_difference(row.per_seed, none.per_seed, row.direction)
                d = p.difference
                interval = f" [{fmt(d.low, places, True)}, {fmt(d.high, places, True)}]" if d.defined else ""
                rel = "nan" if not math.isfinite(p.relative) else f"{p.relative:+.1f} %"
                lines.append(f"| {cell} | {row.combo} | {fmt(d.mean, places, True)}{interval} | {rel} | {p.verdict} |")
        lines.append("")
    return lines


def row_record(row: Row, axes: Sequence[str]) -> dict[str, Any]:
    """One CSV / JSON row of the aggregate."""
    iv, p = row.interval, row.paired
    record: dict[str, Any] = {"cell": row.cell, **{a: row.values.get(a, "") for a in axes}}
    record |= {
        "combination": row.combo,
        "metric": row.metric,
        "better": row.direction,
        "n": iv.n,
        "seeds": " ".join(str(s) for s in row.per_seed),
        "mean": iv.mean,
        "std": iv.std,
        "ci_low": iv.low,
        "ci_high": iv.high,
        "ci_half": iv.half,
        "reference": row.reference,
        "paired_n": p.difference.n if p else "",
        "diff_mean": p.difference.mean if p else "",
        "diff_ci_low": p.difference.low if p else "",
        "diff_ci_high": p.difference.high if p else "",
        "diff_relative_pct": p.relative if p else "",
        "verdict": p.verdict if p else ("reference" if row.is_reference else ""),
    }
    return record


def write_csv(path: Path, rows: Sequence[Row], axes: Sequence[str]) -> None:
    records = [row_record(r, axes) for r in rows]
    if not records:
        path.write_text("")
        return
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(records[0]))
        w.writeheader()
        w.writerows(records)


def write_seeds_csv(path: Path, rows: Sequence[Row], axes: Sequence[str]) -> None:
    """Every per-seed value: cell, axes, seed, combination, metric, value."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["cell", *axes, "seed", "combination", "metric", "value"])
        for r in rows:
            for seed, value in r.per_seed.items():
                w.writerow([r.cell, *(r.values.get(a, "") for a in axes), seed, r.combo, r.metric, value])


def per_view(rows: Sequence[Row], base: str = "L2") -> dict[tuple[str, str], list[Row]]:
    """{(cell, combination): rows of ``<base>/1`` .. ``<base>/V``} in view order."""
    pattern = re.compile(rf"^{re.escape(base)}/(\d+)$")
    out: dict[tuple[str, str], list[tuple[int, Row]]] = {}
    for r in rows:
        m = pattern.match(r.metric)
        if m:
            out.setdefault((r.cell, r.combo), []).append((int(m.group(1)), r))
    return {k: [r for _, r in sorted(v, key=lambda x: x[0])] for k, v in out.items()}
