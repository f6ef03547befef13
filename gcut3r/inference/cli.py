"""``gcut3r reconstruct``: a folder of images or a video, plus optional priors, to a reconstruction."""

from __future__ import annotations

import argparse
from pathlib import Path

from gcut3r.errors import ConfigError, InputError

CHECKPOINT_HELP = (
    "the official CUT3R checkpoints (cut3r_512_dpt_4_64.pth, cut3r_224_linear_4.pth) are linked from the CUT3R "
    "project's README (https://github.com/CUT3R/CUT3R, 'Download Checkpoints'); G-CUT3R checkpoints come from "
    "`gcut3r fit` (+ `gcut3r export`). Any of them loads with gcut3r.load_model(path)."
)


#: Options of ``gcut3r reconstruct`` itself, which modality aliases may not take.
RESERVED_OPTIONS = frozenset(
    {"ckpt", "out", "prior", "size", "conf-threshold", "max-frames", "stride", "points-from", "depth-png-scale"}
    | {"max-points", "device", "amp", "no-progress", "help", "h"}
    | {"conf-percentile", "edge-depth-jump", "edge-normal-deg", "voxel-size", "masks"}
    | {"view", "view-host", "view-port", "view-points", "scene-format", "reset-every", "check-priors"}
    | {"state-update", "reset-overlap", "compile"}
)


