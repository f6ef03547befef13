"""``gcut3r plan --config RECIPE [--device h100-80gb|BYTES] [--views V --batch B --size HxW ...]``:
whether one training step of a recipe fits a GPU, and what to change if it does not."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from gcut3r.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    from workflows.plan.planner import DEVICES_MIB

    p = sub.add_parser(
        "plan",
        help="whether a recipe's training step fits a GPU (memory measured on this CPU) and the knobs that get it under",
        description=__doc__,
    )
    p.add_argument("--config", action="append", required=True, help="recipe file, repeatable (later ones override)")
    p.add_argument(
        "--device",
        default="a100-80gb",
        help=f"the card: {', '.join(DEVICES_MIB)}, or its memory in bytes (default: %(default)s)",
    )
    p.add_argument("--preset", default=None, help="architecture when the recipe's init_checkpoint is not here")
    p.add_argument("--views", type=int, default=None, help="views per sample (default: the recipe's num_views)")
    p.add_argument("--batch", type=int, default=None, help="samples per GPU (default: the recipe's batch_size)")
    p.add_argument("--size", default=None, help="HxW (default: the recipe's largest resolution)")
    p.add_argument(
        "--precision", default=None, choices=["32-true", "bf16-mixed", "16-mixed"], help="default: the recipe's"
    )
    p.add_argument(
        "--checkpointing",
        default=None,
        choices=["on", "off"],
        help="gradient checkpointing (default: the recipe's gradient_checkpointing)",
    )
    p.add_argument("--world-size", type=int, default=None, help="DDP ranks (default: devices x num_nodes)")
    p.add_argument("--quick", action="store_true", help="do not measure the gradient-checkpointing alternative")
    p.add_argument("--threads", type=int, default=None, help="torch threads for the measured steps")
    p.add_argument("--json", type=Path, default=None, help="write the plan as JSON here (a new file, never a recipe)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    p.set_defaults(func=run)


def _parse_size(text: str) -> tuple[int, int]:
    """``--size HxW`` as (H, W) integers (the range is checked with the recipe's patch size)."""
    try:
        h, w = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size {text!r}: write it as HxW, e.g. 384x512") from None
    return h, w


def _init_checkpoint(recipe: dict) -> list[Path]:
    """The recipe's local ``init_checkpoint``, if any (an input too)."""
    ckpt = ((recipe.get("model") or {}).get("init_args") or {}).get("init_checkpoint")
    return [Path(ckpt)] if isinstance(ckpt, str) and "://" not in ckpt else []


def _gib(n: float) -> str:
    """Bytes as GiB (MiB below 1 GiB)."""
    return f"{n / 2**30:.2f} GiB" if n >= 2**30 else f"{n / 2**20:.1f} MiB"


def run(args: argparse.Namespace) -> int:
    import torch

    from gcut3r.io.outputs import check_output_file
    from workflows.plan.planner import (
        device_bytes,
        fit_activations,
        make_plan,
        read_recipe,
        resolve_setup,
        static_bytes,
    )

    capacity = device_bytes(args.device)
    size = _parse_size(args.size) if args.size else None
    inputs: list[Path] = []
    recipe = read_recipe(args.config, inputs)
    if args.json is not None:  # before anything is measured
        check_output_file(args.json, [*inputs, *_init_checkpoint(recipe)], args.overwrite, option="--json")
    setup = resolve_setup(
        recipe,
        preset=args.preset,
        views=args.views,
        batch=args.batch,
        size=size,
        precision=args.precision,
        checkpointing=None if args.checkpointing is None else args.checkpointing == "on",
        world_size=args.world_size,
    )
    if args.threads:
        torch.set_num_threads(args.threads)
    from workflows.plan.planner import build_module

    say = lambda msg: print(f"plan: {msg}", file=sys.stderr, flush=True)  # noqa: E731
    say(
        f"{setup.preset}, {setup.size[0]}x{setup.size[1]}, {setup.precision}, checkpointing "
        f"{'on' if setup.checkpointing else 'off'}: measuring one step on the CPU (random weights)"
    )
    module = build_module(setup)
    static = static_bytes(module.model, setup.world_size)
    fit = fit_activations(module, setup, say)
    alt = None
    if not setup.checkpointing and not args.quick:
        say("and with gradient checkpointing")
        alt_setup = dataclasses.replace(setup, checkpointing=True)
        alt = fit_activations(build_module(alt_setup), alt_setup, say)
    plan = make_plan(setup, capacity, static, fit, alt)
    s = plan.setup
    print(
        f"{s.preset}  {s.batch} x {s.views} views at {s.size[0]}x{s.size[1]}, {s.precision}, "
        f"checkpointing {'on' if s.checkpointing else 'off'}, {s.world_size} rank(s), on {args.device}"
    )
    print("| per GPU | memory |")
    print("|---|---|")
    for k, v in plan.static.items():
        print(f"| {k.replace('_', ' ')} | {_gib(v)} |")
    print(f"| activations (measured, B x V = {s.batch} x {s.views}) | {_gib(plan.activations)} |")
    print(f"| **step total** | **{_gib(plan.total)}** |")
    print(f"| budget (card {_gib(plan.capacity)} − 1 GiB reserve − 10 % fragmentation) | {_gib(plan.usable)} |")
    print()
    print(
        ("FITS" if plan.fits else "DOES NOT FIT")
        + f": {_gib(plan.total)} of {_gib(plan.usable)}; at batch {s.batch} up to {plan.max_views_at_batch} views, "
        f"at {s.views} views up to batch {plan.max_batch_at_views}"
    )
    for knob in plan.knobs:
        print(f"  - {knob}")
    if args.json is not None:
        from gcut3r.train.results import write_json_atomic

        write_json_atomic(args.json, plan.to_dict())
    return 0
