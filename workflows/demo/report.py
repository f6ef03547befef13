"""The demo's result table (shaped like the paper's Table 3), its JSON and Markdown files and a plot.

Rows: the 2^M prior combinations; columns: which priors are given (one column per modality,
headed by its ``heading``, e.g. K, R,t, D), ``L2/1..V`` (normalised point-map error per view
index, lower is better), ``ATE`` (metres, Sim(3)-aligned) and the change of the mean L2 against
the no-prior row.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcut3r.guidance.combinations import heading_of
from workflows.demo.evaluate import ComboResult


def _baseline(results: Sequence[ComboResult]) -> ComboResult:
    """The trained model's no-prior row (the reference of "mean L2 vs none")."""
    for r in results:
        if r.key == "none" and not r.model:
            return r
    return results[0]


def format_table(results: Sequence[ComboResult], title: str = "", names: Sequence[str] | None = None) -> str:
    """A fixed-width text table (also valid Markdown). ``names``: the modalities, in column order
    (default: as they first appear in the rows)."""
    base = _baseline(results)
    views = len(results[0].l2)
    if names is None:
        names = list(dict.fromkeys(p for r in results for p in r.key.split("+") if p != "none"))
    flags = [(n, heading_of(n)) for n in names]
    models = any(r.model for r in results)  # a row of another model (the base): a model column
    head = (
        (["model"] if models else [])
        + [h for _, h in flags]
        + [f"L2/{i + 1}" for i in range(views)]
        + ["ATE (m)", "mean L2 vs none", "scale-free L2"]
    )
    lines = [f"**{title}**", ""] if title else []
    lines.append("| " + " | ".join(head) + " |")
    first = 1 if models else 0
    lines.append(
        "|"
        + "|".join(":--" if i < first else ":-:" if i < first + len(flags) else "--:" for i in range(len(head)))
        + "|"
    )
    for r in results:
        present = set(r.key.split("+"))
        cells = [r.model or "G-CUT3R"] if models else []
        cells += ["+" if n in present else "-" for n, _ in flags]
        cells += [f"{x:.3f}" for x in r.l2] + [f"{r.ate:.3f}"]
        change = 100.0 * (r.mean_l2 - base.mean_l2) / max(base.mean_l2, 1e-12)
        cells.append("—" if r is base else f"{change:+.1f} %".replace("-0.0 %", "+0.0 %"))
        cells.append(f"{r.l2_scale_free:.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        f"{results[0].sequences} held-out sequences of {views} views; exact ground-truth priors per row. "
        "L2: metric scale counts (the images do not reveal it); scale-free L2: the prediction's own scale."
    )
    return "\n".join(lines)


def results_json(results: Sequence[ComboResult], meta: dict[str, Any]) -> dict[str, Any]:
    """Plain data for ``results.json``."""
    rows = [
        {
            "combination": r.key,
            "label": r.label,
            "L2_per_view": r.l2,
            "L2_mean": r.mean_l2,
            "L2_scale_free": r.l2_scale_free,
            "ATE_m": r.ate,
            "rot_err_deg": r.rot_err_deg,
            "sequences": r.sequences,
            "model": r.model or "trained",
        }
        for r in results
    ]
    return {"meta": meta, "results": rows}


def write_report(
    out: Path, results: Sequence[ComboResult], meta: dict[str, Any], title: str, names: Sequence[str] | None = None
) -> str:
    """Write ``results.json``, ``table.md`` and ``ablation.png`` under ``out``; return the table."""
    out.mkdir(parents=True, exist_ok=True)
    table = format_table(results, title, names)
    (out / "table.md").write_text(table + "\n")
    (out / "results.json").write_text(json.dumps(results_json(results, meta), indent=1) + "\n")
    plot_results(out / "ablation.png", results, title)
    return table


def plot_results(path: Path, results: Sequence[ComboResult], title: str = "") -> None:
    """L2 per view index (one line per combination) and ATE per combination (bars)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    views = np.arange(1, len(results[0].l2) + 1)
    for r in results:
        ax1.plot(views, r.l2, marker="o", label=r.label, linewidth=2.5 if r.key in ("none",) else 1.5)
    ax1.set_xlabel("view index")
    ax1.set_ylabel("point-map L2 (normalised)")
    ax1.set_xticks(views)
    ax1.legend(ncol=2, fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.bar([r.label for r in results], [r.ate for r in results], color="tab:blue")
    ax2.set_ylabel("ATE (m, Sim(3))")
    ax2.grid(axis="y", alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
