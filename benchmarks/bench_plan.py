"""``gcut3r plan``'s activation memory against the memory real CPU training steps take.

For each preset (G-CUT3R with the paper's three priors, all present; encoder frozen; fp32) and
view count, in a fresh process each:

* predicted: the planner's linear extension from its two measured B = 1 steps (2 and 4 views);
* tracked: the live tensor bytes of that very step (``LiveTensorMemory``, what the planner
  measures), run directly;
* resident: the process's resident memory during a plain step (sampled every millisecond by a
  thread), peak minus the baseline before the step (weights, gradients allocated beforehand, the
  batch), measured on the second step after ``malloc_trim``, with glibc mapping every allocation
  above 64 kB on its own (``mallopt``: no heap fragmentation in the reading) (the first step's one-off
  allocations — thread pools, kernel caches — are not the step's, and a trimmed heap holds no
  freed memory).

::

    python benchmarks/bench_plan.py                                    # tiny at 224, 224 linear
    python benchmarks/bench_plan.py --presets cut3r_224_linear --views 2 4 6 --threads 2
"""

from __future__ import annotations

import argparse
import ctypes
import json
import resource
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PAPER = {"modalities": ["intrinsics", "pose", "depth"], "encoder_depth": 4, "taps": [0, 1, 2, 3, 4]}
TINY = {"modalities": ["intrinsics", "pose", "depth"], "num_heads": 2, "encoder_depth": 3, "taps": [0, 1, 2, 3]}


def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize()


def _setup(preset: str, views: int, size: tuple[int, int]):
    from workflows.plan.planner import Setup

    guidance = TINY if preset == "cut3r_tiny_dpt" else PAPER
    return Setup(preset, guidance, "encoder", False, views, 1, size, "32-true", 1)


M_MMAP_THRESHOLD = -3  # glibc mallopt parameter


def _child(preset: str, views: int, size: tuple[int, int], threads: int) -> dict:
    # every allocation above 64 kB mapped on its own and unmapped when freed (glibc's threshold is
    # otherwise raised dynamically and large tensors then fragment the heap): resident memory then
    # follows the live allocations, which is what is compared
    ctypes.CDLL("libc.so.6").mallopt(M_MMAP_THRESHOLD, 64 * 1024)
    import torch

    from workflows.plan.planner import build_module, fit_activations, measure_step, synthetic_batch

    torch.set_num_threads(threads)
    setup = _setup(preset, views, size)
    module = build_module(setup)
    if views == 0:  # the planner's fit
        fit = fit_activations(module, setup)
        return {"per_sample": fit.per_sample, "per_view": fit.per_view}
    batch = synthetic_batch(module, 1, views, size)
    for p in module.model.parameters():
        if p.requires_grad:
            p.grad = torch.zeros_like(p)
    from gcut3r.inference.heap import release_free_heap

    def step() -> float:
        t0 = time.perf_counter()
        preds = module.model.forward_sequence(batch, mode=module.mode)
        loss, _ = module.criterion(batch, preds)
        loss.backward()
        return time.perf_counter() - t0

    step()  # warm-up: the first step's one-off allocations (thread pools, kernel caches) are not the step's
    release_free_heap()
    base = _rss()
    peak = [base]
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            peak[0] = max(peak[0], _rss())
            time.sleep(0.001)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    seconds = step()
    done.set()
    thread.join()
    release_free_heap()
    tracked = measure_step(module, batch, "32-true")
    return {"resident": peak[0] - base, "tracked": tracked, "step_seconds": seconds}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--presets", nargs="+", default=["cut3r_tiny_dpt", "cut3r_224_linear"])
    p.add_argument("--views", nargs="+", type=int, default=[2, 4, 6])
    p.add_argument("--size", default="224x224", help="HxW")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/bench_plan.json"))
    p.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = p.parse_args()
    size = tuple(int(x) for x in args.size.split("x"))
    if args.child:
        print(json.dumps(_child(args.child[0], int(args.child[1]), size, args.threads)))
        return

    def run(preset: str, views: int) -> dict:
        cmd = [sys.executable, __file__, "--child", preset, str(views), "--size", args.size]
        cmd += ["--threads", str(args.threads)]
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if res.returncode:
            print(res.stderr[-3000:], file=sys.stderr)
            raise SystemExit(f"{preset} at {views} views failed")
        return json.loads(res.stdout.strip().splitlines()[-1])

    rows = []
    for preset in args.presets:
        fit = run(preset, 0)
        for v in args.views:
            got = run(preset, v)
            predicted = fit["per_sample"] + fit["per_view"] * v
            rows.append({"preset": preset, "views": v, "predicted": predicted, **got})
            print(
                f"{preset} {v} views: predicted {predicted / 2**20:.0f} MiB, tracked {got['tracked'] / 2**20:.0f}, "
                f"resident {got['resident'] / 2**20:.0f} ({got['step_seconds']:.1f} s)",
                file=sys.stderr,
                flush=True,
            )
    print(f"\n{args.size}, fp32, encoder frozen, every prior present, B = 1, {args.threads} threads")
    print("| preset | views | predicted (MiB) | tracked (MiB) | resident (MiB) | predicted / resident |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['preset']} | {r['views']} | {r['predicted'] / 2**20:.0f} | {r['tracked'] / 2**20:.0f} "
            f"| {r['resident'] / 2**20:.0f} | {r['predicted'] / r['resident']:.2f} |"
        )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"argv": sys.argv[1:], "rows": rows}, indent=1))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
