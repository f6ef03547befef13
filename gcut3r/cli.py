"""The library's command-line verbs. The ``gcut3r`` console script (:mod:`workflows.cli`) adds
the application verbs ``demo`` and ``shards`` on top of these.

``gcut3r smoke``    one forward pass of a preset with random weights (batched = recurrent = streaming)
``gcut3r inspect``  show what a checkpoint contains (safely, without building anything from code)
``gcut3r info``     parameters and GFLOPs per frame, by part, for a preset and a set of priors
``gcut3r fit | validate | test --config recipes/X.yaml``   training (LightningCLI; ``--help`` lists every key)
``gcut3r reconstruct INPUT --ckpt X --out DIR``   images / video (+ priors) -> point cloud, depth, cameras
``gcut3r view OUT_DIR``   interactive 3-D view of a reconstruction in the browser (or a standalone HTML page)
``gcut3r eval {mv_recon,video_depth,relpose} --data ROOT --ckpt X --priors none,K,P,D,...``   benchmark tables
``gcut3r export``   Lightning checkpoint -> weights-only inference checkpoint for ``gcut3r.load_model``

Errors: a :class:`gcut3r.errors.UserError` (bad input, file or configuration) is printed as one
line and the verb exits with status 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import torch

from gcut3r.errors import UserError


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
    config = config_from_checkpoint(ckpt, args.path)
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
    from gcut3r.guidance import GCUT3R, GuidanceConfig, list_modalities
    from gcut3r.guidance.placement import default_taps

    priors = list_modalities() if args.priors == "all" else [p.strip() for p in args.priors.split(",") if p.strip()]
    h, w = (int(x) for x in args.size.lower().split("x"))
    if args.ckpt:
        from gcut3r.checkpoint import check_size, config_from_checkpoint, guidance_from_checkpoint, safe_load

        ckpt = safe_load(args.ckpt)
        config = config_from_checkpoint(ckpt, args.ckpt)
        check_size(config, {}, strict=False, source=args.ckpt)  # the meta build below has a bounded cost
        guidance = guidance_from_checkpoint(ckpt, args.ckpt)
        name = args.ckpt
        if args.priors == "all":
            priors = list(guidance.modalities) if guidance is not None else []
    else:
        config = get_preset(args.preset)
        guidance = None
        name = args.preset
    if guidance is None and (priors or not args.ckpt):
        taps = _taps(args.taps) if args.taps else default_taps(config.dec_depth, args.fusion)
        guidance = GuidanceConfig(modalities=tuple(priors) or tuple(list_modalities()), fusion=args.fusion, taps=taps)
    with torch.device("meta"):
        plain = CUT3R(config)
        guided = GCUT3R(config, guidance) if guidance is not None else plain
    base_params, base_flops = parameter_counts(plain), frame_flops(plain, h, w)
    params, flops = parameter_counts(guided), frame_flops(guided, h, w, priors)
    fusion = f" (fusion {guidance.fusion}, taps {list(guidance.taps)})" if guidance is not None else ""
    print(f"{name} at {h}x{w}, priors: {', '.join(priors) or 'none'}{fusion}")
    print(f"  {'part':<22} {'params (M)':>11} {'GFLOPs/frame':>13}")
    for part in params:
        gf = flops.get(part)
        shown = f"{gf / 1e9:13.1f}" if gf is not None else f"{'-':>13}"
        print(f"  {part:<22} {params[part] / 1e6:11.2f} {shown}")
    tp, tb = sum(params.values()), sum(base_params.values())
    tf, tbf = sum(flops.values()), sum(base_flops.values())
    print(f"  {'total':<22} {tp / 1e6:11.2f} {tf / 1e9:13.1f}")
    print(f"  vs CUT3R: +{100 * (tp - tb) / tb:.1f} % parameters, +{100 * (tf - tbf) / tbf:.1f} % FLOPs per frame")
    if guidance is not None:
        _print_modalities(guided.guidance.modalities)
    return 0


def _taps(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(t) for t in text.split(","))
    except ValueError:
        raise UserError(f"--taps {text!r}: give decoder positions as integers, comma-separated (e.g. 0,1,2)") from None


def _print_modalities(modalities) -> None:
    """The contract of each modality: letter, package, noise levels, first-view rule, files."""
    from gcut3r.guidance.registry import package_of

    print("  modalities (letter, package; --prior-noise levels; files for gcut3r reconstruct --prior):")
    for name, m in modalities.items():
        cls = type(m)
        first = ", needs the first view" if cls.needs_first_view else ""
        print(f"    {name} [{cls.table_label()}] from {package_of(cls)}{first}")
        noise = "; ".join(f"{name}.{k}: {v}" for k, v in cls.noise.items()) or "none"
        print(f"      noise: {noise}")
        print(f"      files: {cls.file_help or 'not readable from files'}")


def _export(args: argparse.Namespace) -> int:
    from gcut3r.checkpoint import load_model, save_model
    from gcut3r.io.outputs import check_output_dir, check_output_file

    if (args.out is None) == (args.hub_dir is None):
        raise UserError("gcut3r export: give an output file (.pth or .safetensors) or --hub-dir DIR, one of the two")
    # before anything is read
    if args.hub_dir is not None:
        from gcut3r.hub import check_license

        check_license(args.license, option="--license")
    if args.out is not None:
        check_output_file(args.out, [args.ckpt], args.overwrite, option="out")
    else:
        check_output_dir(args.hub_dir, [args.ckpt], args.overwrite, option="--hub-dir")
    model = load_model(args.ckpt)
    dtype = getattr(torch, args.dtype)
    n = sum(p.numel() for p in model.parameters())
    if args.hub_dir is not None:
        from gcut3r.hub import write_hub_dir

        files = write_hub_dir(model, Path(args.hub_dir), str(args.ckpt), args.license, dtype=dtype)
        print(
            f"wrote {', '.join(str(f) for f in files)}: {type(model).__name__}, {n:,} parameters; "
            f"publish with: huggingface-cli upload ORG/REPO {args.hub_dir}"
        )
        return 0
    save_model(model, args.out, extra={"exported_from": str(args.ckpt)}, dtype=dtype)
    print(f"wrote {args.out}: {type(model).__name__}, {n:,} parameters (load with gcut3r.load_model)")
    return 0


def build_parser(
    app_verbs: Callable[[argparse._SubParsersAction], None] | None = None, description: str | None = None
) -> argparse.ArgumentParser:
    """The parser of the library verbs, plus those ``app_verbs`` adds (the console script's
    ``demo`` and ``shards``)."""
    parser = argparse.ArgumentParser(
        prog="gcut3r", description=description or __doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    sub = parser.add_subparsers(dest="verb", required=True)
    if app_verbs is not None:
        app_verbs(sub)

    smoke = sub.add_parser("smoke", help="one forward pass of a preset with random weights (seconds)")
    smoke.add_argument("--preset", default="cut3r_tiny_dpt", help="model preset (default: %(default)s)")
    smoke.add_argument("--views", type=int, default=4, help="views in the sequence (default: %(default)s)")
    smoke.add_argument("--height", type=int, default=64, help="image height, multiple of 16 (default: %(default)s)")
    smoke.add_argument("--width", type=int, default=96, help="image width, multiple of 16 (default: %(default)s)")
    smoke.add_argument("--threads", type=int, default=2, help="CPU threads (default: %(default)s)")
    smoke.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    smoke.set_defaults(func=_smoke)

    info = sub.add_parser("info", help="parameters and GFLOPs per frame by part, and the modalities' contract")
    info.add_argument("--preset", default="cut3r_512_dpt", help="backbone preset (default: %(default)s)")
    info.add_argument("--ckpt", default=None, help="read the architecture from this checkpoint instead")
    info.add_argument(
        "--priors",
        default="all",
        help="present priors, comma-separated ('' = none; default 'all': every installed modality, or the "
        "checkpoint's)",
    )
    info.add_argument("--size", default="384x512", help="HxW in pixels (default: %(default)s)")
    info.add_argument("--fusion", default="zeroconv", choices=["zeroconv", "conv", "pow3r"], help="fusion variant")
    info.add_argument(
        "--taps",
        default=None,
        help="decoder tap positions, comma-separated (default: 0,1,2,3,4 as far as the decoder reaches)",
    )
    info.set_defaults(func=_info)

    export = sub.add_parser("export", help="write a weights-only inference checkpoint from a training checkpoint")
    export.add_argument("ckpt", help="Lightning checkpoint written by `gcut3r fit` (or any loadable checkpoint)")
    export.add_argument(
        "out",
        nargs="?",
        default=None,
        help="output .pth or .safetensors (by suffix; a new file, never the input)",
    )
    export.add_argument(
        "--hub-dir",
        default=None,
        metavar="DIR",
        help="instead: a folder for the Hugging Face Hub (model.safetensors, config.json, README.md model card)",
    )
    export.add_argument(
        "--license",
        default="cc-by-nc-sa-4.0",
        help="licence in the model card of --hub-dir (default %(default)s: weights fine-tuned from the official "
        "CUT3R checkpoints inherit theirs)",
    )
    export.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    export.add_argument(
        "--dtype",
        choices=["float32", "float16", "bfloat16"],
        default="float32",
        help="storage dtype of the floating-point weights (float16: half the file; loading casts back to "
        "float32; default: %(default)s)",
    )
    export.set_defaults(func=_export)

    from gcut3r.inference.cli import add_parser as add_reconstruct

    add_reconstruct(sub)
    from gcut3r.inference.export_scene import add_parser as add_export_scene

    add_export_scene(sub)
    from gcut3r.viewer.cli import add_parser as add_view

    add_view(sub)
    from gcut3r.eval.cli import add_parser as add_eval

    add_eval(sub)

    sub.add_parser("fit", help="train (LightningCLI): gcut3r fit --config recipes/demo.yaml")
    sub.add_parser("validate", help="validate (LightningCLI)")
    sub.add_parser("test", help="test (LightningCLI)")

    inspect = sub.add_parser("inspect", help="print the architecture stored in a checkpoint")
    inspect.add_argument("path", help="official CUT3R or gcut3r .pth file")
    inspect.set_defaults(func=_inspect)
    return parser


LIGHTNING_VERBS = ("fit", "validate", "test")


def user_error_in(err: BaseException) -> UserError | None:
    """The :class:`UserError` an exception is, or wraps: raised ``from`` it, or raised while
    handling it with its message repeated (how jsonargparse reports an error raised while
    building a recipe's classes). A bug raised while handling a user error is not one."""
    seen: set[int] = set()
    cur: BaseException | None = err
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, UserError):
            return cur
        seen.add(id(cur))
        nxt = cur.__cause__
        if nxt is None and cur.__context__ is not None and str(cur.__context__) and str(cur.__context__) in str(cur):
            nxt = cur.__context__
        cur = nxt
    return None


