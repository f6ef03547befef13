"""The compiled fast path and the AdamW kernels against eager mode, in one process (ratios from one
run, the two variants alternated after warm-up).

* forward: per-frame time of ``forward_sequence`` (inference mode) with eager blocks and with
  ``model.compile_blocks()``; the compiled model's first call (compilation included) is reported
  apart, with the number of frames after which compiling has paid for itself;
* train step: forward + backward of the official-style training step (encoder frozen, the loss a
  stand-in: squares of the point maps and poses; no optimiser), eager and compiled;
* optimiser: one AdamW step over the trainable parameters with each kernel (for-loop, foreach,
  fused), same gradients.

Random weights; the outputs of both variants are compared (max |difference|)::

    python benchmarks/bench_compile.py                                   # 224 linear, 2 views
    python benchmarks/bench_compile.py --preset cut3r_512_dpt --size 384x512 --threads 2
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import statistics
import time
from pathlib import Path

import torch

import gcut3r
from gcut3r.synthetic_views import synthetic_views
from gcut3r.train.freeze import apply_freeze
from gcut3r.train.optim import OptimConfig, build_optimizer


def _forward(model, views) -> float:
    with torch.inference_mode():
        t0 = time.perf_counter()
        model.forward_sequence(views, mode="batched")
        return time.perf_counter() - t0


def _train_step(model, views) -> float:
    t0 = time.perf_counter()
    outs = model.forward_sequence(views, mode="batched")
    loss = sum(o["pts3d_in_self_view"].square().mean() + o["camera_pose"].square().mean() for o in outs)
    loss.backward()
    for p in model.parameters():
        p.grad = None
    return time.perf_counter() - t0


def _alternate(fn, a, b, views, repeats: int) -> tuple[list[float], list[float]]:
    ta, tb = [], []
    for _ in range(repeats):
        ta.append(fn(a, views))
        tb.append(fn(b, views))
    return ta, tb


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="cut3r_224_linear")
    p.add_argument("--size", default="224x224", help="HxW")
    p.add_argument("--views", type=int, default=2)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--skip-train", action="store_true", help="forward and optimiser only")
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/bench_compile.json"))
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    h, w = (int(v) for v in args.size.split("x"))
    torch.manual_seed(0)
    eager = gcut3r.create_model(args.preset).eval()
    fast = copy.deepcopy(eager)
    fast.compile_blocks()
    views = synthetic_views(args.views, h, w, batch=1, seed=0)
    rows: dict[str, dict] = {}

    # forward: the first compiled call compiles; then alternate
    t0 = time.perf_counter()
    with torch.inference_mode():
        got = fast.forward_sequence(views, mode="batched")
    first = time.perf_counter() - t0
    _forward(eager, views)  # warm-up
    with torch.inference_mode():
        ref = eager.forward_sequence(views, mode="batched")
    diff = max(float((a[k] - b[k]).abs().max()) for a, b in zip(ref, got, strict=True) for k in a)
    rel = max(
        float((a[k] - b[k]).abs().max() / a[k].abs().max().clamp_min(1e-12))
        for a, b in zip(ref, got, strict=True)
        for k in a
    )
    te, tc = _alternate(_forward, eager, fast, views, args.repeats)
    e, c = statistics.median(te) / args.views, statistics.median(tc) / args.views
    saved = e - c
    rows["forward"] = dict(
        eager_s_per_frame=e,
        compiled_s_per_frame=c,
        ratio=c / e,
        first_call_s=first,
        pays_off_after_frames=(first - c * args.views) / saved if saved > 0 else None,
        max_abs_diff=diff,
        max_rel_diff=rel,
    )

    if not args.skip_train:
        for model in (eager, fast):
            model.train()
            apply_freeze(model, "encoder", (), ())
        t0 = time.perf_counter()
        _train_step(fast, views)
        first = time.perf_counter() - t0
        _train_step(eager, views)
        te, tc = _alternate(_train_step, eager, fast, views, args.repeats)
        e, c = statistics.median(te), statistics.median(tc)
        rows["train step"] = dict(eager_s=e, compiled_s=c, ratio=c / e, first_call_s=first)

    # optimiser kernels over the trainable parameters (encoder frozen), same gradients
    model = eager.train()
    apply_freeze(model, "encoder", (), ())
    for q in model.parameters():
        q.grad = torch.randn_like(q) if q.requires_grad else None
    times = {}
    for impl in ("for-loop", "foreach", "fused"):
        opt, _ = build_optimizer(model, OptimConfig(implementation=impl), 100)
        opt.step()  # state allocated
        ts = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            opt.step()
            ts.append(time.perf_counter() - t0)
        times[impl] = statistics.median(ts)
    rows["adamw step"] = {f"{k}_s": v for k, v in times.items()} | {
        "fused_ratio": times["fused"] / times["for-loop"],
        "foreach_ratio": times["foreach"] / times["for-loop"],
        "trainable_parameters": sum(q.numel() for q in model.parameters() if q.requires_grad),
    }

    print(f"\n{args.preset} {h}x{w}, {args.views} views, {args.threads} threads, torch {torch.__version__}")
    f = rows["forward"]
    print("| what | eager | compiled | compiled / eager | first compiled call | notes |")
    print("|---|---|---|---|---|---|")
    pays = f["pays_off_after_frames"]
    print(
        f"| forward (s/frame) | {f['eager_s_per_frame']:.3f} | {f['compiled_s_per_frame']:.3f} | {f['ratio']:.2f} "
        f"| {f['first_call_s']:.1f} s | max diff {f['max_abs_diff']:.1e} (relative to the output's largest value "
        f"{f['max_rel_diff']:.1e}); "
        + (f"pays off after {pays:.0f} frames |" if pays is not None else "never pays off |")
    )
    if "train step" in rows:
        t = rows["train step"]
        print(
            f"| train step (s) | {t['eager_s']:.2f} | {t['compiled_s']:.2f} | {t['ratio']:.2f} "
            f"| {t['first_call_s']:.1f} s | |"
        )
    a = rows["adamw step"]
    print(
        f"| AdamW step (s) | for-loop {a['for-loop_s']:.3f} | fused {a['fused_s']:.3f}, foreach {a['foreach_s']:.3f} "
        f"| fused {a['fused_ratio']:.2f}, foreach {a['foreach_ratio']:.2f} | | {a['trainable_parameters'] / 1e6:.1f} M parameters |"
    )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {"machine": platform.machine(), "torch": torch.__version__} | {k: str(v) for k, v in vars(args).items()}
    args.json.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
