"""The ``demo`` measure of an ablation cell: the synthetic demo's evaluation on a trained checkpoint.

``python -m workflows.ablate.demo_measure --ckpt CELL/checkpoints/last.ckpt --out X.json -- RECIPE ARGS``
builds the module and datamodule of the recipe (``gcut3r fit``'s parser, nothing trained), loads the
checkpoint's weights (weights-only) and evaluates every combination of the module's
``val_prior_sets`` on the recipe's test datasets with exact priors
(:func:`workflows.demo.evaluate.evaluate_combinations`). It writes::

    {"combinations": {"none": {"L2/1": .., "L2": .., "L2_scale_free": .., "ATE": .., "rot_err_deg": ..}, ...},
     "sequences": 32, "global_step": 400}

``L2`` is the mean of ``L2/1..V`` (normalised point-map error, metric scale counts), ``ATE`` in
metres (Sim(3)-aligned), ``rot_err_deg`` in degrees (see :mod:`workflows.demo.evaluate`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def evaluate_checkpoint(ckpt: Path, recipe_args: Sequence[str]) -> dict[str, Any]:
    """The demo metrics of the weights in ``ckpt`` under the recipe of ``recipe_args``."""
    import lightning.pytorch as pl
    from lightning.pytorch import seed_everything

    from gcut3r.guidance.combinations import short_label
    from gcut3r.train.checkpoint_io import load_training_checkpoint
    from gcut3r.train.cli import GCUT3RCLI, RecipeParser
    from gcut3r.train.module import GCUT3RModule
    from workflows.demo.evaluate import evaluate_combinations

    cli = GCUT3RCLI(
        GCUT3RModule,
        pl.LightningDataModule,
        parser_class=RecipeParser,
        subclass_mode_model=True,
        subclass_mode_data=True,
        args=list(recipe_args),
        run=False,
        save_config_callback=None,
    )
    module = cli.model
    state = load_training_checkpoint(ckpt)
    module.load_state_dict(state["state_dict"])
    model = module.model.eval()  # a plain CUT3R (guidance null, e.g. a baseline cell) has the one row "none"
    seed = cli.config.get("seed_everything")
    seed_everything(int(seed) if isinstance(seed, int) else 0, verbose=False)
    results = evaluate_combinations(model, cli.datamodule.test_dataloader(), module.val_sets)
    combinations = {
        short_label(r.key): {
            **{f"L2/{i + 1}": v for i, v in enumerate(r.l2)},
            "L2": r.mean_l2,
            "L2_scale_free": r.l2_scale_free,
            "ATE": r.ate,
            "rot_err_deg": r.rot_err_deg,
        }
        for r in results
    }
    return {
        "combinations": combinations,
        "sequences": results[0].sequences,
        "global_step": int(state.get("global_step", -1)),
    }


def main(argv: Sequence[str] | None = None) -> int:
    from gcut3r.cli import user_errors_as_one_line
    from gcut3r.train.results import write_json_atomic

    parser = argparse.ArgumentParser(prog="python -m workflows.ablate.demo_measure", description=__doc__)
    parser.add_argument("--ckpt", required=True, help="Lightning checkpoint of the cell")
    parser.add_argument("--out", required=True, help="JSON file to write")
    parser.add_argument("recipe_args", nargs="*", help="the cell's recipe arguments, after --")
    args = parser.parse_args(argv)

    def run() -> int:
        write_json_atomic(Path(args.out), evaluate_checkpoint(Path(args.ckpt), args.recipe_args))
        return 0

    return user_errors_as_one_line("ablate demo measure", run)


if __name__ == "__main__":
    sys.exit(main())
