"""Peak memory of streaming reconstruction (``gcut3r reconstruct``'s :class:`Reconstructor`) at
16, 64 and 256 frames: flat is the goal.

Each (preset, frames) point runs in a fresh subprocess: frames are rendered to a temporary folder,
the model (random weights) streams them with ``model.step`` and every output is written as the CLI
does. Reported: the RSS after the first frame, the largest RSS over all frames while streaming
(growth = the difference: flat means ~0, independent of the frame count), and the process peak
(``ru_maxrss``, which also covers writing the point cloud, GLB and preview at the end); on CUDA
also ``torch.cuda.max_memory_allocated``::

    python benchmarks/bench_memory.py                                  # tiny and 224, 16/64/256 frames
    python benchmarks/bench_memory.py --presets cut3r_224_linear --frames 16 64 --amp bf16
    python benchmarks/bench_memory.py --presets cut3r_tiny_dpt --frames 2000 --trace   # where growth comes from

``--malloc-trim`` returns the C heap's free pages to the system (glibc ``malloc_trim``) before each
RSS reading, which separates memory still in use from freed memory the allocator kept.
``--trace`` starts :mod:`tracemalloc` after the first frame and prints the ten source lines
whose Python allocations grew most by the last frame (tracing slows the run; memory that
Python does not allocate, e.g. torch's CPU tensors, is seen in RSS only).
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

SIZES = {"cut3r_tiny_dpt": (96, 128), "cut3r_224_linear": (224, 224), "cut3r_512_dpt": (384, 512)}


def _current_rss_mb() -> float:
    """Resident set size now (Linux /proc), MB."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def _child(preset: str, frames: int, amp: str, threads: int, trace: bool = False, trim: bool = False) -> dict:
    import cv2
    import torch

    import gcut3r
    from datamodules.synthetic.scenes import SceneConfig, render_clip
    from gcut3r.inference import ReconstructOptions, Reconstructor
    from gcut3r.io import FrameSource

    torch.set_num_threads(threads)
    h, w = SIZES[preset]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "images").mkdir()
        done = 0
        seed = 0
        while done < frames:  # clips of 32 frames until there are enough
            clip = render_clip(seed, SceneConfig(height=h, width=w, num_views=min(32, frames - done)))
            for img in clip.images:
                cv2.imwrite(str(root / "images" / f"{done:05d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
                done += 1
            seed += 1
        torch.manual_seed(0)
        model = gcut3r.create_model(preset)
        device = "cuda" if torch.cuda.is_available() else "cpu"
        size = 224 if preset != "cut3r_512_dpt" else 512
        rec = Reconstructor(model, root / "out", ReconstructOptions(size=size, progress=False, device=device, amp=amp))
        first: list[float] = []
        during: list[float] = []
        snapshots: list[tracemalloc.Snapshot] = []

        from gcut3r.inference.heap import release_free_heap

        def probe(i: int) -> None:
            if trim:
                release_free_heap()
            rss = _current_rss_mb()
            if i == 0:
                first.append(rss)
                if trace:
                    tracemalloc.start(8)
                    snapshots.append(tracemalloc.take_snapshot())
            elif trace and i == frames - 1:
                snapshots.append(tracemalloc.take_snapshot())
            during.append(rss)

        t0 = time.perf_counter()
        summary = rec.run(FrameSource(root / "images"), {}, on_frame=probe)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        cuda = torch.cuda.max_memory_allocated() / 2**20 if torch.cuda.is_available() else None
        growth_sites = []
        if len(snapshots) == 2:
            for stat in snapshots[1].compare_to(snapshots[0], "traceback")[:10]:
                frame = stat.traceback[-1]
                growth_sites.append(
                    dict(kb=stat.size_diff / 1024, count=stat.count_diff, site=f"{frame.filename}:{frame.lineno}")
                )
        return dict(
            preset=preset,
            frames=frames,
            peak_rss_mb=peak,
            rss_after_first_frame_mb=first[0],
            max_rss_while_streaming_mb=max(during),
            rss_last_frame_mb=during[-1],
            rss_at_fraction_mb=[during[min(len(during) - 1, int(f * len(during)))] for f in (0.1, 0.25, 0.5, 0.75)],
            python_growth_sites=growth_sites,
            growth_mb=max(during) - first[0],
            cuda_peak_mb=cuda,
            frames_per_second=summary.frames_per_second,
            seconds=time.perf_counter() - t0,
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--presets", nargs="+", default=["cut3r_tiny_dpt", "cut3r_224_linear"])
    p.add_argument("--frames", nargs="+", type=int, default=[16, 64, 256])
    p.add_argument("--amp", default="none", choices=["none", "bf16", "fp16"])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--trace", action="store_true", help="tracemalloc: the sites whose allocations grew")
    p.add_argument("--malloc-trim", action="store_true", help="glibc malloc_trim before each RSS reading")
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/bench_memory.json"))
    p.add_argument("--child", nargs=2, metavar=("PRESET", "FRAMES"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        print(
            json.dumps(_child(args.child[0], int(args.child[1]), args.amp, args.threads, args.trace, args.malloc_trim))
        )
        return
    rows = []
    for preset in args.presets:
        for n in args.frames:
            cmd = (
                [
                    sys.executable,
                    __file__,
                    "--child",
                    preset,
                    str(n),
                    "--amp",
                    args.amp,
                    "--threads",
                    str(args.threads),
                ]
                + (["--trace"] if args.trace else [])
                + (["--malloc-trim"] if args.malloc_trim else [])
            )
            res = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if res.returncode:
                print(res.stderr[-2000:], file=sys.stderr)
                raise SystemExit(f"{preset} at {n} frames failed")
            row = json.loads(res.stdout.strip().splitlines()[-1])
            rows.append(row)
            print(
                f"{preset:<18} {n:>4} frames: RSS after frame 1 {row['rss_after_first_frame_mb']:6.0f} MB, "
                f"max while streaming {row['max_rss_while_streaming_mb']:6.0f} MB, "
                f"process peak {row['peak_rss_mb']:6.0f} MB, {row['frames_per_second']:.2f} frames/s",
                flush=True,
            )
            for site in row["python_growth_sites"]:
                print(f"    {site['kb']:9.1f} kB {site['count']:+8d} blocks  {site['site']}")
    print(f"\namp {args.amp}, {args.threads} threads")
    print(
        "| preset | frames | RSS after frame 1 (MB) | max RSS streaming (MB) | growth (MB) | process peak (MB) | frames/s |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['preset']} | {r['frames']} | {r['rss_after_first_frame_mb']:.0f} | {r['max_rss_while_streaming_mb']:.0f} "
            f"| {r['growth_mb']:.0f} | {r['peak_rss_mb']:.0f} | {r['frames_per_second']:.2f} |"
        )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {"machine": platform.machine(), "argv": vars(args) | {"json": str(args.json)}}
    args.json.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
