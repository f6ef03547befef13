"""What ``gcut3r reconstruct --view`` costs per frame: the same stream with and without the live
view, one process, alternating runs.

Frames are rendered to a temporary folder at the preset's resolution; the model (random weights)
streams them through :class:`Reconstructor` as the CLI does. Per preset, the runs alternate
plain / live ``--repeats`` times; reported are the median seconds per frame of each, the time
spent inside the live view's observer, and the ratio. Optionally a headless Chromium stays
connected to the viewer during the live runs (``--browser``), so that the websocket traffic to a
client is part of the cost::

    python benchmarks/bench_live_view.py                                   # tiny and 224
    python benchmarks/bench_live_view.py --presets cut3r_512_dpt --frames 6 --browser
"""

from __future__ import annotations

import argparse
import platform
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

SIZES = {"cut3r_tiny_dpt": (96, 128), "cut3r_224_linear": (224, 224), "cut3r_512_dpt": (384, 512)}
BROWSER_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _render(root: Path, frames: int, h: int, w: int) -> None:
    import cv2

    from datamodules.synthetic.scenes import SceneConfig, render_clip

    (root / "images").mkdir(parents=True)
    clip = render_clip(0, SceneConfig(height=h, width=w, num_views=frames))
    for i, img in enumerate(clip.images):
        cv2.imwrite(str(root / "images" / f"{i:05d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["cut3r_tiny_dpt", "cut3r_224_linear"])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--browser", action="store_true", help="keep a headless Chromium connected to the live view")
    args = ap.parse_args()

    import torch

    import gcut3r
    from gcut3r.inference import ReconstructOptions, Reconstructor
    from gcut3r.io import FrameSource
    from gcut3r.viewer.access import viewer_url
    from gcut3r.viewer.app import free_port, start_server
    from gcut3r.viewer.live import LiveView
    from gcut3r.viewer.viser_backend import ViserBackend

    torch.set_num_threads(args.threads)
    print(f"# {platform.processor() or platform.machine()}, torch {torch.__version__}, {args.threads} threads")
    print("| preset | frames | plain s/frame | live s/frame | in the observer ms/frame | live / plain |")
    print("|---|---|---|---|---|---|")
    for preset in args.presets:
        h, w = SIZES[preset]
        torch.manual_seed(0)
        model = gcut3r.create_model(preset)
        size = 224 if max(h, w) <= 224 else 512
        with tempfile.TemporaryDirectory() as tmp:
            root = Path(tmp)
            _render(root / "cap", args.frames, h, w)
            port = free_port()
            server = start_server("127.0.0.1", port)
            browser = None
            if args.browser:
                exe = shutil.which("chromium") or shutil.which("chromium-browser")
                if exe is None:
                    raise SystemExit("--browser needs chromium (tests/viewer/ensure-chromium.sh)")
                browser = subprocess.Popen(
                    [exe, *BROWSER_FLAGS, f"--user-data-dir={root / 'profile'}", viewer_url(server)],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
                time.sleep(5)
            plain, live_s, inside = [], [], []
            try:
                for r in range(args.repeats):
                    for mode in ("plain", "live"):
                        live = LiveView(ViserBackend(server)) if mode == "live" else None
                        opts = ReconstructOptions(size=size, progress=False, conf_threshold=1.0)
                        rec = Reconstructor(model, root / f"{mode}{r}", opts)
                        summary = rec.run(FrameSource(root / "cap" / "images"), {}, observer=live)
                        per_frame = summary.seconds / summary.frames
                        (plain if mode == "plain" else live_s).append(per_frame)
                        if live is not None:
                            inside.append(1e3 * statistics.mean(live.seconds))
                            live.clear()
            finally:
                if browser is not None:
                    browser.kill()
                server.stop()
        p, q = statistics.median(plain), statistics.median(live_s)
        print(f"| {preset} | {args.frames} | {p:.3f} | {q:.3f} | {statistics.median(inside):.1f} | {q / p:.3f} |")


if __name__ == "__main__":
    main()
