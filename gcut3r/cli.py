"""The ``gcut3r`` command line: one console script with verbs.

``gcut3r demo``     the prior ablation in miniature: synthetic shards -> fit -> table (CPU, no download)
``gcut3r smoke``    one forward pass of a preset with random weights (batched = recurrent = streaming)
``gcut3r inspect``  show what a checkpoint contains (safely, without building anything from code)
``gcut3r info``     parameters and GFLOPs per frame, by part, for a preset and a set of priors
``gcut3r fit | validate | test --config recipes/X.yaml``   training (LightningCLI; ``--help`` lists every key)
``gcut3r reconstruct INPUT --ckpt X --out DIR``   images / video (+ priors) -> point cloud, depth, cameras
``gcut3r eval {mv_recon,video_depth,relpose} --data ROOT --ckpt X --priors none,K,P,D,...``   benchmark tables
``gcut3r export``   Lightning checkpoint -> weights-only inference checkpoint for ``gcut3r.load_model``
``gcut3r shards convert | synthetic | info``   build shard directories (``datamodules/FORMAT.md``)
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Sequence

import torch


def _demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gcut3r.demo.pipeline import DEFAULT_RECIPE, DemoOptions, run_demo

    h, w = (int(x) for x in args.size.lower().split("x"))
    options = DemoOptions(
        out=Path(args.out),
        configs=[Path(c) for c in args.config] if args.config else [DEFAULT_RECIPE],
        train_clips=args.train_clips,
        test_clips=args.test_clips,
        height=h,
        width=w,
        seed=args.seed,
        max_steps=args.max_steps,
        threads=args.threads,
        progress=not args.no_progress,
        fit_args=list(args.fit_args),
    )
    run_demo(options)
    return 0


def _smoke(args: argparse.Namespace) -> int:
    from gcut3r.backbone.factory import create_model
    from gcut3r.synthetic_views import synthetic_views

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    model = create_model(args.preset).eval()
    n_params = sum(p.numel() for p in model.parameters())
    print(f"gcut3r smoke: preset {args.preset} ({n_params:,} parameters, random weights), {args.views} views")
    views = synthetic_views(args.views, height=args.height, width=args.width, seed=args.seed)
    with torch.inference_mode():
        t0 = time.perf_counter()
        batched, states = model.forward_sequence(views, mode="batched", return_state=True)
        t1 = time.perf_counter()
        recurrent = model.forward_sequence(views, mode="recurrent")
        t2 = time.perf_counter()
        state = None
        streamed = []
        for view in views:
            out, state = model.step(view, state)
            streamed.append(out)
    print(f"  batched   : {1000 * (t1 - t0) / len(views):7.1f} ms/view")
    print(f"  recurrent : {1000 * (t2 - t1) / len(views):7.1f} ms/view")
    print(
        f"  {'view':>4} {'depth mean':>11} {'conf mean':>10} {'pose t (first-view frame)':>30} {'|batched-recurrent|':>20}"
    )
    worst = 0.0
    for i, (b, r, s) in enumerate(zip(batched, recurrent, streamed, strict=True)):
        diff = max(float((b[k] - r[k]).abs().max()) for k in b)
        worst = max(worst, diff, max(float((r[k] - s[k]).abs().max()) for k in r))
        t = ", ".join(f"{x:+.3f}" for x in b["camera_pose"][0, :3].tolist())
        depth = float(b["pts3d_in_self_view"][..., 2].mean())
        print(f"  {i:>4} {depth:>11.4f} {float(b['conf_self'].mean()):>10.3f} {t:>30} {diff:>20.2e}")
    shapes = {k: tuple(v.shape) for k, v in batched[0].items()}
    print(f"  outputs per view: {shapes}")
    print(f"  state: {tuple(states[-1].state_feat.shape)} tokens, pose memory {tuple(states[-1].mem.shape)}")
    print(f"  streaming (model.step) equals recurrent mode: max |diff| {worst:.1e}")
    print("smoke run finished: the model ran end to end (random weights: numbers show the pipeline, not quality)")
    return 0


def _inspect(args: argparse.Namespace) -> int:
    from gcut3r.checkpoint import config_from_checkpoint, safe_load

    ckpt = safe_load(args.path)
    config = config_from_checkpoint(ckpt)
    sd = ckpt.get("model", {})
    n = sum(v.numel() for k, v in sd.items() if hasattr(v, "numel") and ".layer_rn." not in k)
    print(f"{args.path}: {len(sd)} state-dict entries, {n:,} parameters")
    print(f"  top-level entries: {sorted(ckpt)}")
    for key, value in config.to_dict().items():
        print(f"  {key:>20} = {value}")
    return 0


def _info(args: argparse.Namespace) -> int:
    from gcut3r.backbone.config import get_preset
    from gcut3r.backbone.model import CUT3R
    from gcut3r.flops import frame_flops, parameter_counts
    from gcut3r.guidance import GCUT3R, GuidanceConfig

    priors = [p for p in args.priors.split(",") if p] if args.priors else []
    h, w = (int(x) for x in args.size.lower().split("x"))
    if args.ckpt:
        from gcut3r.checkpoint import config_from_checkpoint, safe_load

        ckpt = safe_load(args.ckpt)
        config = config_from_checkpoint(ckpt)
        stored = ckpt.get("guidance")
        guidance = GuidanceConfig.from_dict(dict(stored)) if stored else None
        name = args.ckpt
    else:
        config = get_preset(args.preset)
        guidance = None
        name = args.preset
    if guidance is None:
        taps = tuple(int(t) for t in args.taps.split(",")) if args.taps else (0, 1, 2, 3, 4)
        guidance = GuidanceConfig(
            modalities=tuple(priors) or ("intrinsics", "pose", "depth"), fusion=args.fusion, taps=taps
        )
    with torch.device("meta"):
        plain = CUT3R(config)
        guided = GCUT3R(config, guidance)
    base_params, base_flops = parameter_counts(plain), frame_flops(plain, h, w)
    params, flops = parameter_counts(guided), frame_flops(guided, h, w, priors)
    print(
        f"{name} at {h}x{w}, priors: {', '.join(priors) or 'none'} (fusion {guidance.fusion}, taps {list(guidance.taps)})"
    )
    print(f"  {'part':<22} {'params (M)':>11} {'GFLOPs/frame':>13}")
    for part in params:
        gf = flops.get(part)
        shown = f"{gf / 1e9:13.1f}" if gf is not None else f"{'-':>13}"
        print(f"  {part:<22} {params[part] / 1e6:11.2f} {shown}")
    tp, tb = sum(params.values()), sum(base_params.values())
    tf, tbf = sum(flops.values()), sum(base_flops.values())
    print(f"  {'total':<22} {tp / 1e6:11.2f} {tf / 1e9:13.1f}")
    print(f"  vs CUT3R: +{100 * (tp - tb) / tb:.1f} % parameters, +{100 * (tf - tbf) / tbf:.1f} % FLOPs per frame")
    return 0


def _export(args: argparse.Namespace) -> int:
    from gcut3r.checkpoint import load_model, save_model

    model = load_model(args.ckpt)
    save_model(model, args.out, extra={"exported_from": str(args.ckpt)})
    n = sum(p.numel() for p in model.parameters())
    print(f"wrote {args.out}: {type(model).__name__}, {n:,} parameters (load with gcut3r.load_model)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gcut3r", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = parser.add_subparsers(dest="verb", required=True)

    demo = sub.add_parser(
        "demo", help="synthetic shards -> fit the tiny G-CUT3R -> table of the 8 prior combinations (CPU, ~5 min)"
    )
    demo.add_argument("--out", default="runs/demo", help="output directory (default: %(default)s)")
    demo.add_argument(
        "--config", action="append", help="recipe file, repeatable (default: recipes/demo.yaml); later ones override"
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

    smoke = sub.add_parser("smoke", help="one forward pass of a preset with random weights (seconds)")
    smoke.add_argument("--preset", default="cut3r_tiny_dpt", help="model preset (default: %(default)s)")
    smoke.add_argument("--views", type=int, default=4, help="views in the sequence (default: %(default)s)")
    smoke.add_argument("--height", type=int, default=64, help="image height, multiple of 16 (default: %(default)s)")
    smoke.add_argument("--width", type=int, default=96, help="image width, multiple of 16 (default: %(default)s)")
    smoke.add_argument("--threads", type=int, default=2, help="CPU threads (default: %(default)s)")
    smoke.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    smoke.set_defaults(func=_smoke)

    info = sub.add_parser("info", help="parameters and GFLOPs per frame by part (no weights needed)")
    info.add_argument("--preset", default="cut3r_512_dpt", help="backbone preset (default: %(default)s)")
    info.add_argument("--ckpt", default=None, help="read the architecture from this checkpoint instead")
    info.add_argument("--priors", default="intrinsics,pose,depth", help="present priors, comma-separated ('' = none)")
    info.add_argument("--size", default="384x512", help="HxW in pixels (default: %(default)s)")
    info.add_argument("--fusion", default="zeroconv", choices=["zeroconv", "conv", "pow3r"], help="fusion variant")
    info.add_argument("--taps", default=None, help="decoder tap positions, comma-separated (default 0,1,2,3,4)")
    info.set_defaults(func=_info)

    export = sub.add_parser("export", help="write a weights-only inference checkpoint from a training checkpoint")
    export.add_argument("ckpt", help="Lightning checkpoint written by `gcut3r fit` (or any loadable checkpoint)")
    export.add_argument("out", help="output .pth")
    export.set_defaults(func=_export)

    from gcut3r.inference.cli import add_parser as add_reconstruct

    add_reconstruct(sub)
    from gcut3r.eval.cli import add_parser as add_eval

    add_eval(sub)

    sub.add_parser("shards", help="convert datasets / render synthetic scenes into shards: gcut3r shards --help")
    sub.add_parser("fit", help="train (LightningCLI): gcut3r fit --config recipes/demo.yaml")
    sub.add_parser("validate", help="validate (LightningCLI)")
    sub.add_parser("test", help="test (LightningCLI)")

    inspect = sub.add_parser("inspect", help="print the architecture stored in a checkpoint")
    inspect.add_argument("path", help="official CUT3R or gcut3r .pth file")
    inspect.set_defaults(func=_inspect)
    return parser


LIGHTNING_VERBS = ("fit", "validate", "test")


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "shards":  # data tools live in the datamodules package (app layer)
        try:
            return int(importlib.import_module("datamodules.cli").main(argv[1:]))
        except (ValueError, FileNotFoundError, RuntimeError) as err:
            print(f"gcut3r shards: error: {err}", file=sys.stderr)
            return 2
    if argv and argv[0] in LIGHTNING_VERBS:
        from gcut3r.train.cli import run

        run(argv)
        return 0
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, FileNotFoundError, RuntimeError) as err:
        print(f"gcut3r {args.verb}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
