"""The ablation's plots (matplotlib, Agg backend).

* ``ablation_views.png``: the per-view metric (``L2/1`` .. ``L2/V``) against the view index, one
  panel per prior combination, one line per cell, error bars the 95 % intervals over seeds.
* ``ablation_bars.png``: one panel per table metric, bars per prior combination and cell, error
  bars the 95 % intervals (none with one seed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from workflows.ablate.report import combination_order, per_view
from workflows.ablate.stats import Row


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _err(row: Row) -> float:
    return row.interval.half if row.interval.defined else 0.0


def plot_views(path: Path, rows: Sequence[Row], title: str, base: str = "L2") -> bool:
    """Write ``path`` when there are per-view metrics ``<base>/i``; returns whether it did."""
    series = per_view(rows, base)
    if not series:
        return False
    plt = _pyplot()
    cells = list(dict.fromkeys(c for c, _ in series))
    combos = combination_order([k for _, k in series])
    cols = min(4, len(combos))
    nrows = math.ceil(len(combos) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.2 * cols, 2.8 * nrows), squeeze=False, sharey=True)
    for ax, combo in zip(axes.flat, combos, strict=False):
        for cell in cells:
            views = series.get((cell, combo))
            if not views:
                continue
            x = np.arange(1, len(views) + 1)
            ax.errorbar(
                x, [r.interval.mean for r in views], yerr=[_err(r) for r in views], marker="o", capsize=3, label=cell
            )
            ax.set_xticks(x)
        ax.set_title(combo, fontsize=10)
        ax.set_xlabel("view index")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(combos) :]:
        ax.axis("off")
    axes[0][0].set_ylabel(f"{base} (mean, 95 % CI)")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def plot_bars(path: Path, rows: Sequence[Row], metrics: Sequence[str], title: str) -> bool:
    """Write ``path`` with one panel per metric; returns whether there was anything to plot."""
    metrics = [m for m in metrics if any(r.metric == m for r in rows)]
    if not metrics:
        return False
    plt = _pyplot()
    cells = list(dict.fromkeys(r.cell for r in rows))
    fig, axes = plt.subplots(
        len(metrics), 1, figsize=(max(6.0, 1.2 * len(cells) + 5), 2.8 * len(metrics)), squeeze=False
    )
    width = 0.8 / max(len(cells), 1)
    for ax, metric in zip(axes[:, 0], metrics, strict=True):
        mrows = [r for r in rows if r.metric == metric]
        combos = combination_order([r.combo for r in mrows])
        x = np.arange(len(combos))
        for i, cell in enumerate(cells):
            found = {r.combo: r for r in mrows if r.cell == cell}
            means = [found[c].interval.mean if c in found else np.nan for c in combos]
            errs = [_err(found[c]) if c in found else 0.0 for c in combos]
            ax.bar(x + (i - (len(cells) - 1) / 2) * width, means, width, yerr=errs, capsize=3, label=cell)
        ax.set_xticks(x, combos)
        ax.set_ylabel(f"{metric} ({mrows[0].direction} is better)", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=7, ncol=min(len(cells), 3))
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True