def add_recurrence_options(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--state-update``, ``--reset-every`` and ``--reset-overlap``, shared by ``reconstruct``
    and ``eval``."""
    from gcut3r.backbone.model import STATE_UPDATES

    p.add_argument(
        "--state-update",
        default="cut3r",
        choices=STATE_UPDATES,
        help="recurrent state rule: cut3r (official) or ttt3r (training-free per-token rate; docs/reconstruct.md)",
    )
    p.add_argument(
        "--reset-every",
        type=int,
        default=None,
        metavar="N",
        help="fresh recurrent state every N frames, segments chained through a shared frame (long captures)",
    )
    p.add_argument(
        "--reset-overlap",
        type=int,
        default=1,
        metavar="K",
        help="with --reset-every: frames consecutive segments share (1: rigid through one frame; "
        "K >= 2: Sim(3) fit over K frames, scale from their depths)",
    )


def add_compile_option(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--compile``, shared by ``reconstruct`` and ``eval``."""
    p.add_argument(
        "--compile",
        action="store_true",
        help="torch.compile the repeated blocks (the first frames are slower while it compiles; "
        "outputs within 1e-4; docs/performance.md)",
    )


def add_parser(sub: argparse._SubParsersAction) -> None:
    from gcut3r.guidance.registry import get_modality_class, list_modalities, package_of

    names = list_modalities()
    formats = "\n".join(
        f"  {n}: {get_modality_class(n).file_help or '(cannot be read from files)'}"
        + "".join(f"\n      :{k}=...  {v}" for k, v in get_modality_class(n).file_options.items())
        for n in names
    )
    p = sub.add_parser(
        "reconstruct",
        help="reconstruct a folder of images or a video, with optional priors",
        description=__doc__ + "\n\nOutputs (in --out): points.ply, scene.glb, depth/<frame>.png|.npy, "
        "confidence/<frame>.npy, trajectory.txt (TUM), cameras.json, colmap/{cameras,images,points3D}.txt, "
        "preview.png, summary.json.\n\nPriors: --prior NAME=PATH[:key=value...] for any installed modality "
        "(in the input images' pixels; per-frame rows count frames before --stride):\n" + formats,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "input",
        help="folder of images (natural sort order), a video file, a camera (cam:0) or a stream URL (rtsp://...)",
    )
    p.add_argument(
        "--ckpt",
        default=None,
        help="CUT3R or G-CUT3R checkpoint (.pth, Lightning .ckpt, .safetensors, hf://ORG/REPO/FILE)",
    )
    p.add_argument("--out", required=True, help="output folder: new or empty, outside the capture")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write into a non-empty --out (its files of the same names are replaced)",
    )
    g = p.add_argument_group("priors (any registered modality; see the formats above)")
    g.add_argument(
        "--prior",
        action="append",
        default=[],
        metavar="NAME=PATH[:key=value...]",
        help=f"a prior file or folder, repeatable; NAME in {', '.join(names)}; NAME=:key=value without a file",
    )
    taken: dict[str, str] = {}
    for n in names:
        cls = get_modality_class(n)
        flags = ([(cls.cli_alias, None)] if cls.cli_alias else []) + list(cls.cli_option_aliases.items())
        for flag, option in flags:
            owner = taken.get(flag) or (None if flag not in RESERVED_OPTIONS else "gcut3r reconstruct")
            if owner is not None:
                raise ConfigError(
                    f"modality {n!r} (package {package_of(cls)!r}) declares the reconstruct option --{flag}, which "
                    f"{owner!r} uses already; rename its cli_alias / cli_option_aliases"
                )
            taken[flag] = n
            if option is None:
                g.add_argument(f"--{flag}", dest=f"alias:{n}", default=None, metavar="PATH", help=f"= --prior {n}=PATH")
            else:
                g.add_argument(
                    f"--{flag}",
                    dest=f"alias:{n}:{option}",
                    default=None,
                    metavar="VALUE",
                    help=f"= --prior {n}=...:{option}=VALUE ({cls.file_options.get(option, '')})",
                )
    r = p.add_argument_group("run")
    r.add_argument("--size", type=int, default=None, choices=[224, 512], help="resolution (default: the checkpoint's)")
    r.add_argument("--conf-threshold", type=float, default=1.5, help="point-cloud confidence threshold (conf >= 1)")
    r.add_argument("--max-frames", type=int, default=None, help="stop after this many frames (after --stride)")
    r.add_argument("--stride", type=int, default=1, help="use every n-th frame")
    r.add_argument(
        "--check-priors",
        type=int,
        default=4,
        metavar="N",
        help="check the priors' conventions (c2w/w2c, OpenGL axes, mm/m, K size) on the first N frames; 0 = off",
    )
    add_recurrence_options(r)
    add_compile_option(r)
    r.add_argument("--points-from", default="cross", choices=["cross", "depth"], help="point source (see docs)")
    r.add_argument("--depth-png-scale", type=float, default=1e-3, help="metres per unit of the output depth PNGs")
    r.add_argument("--max-points", type=int, default=2_000_000, help="cap of the exported point cloud (applied last)")
    c = p.add_argument_group("point-cloud filters (gcut3r/inference/filters.py)")
    c.add_argument(
        "--conf-percentile", type=float, default=None, metavar="P", help="drop the P %% least confident points"
    )
    c.add_argument(
        "--edge-depth-jump",
        type=float,
        default=None,
        metavar="R",
        help="drop depth-edge pixels: relative depth jump to a neighbour above R (e.g. 0.05)",
    )
    c.add_argument(
        "--edge-normal-deg",
        type=float,
        default=None,
        metavar="DEG",
        help="drop grazing pixels: surface normal more than DEG from the viewing ray (e.g. 80)",
    )
    c.add_argument("--voxel-size", type=float, default=None, metavar="M", help="at most one point per M-metre voxel")
    c.add_argument(
        "--masks",
        default=None,
        metavar="DIR",
        help="mask PNGs named like the frames (<name>.png, white = keep); RGBA inputs' alpha is a mask too",
    )
    r.add_argument(
        "--scene-format",
        default=None,
        metavar="F[,F]",
        help="also export OUT/scene/ for 3DGS / NeRF tools: colmap-bin, colmap-txt, nerfstudio (= gcut3r export-scene)",
    )
    r.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    r.add_argument("--amp", default="none", choices=["none", "bf16", "fp16"], help="autocast dtype")
    r.add_argument("--no-progress", action="store_true", help="no progress line")
    v = p.add_argument_group("live view (needs gcut3r[viewer])")
    v.add_argument(
        "--view",
        action="store_true",
        help="watch the cloud and the camera path grow in the browser; when done, the full viewer of the "
        "outputs stays up until Ctrl-C",
    )
    v.add_argument("--view-host", default="127.0.0.1", help="interface of the live view")
    v.add_argument("--view-port", type=int, default=8080, help="port of the live view (the next free one when taken)")
    v.add_argument(
        "--view-points",
        type=int,
        default=30_000,
        metavar="N",
        help="points drawn per frame while streaming (the server keeps them: ~15 bytes each)",
    )
    p.set_defaults(func=run)


def prior_specs(args: argparse.Namespace) -> list:
    """The ``--prior`` specs and the modality aliases (``--poses FILE``, ``--depth-scale X``) as
    :class:`~gcut3r.inference.prior_files.PriorSpec` objects, one per modality."""
    from gcut3r.inference.prior_files import PriorSpec, merge_specs

    specs = [PriorSpec.parse(text) for text in args.prior]
    for dest, value in sorted(vars(args).items()):
        if not dest.startswith("alias:") or value is None:
            continue
        _, name, *option = dest.split(":")
        if option:
            specs.append(PriorSpec(name, None, {option[0]: str(value)}))
        else:
            specs.append(PriorSpec(name, Path(value)))
    return merge_specs(specs)