def user_errors_as_one_line(verb: str, run: Callable[[], int]) -> int:
    """Run a verb: a :class:`UserError` (also one wrapped by another exception) is printed as
    ``gcut3r <verb>: error: <message>`` (exit status 2); every other exception propagates with its
    traceback."""
    try:
        return int(run())
    except Exception as err:
        user = user_error_in(err)
        if user is None:
            raise
        print(f"gcut3r {verb}: error: {one_line(user)}", file=sys.stderr)
        return 2


def one_line(err: BaseException) -> str:
    """The message of a user error; for one re-raised by a DataLoader worker (whose message is
    "Caught X in DataLoader worker ..." plus the worker's traceback), the original message."""
    text = str(err)
    if text.startswith("Caught ") and "Original Traceback" in text:
        last = text.strip().splitlines()[-1]
        text = last.split(": ", 1)[1] if ": " in last else last
    return text


def main(
    argv: Sequence[str] | None = None,
    app_verbs: Callable[[argparse._SubParsersAction], None] | None = None,
    description: str | None = None,
) -> int:
    """Run a library verb (``app_verbs`` adds the application's; see :mod:`workflows.cli`)."""
    from_shell = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in LIGHTNING_VERBS:
        from gcut3r.recipes import resolve_config_args
        from gcut3r.train.cli import run

        resolved = resolve_config_args(argv)  # --config demo: the shipped recipe, from any folder
        if from_shell and resolved != argv:
            sys.argv[1:] = resolved  # LightningCLI (and a DDP launcher re-running this command) read sys.argv
        argv = resolved

        def lightning() -> int:
            run(None if from_shell else argv)  # LightningCLI reads sys.argv itself when run from the shell
            return 0

        return user_errors_as_one_line(argv[0], lightning)
    verb = argv[0] if argv and not argv[0].startswith("-") else "gcut3r"
    parser = build_parser  # building it discovers the plugins: a clash between two is a user error

    def run() -> int:
        args = parser(app_verbs, description).parse_args(argv)
        return int(args.func(args))

    return user_errors_as_one_line(verb, run)


if __name__ == "__main__":
    sys.exit(main())
