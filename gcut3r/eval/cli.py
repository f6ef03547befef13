"""``gcut3r eval {mv_recon,video_depth,relpose}``: the paper's evaluation suites, one row per prior
combination (markdown / CSV / JSON tables and matplotlib plots in ``--out``).

``--protocol paper|official`` pins benchmarks, sequences, frames, resize, resolution and (video
depth) alignments to reproduce the paper's or CUT3R's published tables; explicit flags override
single settings. Protocols, reference numbers and known mismatches: docs/evaluation.md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gcut3r.errors import ConfigError, InputError, MissingFileError


def add_parser(sub: argparse._SubParsersAction) -> None:
    from gcut3r.eval.benchmarks import READERS

    p = sub.add_parser(
        "eval",
        help="evaluate on the paper's benchmarks (mv_recon | video_depth | relpose)",
        description=__doc__ + "\n\nBenchmark layouts: gcut3r/eval/benchmarks/README.md. --data is the folder "
        f"holding them under their official names ({', '.join(f'{k}: {v[1]}/' for k, v in READERS.items())}).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("suite", choices=["mv_recon", "video_depth", "relpose"])
    p.add_argument(
        "--protocol",
        default=None,
        help="preset to reproduce a published table: paper (G-CUT3R) | official (CUT3R's scripts); "
        "default: the suite's defaults (docs/evaluation.md lists each preset)",
    )
    p.add_argument("--data", required=True, help="root of the benchmark folders (e.g. CUT3R's data/)")
    p.add_argument("--ckpt", default=None, help="CUT3R or G-CUT3R checkpoint")
    p.add_argument("--out", default=None, help="output folder (default: eval_results/<suite>)")
    p.add_argument("--overwrite", action="store_true", help="replace this suite's tables and plots in --out")
    p.add_argument(
        "--priors",
        default="none",
        help="comma-separated prior combinations of the checkpoint's modalities, by table letters or '+'-joined "
        "names (e.g. none,K,P,D,KPD or none,intrinsics+depth), or 'all'; default: none",
    )
    p.add_argument(
        "--datasets", default=None, help=f"comma-separated subset of the suite's benchmarks ({', '.join(READERS)})"
    )
    p.add_argument(
        "--sequences", default=None, help="comma-separated sequence names (default: the protocol's; 'all' = every one)"
    )
    p.add_argument(
        "--size",
        type=int,
        default=None,
        choices=[224, 512],
        help="resolution (default: the protocol's, else the checkpoint's)",
    )
    p.add_argument(
        "--max-frames", type=int, default=None, help="keep the first N frames of each sequence (paper video depth: 10)"
    )
    p.add_argument(
        "--stride", type=int, default=None, help="keep every k-th frame of each sequence (before --max-frames)"
    )
    p.add_argument(
        "--alignments",
        default=None,
        help="video_depth: comma-separated alignments to report (metric,scale,scale&shift; default: the protocol's)",
    )
    p.add_argument(
        "--prior-noise",
        action="append",
        default=[],
        metavar="NAME=v1,v2,...",
        help="robustness sweep (repeatable): MODALITY.LEVEL=v1,v2,... with the levels each modality defines "
        "(gcut3r info lists them), e.g. pose.rot_deg=0,1,2,5; a level name of one modality alone "
        "(rot_deg=...) or a modality name for its first level (depth=0,0.05,0.1) also work",
    )
    p.add_argument(
        "--save-scenes",
        type=int,
        default=0,
        metavar="N",
        help="also write the first N sequences of each benchmark as reconstruction folders (scenes/, one per "
        "prior combination, plus the ground truth) for gcut3r view",
    )
    from gcut3r.inference.cli import add_compile_option, add_recurrence_options

    add_recurrence_options(p)
    add_compile_option(p)
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    p.add_argument("--amp", default="none", choices=["none", "bf16", "fp16"], help="autocast (official: none)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import torch

    from gcut3r.checkpoint import checkpoint_available, load_model
    from gcut3r.eval.noise import check_sweep_syntax, parse_sweeps
    from gcut3r.eval.predictors import ModelPredictor
    from gcut3r.eval.protocols import get_protocol, parse_alignments, resolve
    from gcut3r.eval.report import write_reports
    from gcut3r.eval.runner import EvalPlan, evaluate
    from gcut3r.eval.suites import SUITES
    from gcut3r.guidance.combinations import all_combinations, combination_key, parse_combination, short_label
    from gcut3r.inference.cli import CHECKPOINT_HELP
    from gcut3r.inference.reconstruct import model_modalities, model_size
    from gcut3r.inference.segments import check_segments

    # the protocol and the flags over it first, so that a bad value fails before anything slow
    sequences = args.sequences.split(",") if args.sequences else None
    resolved = resolve(
        get_protocol(args.suite, args.protocol),
        datasets=args.datasets.split(",") if args.datasets else None,
        sequences="all" if sequences == ["all"] else sequences,
        max_frames=args.max_frames,
        stride=args.stride,
        size=args.size,
        alignments=parse_alignments(args.alignments) if args.alignments is not None else None,
    )
    if not args.ckpt:
        raise ConfigError(f"--ckpt is required: {CHECKPOINT_HELP}")
    if not checkpoint_available(args.ckpt):
        raise MissingFileError(f"checkpoint {args.ckpt} does not exist; {CHECKPOINT_HELP}")
    if not Path(args.data).is_dir():
        raise InputError(f"--data {args.data} is not a folder")
    check_sweep_syntax(args.prior_noise)  # before the checkpoint loads; names need its modalities
    check_segments(args.reset_every, args.reset_overlap)
    if args.save_scenes < 0:
        raise ConfigError(f"--save-scenes must be >= 0, got {args.save_scenes}")
    out = Path(args.out or f"eval_results/{args.suite}")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file; give a folder")
    existing = [out / f"{args.suite}.{ext}" for ext in ("md", "csv", "json") if (out / f"{args.suite}.{ext}").exists()]
    if existing and not args.overwrite:
        raise InputError(
            f"{existing[0]} exists; pass --overwrite to replace the {args.suite} results or choose another --out"
        )
    if args.save_scenes and (out / "scenes" / "index.json").is_file() and not args.overwrite:
        raise InputError(
            f"{out}/scenes/ holds the scenes of an earlier run; pass --overwrite to replace them or choose another --out"
        )
    device = "cuda" if args.device == "auto" and torch.cuda.is_available() else args.device
    device = "cpu" if device == "auto" else device
    model = load_model(args.ckpt, map_location=device).set_state_update(args.state_update)
    if args.compile:
        model.compile_blocks()
    modalities = model_modalities(model)
    names = list(modalities)
    sweeps = parse_sweeps(args.prior_noise, modalities)
    combos = (
        all_combinations(names) if args.priors == "all" else [c.strip() for c in args.priors.split(",") if c.strip()]
    )
    for c in combos:
        if c != "none" and not names:
            raise ConfigError(
                f"--priors {c}: the checkpoint is a plain CUT3R without guidance; only 'none' can be evaluated"
            )
        parse_combination(c, names)
    resolved = resolved.with_model_size(model_size(model))
    suite = (
        SUITES[args.suite](alignments=resolved.alignments, device=device)
        if resolved.alignments
        else SUITES[args.suite]()
    )
    suite.resize = resolved.resize
    plan = EvalPlan(combos=combos, sweeps=sweeps, size=resolved.size, seed=args.seed, datasets=resolved.datasets)
    saver = None
    if args.save_scenes:
        from gcut3r.eval.scenes import SceneSaver
        from gcut3r.io.scene_folder import clear_scenes

        clear_scenes(out)  # the earlier run's (--overwrite given): not mixed with this run's
        saver = SceneSaver(out, args.save_scenes, modalities)
    records, notes = evaluate(
        suite,
        ModelPredictor(
            model,
            None if args.amp == "none" else args.amp,
            reset_every=args.reset_every,
            reset_overlap=args.reset_overlap,
        ),
        args.data,
        plan,
        modalities=modalities,
        device=device,
        on_outputs=saver,
    )
    if not records:
        raise InputError("nothing was evaluated: " + "; ".join(notes[:5]))
    meta = {
        "checkpoint": str(args.ckpt),
        "priors": [short_label(combination_key(parse_combination(c, names))) for c in combos],
        "prior_noise": args.prior_noise,
        "max_frames": args.max_frames,
        "reset_every": args.reset_every,
        "reset_overlap": args.reset_overlap,
        "state_update": args.state_update,
        "compile": args.compile,
        **resolved.meta(),
    }
    write_reports(suite, records, out, notes, meta)
    print((out / f"{suite.name}.md").read_text())
    for n in notes:
        print(f"note: {n}", file=sys.stderr)
    print(f"tables and plots in {out}/ ({suite.name}.md|csv|json, *.png)")
    if saver is not None and saver.labels:
        print(f"{len(saver.labels)} scenes in {out}/scenes/: gcut3r view {out}")
    return 0
