"""The demo's pretrained tiny CUT3R: the stand-in for the official checkpoint that the demo's
G-CUT3R fine-tunes, shipped in ``workflows/demo/assets/`` with its training log and evaluation.

* ``cut3r_tiny_base.pth`` — weights-only ``gcut3r`` checkpoint of a plain ``cut3r_tiny_dpt``
  (``recipes/demo_base.yaml`` has the command lines that retrain it);
* ``cut3r_tiny_base.json`` — its held-out evaluation (:func:`base_record`), which
  ``tests/demo/test_base.py`` reproduces from the shipped weights;
* ``cut3r_tiny_base.metrics.csv`` — the training run's logged metrics.

Extents are in metres, in the first camera's frame (OpenCV: x right, y down, z forward).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

ASSETS = Path(__file__).resolve().parent / "assets"
BASE_CHECKPOINT = ASSETS / "cut3r_tiny_base.pth"
BASE_RECORD = ASSETS / "cut3r_tiny_base.json"
REPO = Path(__file__).resolve().parents[2]


def recipe_init_checkpoint(configs: Sequence[Path]) -> str | None:
    """``model.init_args.init_checkpoint`` as the last of ``configs`` that sets it (None: unset or null)."""
    value: str | None = None
    for config in configs:
        data = yaml.safe_load(Path(config).read_text(encoding="utf-8")) or {}
        init_args = (data.get("model") or {}).get("init_args") or {}
        if "init_checkpoint" in init_args:
            value = init_args["init_checkpoint"]
    return value


def resolve_checkpoint(path: str) -> Path:
    """A recipe's relative checkpoint path: as given when it exists from the working directory,
    else relative to the repository (so that ``gcut3r demo`` runs from any folder)."""
    given = Path(path)
    if given.is_absolute() or given.exists():
        return given
    return REPO / given


def extent(points: np.ndarray, low: float = 2.0, high: float = 98.0) -> list[float]:
    """Per-axis extent (x, y, z) of an (N, 3) cloud: the ``high`` - ``low`` percentile range, in
    the cloud's units (robust to a few stray points)."""
    return [float(x) for x in np.percentile(points, high, axis=0) - np.percentile(points, low, axis=0)]


def extent_ratios(pred: np.ndarray, gt: np.ndarray) -> list[float]:
    """Predicted / ground-truth extent per axis (1 = the same size)."""
    return [p / max(g, 1e-9) for p, g in zip(extent(pred), extent(gt), strict=True)]


def base_record(
    model: torch.nn.Module, batches: Iterable, shown: dict[str, np.ndarray] | None = None
) -> dict[str, Any]:
    """The held-out evaluation of a plain CUT3R: the demo's metrics with no priors.

    Args:
        model: CUT3R in eval mode.
        batches: The demo's test loader (batches of 4 views).
        shown: Filled with the point clouds ``pred`` and ``gt`` (N, 3) of sequence 0 (the scene
            of the demo's ``scene_preview.png``), when given.

    Returns:
        ``{"L2_per_view", "L2_mean", "L2_scale_free", "ATE_m", "sequences", "extent_pred_m",
        "extent_gt_m", "extent_ratio"}``.
    """
    from workflows.demo.evaluate import evaluate_combinations
    from workflows.demo.pipeline import scene_points

    clouds: dict[str, np.ndarray] = {}

    def keep(index: int, key: str, views: list, preds: list) -> None:
        if index == 0:
            clouds["pred"] = scene_points(views, preds, gt=False)[0]
            clouds["gt"] = scene_points(views, preds, gt=True)[0]

    (result,) = evaluate_combinations(model, batches, ["none"], on_prediction=keep, modalities={})
    if shown is not None:
        shown.update(clouds)
    return {
        "L2_per_view": result.l2,
        "L2_mean": result.mean_l2,
        "L2_scale_free": result.l2_scale_free,
        "ATE_m": result.ate,
        "sequences": result.sequences,
        "extent_pred_m": extent(clouds["pred"]),
        "extent_gt_m": extent(clouds["gt"]),
        "extent_ratio": extent_ratios(clouds["pred"], clouds["gt"]),
    }


def held_out_loader(shards: Path, seed: int = 0, size: tuple[int, int] = (64, 96), clips: int = 32) -> Iterable:
    """The demo's test loader (``recipes/demo.yaml``'s data settings) on its held-out scenes,
    rendered into ``shards`` when they are not there yet. ``size`` is (H, W) in pixels."""
    from datamodules.mix import DatasetSpec, MixDataModule
    from datamodules.synthetic.shards import write_synthetic_shards

    if not (shards / "index.json").is_file():
        write_synthetic_shards(
            shards, clips, split="test", progress=False, frames=8, height=size[0], width=size[1], seed=seed
        )
    from workflows.demo.pipeline import DEFAULT_RECIPE

    data = yaml.safe_load(DEFAULT_RECIPE.read_text(encoding="utf-8"))["data"]["init_args"]
    spec = DatasetSpec("synthetic_heldout", str(shards))
    dm = MixDataModule(
        [spec],
        test_datasets=[spec],
        num_views=data["num_views"],
        resolutions=[(size[1], size[0])],
        batch_size=data["batch_size"],
        num_workers=0,
        seed=seed,
    )
    dm.setup("test")
    return dm.test_dataloader()


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m workflows.demo.base [--write]``: evaluate the shipped base on the demo's held-out
    scenes, print the record and (``--write``) store it as ``cut3r_tiny_base.json``."""
    import argparse
    import json
    import tempfile

    from gcut3r.checkpoint import load_model

    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("--checkpoint", type=Path, default=BASE_CHECKPOINT)
    p.add_argument("--write", action="store_true", help=f"write the record to {BASE_RECORD.name}")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    model = load_model(args.checkpoint).eval()
    with tempfile.TemporaryDirectory() as tmp:
        record = base_record(model, held_out_loader(Path(tmp) / "test"))
    text = json.dumps(record, indent=1)
    print(text)
    if args.write:
        previous = json.loads(BASE_RECORD.read_text()) if BASE_RECORD.is_file() else {}
        record = {**previous, "evaluation": record}
        BASE_RECORD.write_text(json.dumps(record, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
