"""The ``gcut3r ablate`` command line (``docs/ablations.md``)."""

from __future__ import annotations

import argparse
from pathlib import Path

DESCRIPTION = """\
A grid of training runs -> a table with confidence intervals.

Every combination of axis values x seed is one cell: `gcut3r fit --config BASE... --config OVERLAYS...`
in OUT/cells/<axis=value,...>/seed<S>, then a measure (default `gcut3r validate` on its last
checkpoint). Finished cells are skipped on a re-run, killed ones resume from checkpoints/last.ckpt.
OUT/ablation.md holds mean ± 95 % interval over seeds and paired differences against the reference.

examples:
  gcut3r ablate --spec recipes/ablate/demo_fusion.yaml
  gcut3r ablate --config recipes/demo.yaml \\
      --axis fusion=zeroconv:base,conv:recipes/ablations/demo_fusion_conv.yaml --seeds 0,1,2 \\
      --measure demo --jobs 2 -- --trainer.max_steps=200
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``ablate``."""
    p = sub.add_parser(
        "ablate",
        help="a grid of training runs (axes of recipe overlays x seeds) -> table with 95 %% intervals",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--spec", default=None, help="YAML spec file (keys: docs/ablations.md); flags below override it")
    p.add_argument(
        "--config", action="append", default=None, help="base recipe file, repeatable (replaces the spec's base)"
    )
    p.add_argument(
        "--axis",
        action="append",
        default=[],
        metavar="NAME=V:a.yaml[+b.yaml],W:base",
        help="an axis, repeatable: its values and their overlay files ('base': no overlay); replaces a spec axis "
        "of the same name",
    )
    p.add_argument("--seeds", default=None, help="comma-separated seeds (default: the spec's, else 0)")
    p.add_argument(
        "--reference", default=None, metavar="AXIS=VALUE,...", help="the cell compared against (default: first values)"
    )
    p.add_argument(
        "--measure", default=None, help="validate | test | demo | eval:<suite> (default: the spec's, else validate)"
    )
    p.add_argument(
        "--measure-arg",
        action="append",
        default=[],
        metavar="--KEY=VALUE",
        help="extra argument of the measure's command lines, repeatable (write --measure-arg=--key=value)",
    )
    p.add_argument("--name", default=None, help="ablation name (default: the spec's stem, else the axis names)")
    p.add_argument("--out", default=None, help="output folder (default: runs/ablate/<name>)")
    p.add_argument("--jobs", type=int, default=1, help="cells at the same time (default: %(default)s)")
    p.add_argument("--dry-run", action="store_true", help="print the cells' command lines; run nothing")
    p.add_argument("--overwrite", action="store_true", help="reuse an output folder made by another ablation")
    p.add_argument(
        "--reuse",
        action="append",
        default=[],
        metavar="OUT_DIR",
        help="another ablation's output folder: its finished cells with the same recipes, arguments, seed and "
        "measure are copied in instead of trained again (repeatable)",
    )
    p.add_argument(
        "--launcher", default="local", choices=["local", "submitit"], help="where cells run (default: %(default)s)"
    )
    p.add_argument("--slurm-partition", default=None, help="submitit: SLURM partition")
    p.add_argument("--slurm-gpus-per-node", type=int, default=None, help="submitit: GPUs per cell")
    p.add_argument("--slurm-time", default=None, help="submitit: time limit per cell (minutes or H:MM:SS)")
    p.add_argument("--slurm-cpus-per-task", type=int, default=None, help="submitit: CPU cores per cell")
    p.add_argument("fit_args", nargs="*", help="extra `gcut3r fit` arguments of every cell, after --")
    p.set_defaults(func=main)


def build_options(args: argparse.Namespace):
    """The :class:`~workflows.ablate.runner.AblateOptions` of the parsed arguments."""
    from gcut3r.errors import ConfigError
    from gcut3r.recipes import resolve_recipe
    from workflows.ablate.launch import SlurmOptions, parse_time
    from workflows.ablate.runner import AblateOptions
    from workflows.ablate.spec import AblationSpec, load_spec, parse_axis, parse_reference, parse_seeds

    if args.spec:
        spec = load_spec(Path(args.spec))
    else:
        if not args.config or not args.axis:
            raise ConfigError(
                "give --spec FILE, or --config BASE.yaml and at least one --axis NAME=V:overlay.yaml,W:base"
            )
        spec = AblationSpec(name="", base=[], axes=[])
    if args.config:
        spec.base = [Path(resolve_recipe(c)) for c in args.config]
    for text in args.axis:
        axis = parse_axis(text)
        spec.axes = [a for a in spec.axes if a.name != axis.name] + [axis]
    if args.seeds is not None:
        spec.seeds = parse_seeds(args.seeds)
    if args.reference is not None:
        spec.reference = parse_reference(args.reference)
    if args.measure is not None:
        spec.measure = args.measure
    spec.fit_args = [*spec.fit_args, *args.fit_args]
    spec.measure_args = [*spec.measure_args, *args.measure_arg]
    spec.name = args.name or spec.name or "_".join(a.name for a in spec.axes)
    out = Path(args.out) if args.out else Path("runs/ablate") / spec.name
    slurm = SlurmOptions(
        partition=args.slurm_partition,
        gpus_per_node=args.slurm_gpus_per_node,
        time_min=parse_time(args.slurm_time) if args.slurm_time is not None else None,
        cpus_per_task=args.slurm_cpus_per_task,
        folder=out / "submitit",
    )
    return AblateOptions(
        spec=spec,
        out=out,
        jobs=args.jobs,
        dry_run=args.dry_run,
        overwrite=args.overwrite,
        launcher=args.launcher,
        slurm=slurm,
        reuse=[Path(r) for r in args.reuse],
    )


def main(args: argparse.Namespace) -> int:
    from workflows.ablate.runner import run_ablation

    return run_ablation(build_options(args))
