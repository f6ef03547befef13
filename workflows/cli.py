"""The ``gcut3r`` console script: the library's verbs (:mod:`gcut3r.cli`) plus the application's.

``gcut3r demo``     the prior ablation in miniature: synthetic shards -> fit -> table (CPU, no download)
``gcut3r ablate``   a grid of training runs (axes of recipe overlays x seeds) -> table with 95 % intervals
``gcut3r plan``     whether a recipe's training step fits a GPU (measured on the CPU) and what to change
``gcut3r shards convert | synthetic | info``   build and inspect shard directories (``datamodules/FORMAT.md``)

and, from the library (:mod:`gcut3r.cli`):

``gcut3r smoke``    one forward pass of a preset with random weights (batched = recurrent = streaming)
``gcut3r inspect``  show what a checkpoint contains (safely, without building anything from code)
``gcut3r info``     parameters and GFLOPs per frame by part, and the modalities' contract
``gcut3r fit | validate | test --config recipes/X.yaml``   training (LightningCLI; ``--help`` lists every key)
``gcut3r reconstruct INPUT --ckpt X --out DIR [--prior NAME=PATH ...]``   images / video (+ priors) -> 3D
``gcut3r eval {mv_recon,video_depth,relpose} --data ROOT --ckpt X --priors none,K,...``   benchmark tables
``gcut3r export``   Lightning checkpoint -> weights-only inference checkpoint

A user error (bad input, file or configuration) is printed as one line (exit status 2); anything
else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from gcut3r.cli import main as library_main
from gcut3r.cli import user_errors_as_one_line


def _demo(args: argparse.Namespace) -> int:
    from gcut3r.recipes import resolve_recipe
    from workflows.demo.pipeline import DEFAULT_RECIPE, DemoOptions, run_demo

    h, w = (int(x) for x in args.size.lower().split("x"))
    options = DemoOptions(
        out=Path(args.out),
        configs=[Path(resolve_recipe(c)) for c in args.config] if args.config else [DEFAULT_RECIPE],
        train_clips=args.train_clips,
        test_clips=args.test_clips,
        height=h,
        width=w,
        seed=args.seed,
        max_steps=args.max_steps,
        threads=args.threads,
        progress=not args.no_progress,
        modalities=[m.strip() for m in args.modalities.split(",") if m.strip()] if args.modalities else None,
        fit_args=list(args.fit_args),
    )
    run_demo(options)
    return 0


def add_app_verbs(sub: argparse._SubParsersAction) -> None:
    """``demo``, ``ablate``, ``plan`` and ``shards``."""
    demo = sub.add_parser(
        "demo",
        help="synthetic shards -> fine-tune G-CUT3R from the shipped tiny CUT3R -> table of the prior combinations (CPU, ~3 min)",
    )
    demo.add_argument("--out", default="runs/demo", help="output directory (default: %(default)s)")
    demo.add_argument(
        "--config", action="append", help="recipe file, repeatable (default: recipes/demo.yaml); later ones override"
    )
    demo.add_argument(
        "--modalities",
        default=None,
        help="comma-separated modalities to train and tabulate instead of the recipe's (any installed, e.g. gravity,depth)",
    )
    demo.add_argument("--train-clips", type=int, default=256, help="training clips rendered (default: %(default)s)")
    demo.add_argument("--test-clips", type=int, default=32, help="held-out clips evaluated (default: %(default)s)")
    demo.add_argument("--size", default="64x96", help="HxW of the rendered scenes (default: %(default)s)")
    demo.add_argument("--seed", type=int, default=0, help="seed of scenes, training, sampling (default: %(default)s)")
    demo.add_argument("--max-steps", type=int, default=None, help="override the recipe's trainer.max_steps")
    demo.add_argument("--threads", type=int, default=1, help="torch threads for training (default: %(default)s)")
    demo.add_argument("--no-progress", action="store_true", help="no progress bars")
    demo.add_argument(
        "fit_args", nargs="*", help="extra `gcut3r fit` arguments after --, e.g. -- --trainer.max_steps=50"
    )
    demo.set_defaults(func=_demo)
    from workflows.ablate.cli import add_parser as add_ablate

    add_ablate(sub)
    from workflows.plan.cli import add_parser as add_plan

    add_plan(sub)
    sub.add_parser("shards", help="convert datasets / render synthetic scenes into shards: gcut3r shards --help")


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "shards":
        from datamodules.cli import main as shards_main

        return user_errors_as_one_line("shards", lambda: shards_main(args[1:]))
    return library_main(argv, app_verbs=add_app_verbs, description=__doc__)


if __name__ == "__main__":
    sys.exit(main())
