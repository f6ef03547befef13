"""``gcut3r view OUT_DIR``: an interactive 3-D view of what ``gcut3r reconstruct`` or ``gcut3r demo``
wrote (viser in the browser; ``pip install 'gcut3r[viewer]'``), or ``--export-html`` for a
standalone page that opens offline."""

from __future__ import annotations

import argparse
import time

from gcut3r.errors import InputError
from gcut3r.io.scene_folder import POINT_SOURCES


def add_view_options(p: argparse.ArgumentParser) -> None:
    """The settings options shared by ``gcut3r view`` (they set the controls' initial values)."""
    p.add_argument(
        "--points-from",
        default=None,
        choices=POINT_SOURCES,
        help="point source (default: the one the reconstruction exported)",
    )
    p.add_argument(
        "--conf-threshold",
        type=float,
        default=None,
        help="show pixels with confidence above this (confidence >= 1; default: the folder's export threshold)",
    )
    p.add_argument(
        "--conf-percentile", type=float, default=0.0, metavar="P", help="hide the P %% least confident points"
    )
    p.add_argument("--point-size", type=float, default=None, metavar="M", help="point size in metres (default: auto)")
    p.add_argument("--frames", default=None, metavar="A:B", help="show frames A..B (positions, inclusive)")
    p.add_argument("--max-points", type=int, default=1_000_000, help="cap of the shown cloud")
    p.add_argument("--no-cameras", action="store_true", help="do not draw the cameras")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "view",
        help="interactive 3-D view of a reconstruction (browser; needs gcut3r[viewer])",
        description=__doc__,
    )
    p.add_argument("out_dir", help="a folder written by gcut3r reconstruct or gcut3r demo")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to serve on (0.0.0.0: every interface; the page still needs the printed URL's token)",
    )
    p.add_argument("--port", type=int, default=8080, help="port (the next free one when taken)")
    p.add_argument("--scene", default=None, help="which scene of a multi-scene folder to show first / export")
    add_view_options(p)
    p.add_argument(
        "--export-html",
        default=None,
        metavar="FILE",
        help="write one scene as a standalone HTML page (opens offline, no server) and exit",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing --export-html file")
    p.set_defaults(func=run)


def parse_frames(text: str | None) -> tuple[int, int] | None:
    """``"A:B"`` -> (A, B); None -> None."""
    if text is None:
        return None
    try:
        a, b = (int(x) for x in text.split(":"))
    except ValueError:
        raise InputError(f"--frames {text!r}: give A:B, two frame positions (e.g. 0:99)") from None
    if a > b or a < 0:
        raise InputError(f"--frames {text!r}: need 0 <= A <= B")
    return a, b


def settings_from(args: argparse.Namespace, default_source: str, default_threshold: float = 1.5):
    from gcut3r.viewer.layers import ViewSettings

    return ViewSettings(
        points_from=args.points_from or default_source,
        conf_threshold=args.conf_threshold if args.conf_threshold is not None else default_threshold,
        conf_percentile=args.conf_percentile,
        point_size=args.point_size,
        frames=parse_frames(args.frames),
        frusta=not args.no_cameras,
        max_points=args.max_points,
    )


def wait_until_interrupted(server) -> None:
    """Serve until Ctrl-C, then stop the server."""
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()


def run(args: argparse.Namespace) -> int:
    from gcut3r.io.outputs import check_output_file
    from gcut3r.io.scene_folder import find_scenes
    from gcut3r.viewer.viser_backend import require_viser

    scenes = dict(find_scenes(args.out_dir))
    if args.scene is not None:
        if args.scene not in scenes:
            raise InputError(f"--scene {args.scene!r} is not in {args.out_dir}; it holds {list(scenes)}")
        scenes = {args.scene: scenes[args.scene], **scenes}
    first = next(iter(scenes.values()))
    settings = settings_from(args, first.meta.get("points_from", "cross"), first.meta.get("conf_threshold", 1.5))
    require_viser()
    if args.export_html is not None:
        from gcut3r.viewer.app import export_html

        # never among the files of the folder shown; its missing folder is created (as export and
        # reconstruct create theirs), checked to be creatable before the scene is built
        path = check_output_file(args.export_html, [args.out_dir], args.overwrite, option="--export-html")
        path.parent.mkdir(parents=True, exist_ok=True)
        size = export_html(first, path, settings)
        print(f"wrote {path} ({size / 1e6:.1f} MB): the {first.label} scene; open it in a browser (no server needed)")
        return 0
    from gcut3r.viewer.access import viewer_url
    from gcut3r.viewer.app import serve

    server, _ = serve(scenes, settings, args.host, args.port)
    print(f"viewing {args.out_dir} ({', '.join(scenes)}) at {viewer_url(server)}  (Ctrl-C to stop)", flush=True)
    wait_until_interrupted(server)
    return 0