def run(args: argparse.Namespace) -> int:
    from gcut3r.checkpoint import checkpoint_available, load_model
    from gcut3r.inference.prior_files import read_prior_files
    from gcut3r.inference.reconstruct import ReconstructOptions, Reconstructor, check_model_priors
    from gcut3r.io.frames import FrameSource
    from gcut3r.io.outputs import check_output_dir

    options = ReconstructOptions(  # option values first: before anything is read (ConfigError)
        size=args.size,
        conf_threshold=args.conf_threshold,
        points_from=args.points_from,
        max_points=args.max_points,
        conf_percentile=args.conf_percentile,
        edge_depth_jump=args.edge_depth_jump,
        edge_normal_deg=args.edge_normal_deg,
        voxel_size=args.voxel_size,
        masks=args.masks,
        depth_png_scale=args.depth_png_scale,
        device=args.device,
        amp=args.amp,
        reset_every=args.reset_every,
        reset_overlap=args.reset_overlap,
        check_priors=args.check_priors,
        progress=not args.no_progress,
        overwrite=args.overwrite,
    )
    if not args.ckpt:
        raise InputError(f"--ckpt is required: {CHECKPOINT_HELP}")
    if not checkpoint_available(args.ckpt):
        raise InputError(f"checkpoint {args.ckpt} does not exist; {CHECKPOINT_HELP}")
    specs = prior_specs(args)
    if args.scene_format is not None:
        from gcut3r.inference.export_scene import parse_formats

        parse_formats(args.scene_format)  # a typo fails before anything runs
        from gcut3r.io.frames import is_live

        if is_live(args.input):
            raise InputError(
                f"--scene-format needs the frames on disk, and {args.input} is live; record it to a video first"
            )
    check_output_dir(args.out, [args.input, *(s.path for s in specs if s.path is not None)], args.overwrite)
    source = FrameSource(args.input, stride=args.stride, max_frames=args.max_frames)
    priors = read_prior_files(specs, source.table())  # refused here, before the model loads
    if args.view:
        from gcut3r.viewer.viser_backend import require_viser

        require_viser()
        if args.view_points < 1:
            raise InputError(f"--view-points must be >= 1, got {args.view_points}")
    model = load_model(args.ckpt).set_state_update(args.state_update)
    if args.compile:
        model.compile_blocks()
    check_model_priors(model, list(priors))
    if not args.view:
        summary = Reconstructor(model, args.out, options).run(source, priors)
        _report(summary, args)
        return 0
    from gcut3r.io.scene_folder import find_scenes
    from gcut3r.viewer.access import viewer_url
    from gcut3r.viewer.app import serve, start_server
    from gcut3r.viewer.cli import wait_until_interrupted
    from gcut3r.viewer.layers import ViewSettings
    from gcut3r.viewer.live import LiveView
    from gcut3r.viewer.viser_backend import ViserBackend

    server = start_server(args.view_host, args.view_port)
    try:
        live = LiveView(ViserBackend(server), points_per_frame=args.view_points)
        print(f"live view at {viewer_url(server)}", flush=True)
        summary = Reconstructor(model, args.out, options).run(source, priors, observer=live)
        _report(summary, args)
        per_frame = 1e3 * summary.seconds / summary.frames
        view_ms = 1e3 * sum(live.seconds) / len(live.seconds)
        live.clear()
        # the finished folder, shown as this run exported it
        settings = ViewSettings(points_from=args.points_from, conf_threshold=args.conf_threshold)
        serve(find_scenes(args.out), settings, server=server)
        print(
            f"live view: {view_ms:.1f} ms per frame of {per_frame:.1f} ms; now viewing {args.out} at "
            f"{viewer_url(server)}  (Ctrl-C to stop)",
            flush=True,
        )
    except BaseException:
        server.stop()
        raise
    wait_until_interrupted(server)  # stops the server
    return 0


def _report(summary, args: argparse.Namespace) -> None:
    """The closing lines of a reconstruction (and the scene export it asked for)."""
    if args.scene_format is not None:
        from gcut3r.inference.export_scene import export_scene, parse_formats

        formats = parse_formats(args.scene_format)
        export_scene(args.out, Path(args.out) / "scene", formats, args.input, overwrite=True)
        print(f"scene for 3DGS / NeRF tools ({', '.join(formats)}): {args.out}/scene/")
    used = ", ".join(f"{k} {v}/{summary.frames}" for k, v in summary.priors.items()) or "none"
    print(
        f"reconstructed {summary.frames} frames in {summary.seconds:.1f} s ({summary.frames_per_second:.2f} frames/s); "
        f"priors: {used}; {summary.points_exported:,} points -> {args.out}/points.ply, scene.glb; "
        f"frame: {summary.world_frame}; preview: {args.out}/preview.png"
    )
    if summary.depth_png_overflow_pixels:
        print(
            f"note: {summary.depth_png_overflow_pixels} depth pixels exceeded the 16-bit PNG range and were written "
            "as 0 (the .npy files are exact; raise --depth-png-scale)"
        )
