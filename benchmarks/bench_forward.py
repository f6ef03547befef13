"""Per-frame latency of ``CUT3R.forward_sequence`` for the official presets (random weights).

Prints a table and writes JSON. Examples (what docs/performance.md reports)::

    python benchmarks/bench_forward.py --presets cut3r_224_linear --threads 1 2 --precision fp32 bf16
    python benchmarks/bench_forward.py --presets cut3r_512_dpt --views 2 --priors cut3r none K P D KPD

With ``--priors`` the script times, interleaved, plain CUT3R (``cut3r``) and G-CUT3R with the
paper's guidance (4-block 768-d prior ViTs, 5 taps) given no priors (``none``: what absent priors
cost), one prior (``K``, ``P``, ``D``) or several (``KPD``), and reports each as a ratio to CUT3R,
by median and by minimum over the repeats (the minimum is the robust statistic on a shared,
noisy machine: interference only ever adds time).

Because separate runs on a shared host can differ by more than the effect, the guided runs also
time, inside the same forward pass, the guidance module itself (``GCUT3R.guidance``: prior
validation, encodings, conv stems, prior ViTs, ZeroConvs; hooks around its ``forward``). Its
share ``guidance / (total - guidance)`` is the overhead measured in one run, immune to the
machine's state changing between runs; the only guided work outside it is the addition of the
residuals to the image tokens (B x N x D adds per tap).

With ``--official PATH`` (a local checkout of the official CUT3R code) the script instead times
gcut3r against it, one implementation per process, alternated over ``--rounds`` rounds, on the
same weights and inputs, and reports the ratios and how far the outputs agree
(``benchmarks/side_by_side.py`` has the protocol); without a checkout it says so and exits 0::

    python benchmarks/bench_forward.py --official ~/src/CUT3R --presets cut3r_224_linear --threads 1

For each preset and thread count the precisions are timed in alternation (after one warm-up
each), so their ratio comes from one run on the same machine state; the per-frame time is the
median over ``--repeats`` sequences divided by the number of views.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

import gcut3r
from gcut3r.synthetic_views import synthetic_views

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import guidance_for
from side_by_side import official_available, print_side_by_side, side_by_side

DEFAULT_SIZE = {"cut3r_224_linear": (224, 224), "cut3r_512_dpt": (384, 512)}


def _run(model: gcut3r.CUT3R, seq: list, mode: str, precision: str) -> float:
    autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16")
    with torch.inference_mode(), autocast:
        t0 = time.perf_counter()
        model.forward_sequence(seq, mode=mode)
        return (time.perf_counter() - t0) / len(seq)


class _ModuleTimer:
    """Wall time spent inside ``module.forward`` (summed over calls), via forward hooks."""

    def __init__(self, module: torch.nn.Module) -> None:
        self.total = 0.0
        self._start = 0.0
        module.register_forward_pre_hook(self._pre)
        module.register_forward_hook(self._post)

    def _pre(self, *_: object) -> None:
        self._start = time.perf_counter()

    def _post(self, *_: object) -> None:
        self.total += time.perf_counter() - self._start

    def take(self) -> float:
        """Seconds accumulated since the last call."""
        total, self.total = self.total, 0.0
        return total


def bench_preset(preset: str, size: tuple[int, int], args: argparse.Namespace) -> list[dict]:
    torch.manual_seed(0)
    model = gcut3r.create_model(preset).eval()
    seq = synthetic_views(args.views, height=size[0], width=size[1])
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        times: dict[str, list[float]] = {p: [] for p in args.precision}
        for p in args.precision:  # warm-up: allocator, oneDNN kernel selection
            _run(model, seq, args.mode, p)
        for _ in range(args.repeats):
            for p in args.precision:
                times[p].append(_run(model, seq, args.mode, p))
        base = statistics.median(times[args.precision[0]])
        for p in args.precision:
            med = statistics.median(times[p])
            row = dict(
                preset=preset,
                size=f"{size[0]}x{size[1]}",
                views=args.views,
                threads=threads,
                mode=args.mode,
                precision=p,
                s_per_frame=med,
                all_s_per_frame=times[p],
                speedup_vs_first_precision=base / med,
            )
            rows.append(row)
            print(
                f"{preset:<18} {row['size']:>8} threads={threads} {args.mode} {p}: {med:8.3f} s/frame "
                f"(runs {', '.join(f'{t:.2f}' for t in times[p])}; x{base / med:.2f} vs {args.precision[0]})",
                flush=True,
            )
    return rows


def _prior_views(views: list, variant: str) -> list:
    """Attach synthetic priors (valid values; timing does not depend on them) to every view."""
    if variant in ("cut3r", "none"):
        return views
    out = []
    for i, v in enumerate(views):
        b, _, h, w = v["img"].shape
        pri = {}
        if "K" in variant:
            K = torch.tensor([[float(max(h, w)), 0, (w - 1) / 2], [0, float(max(h, w)), (h - 1) / 2], [0, 0, 1]])
            pri["intrinsics"] = {"camera_intrinsics": K.expand(b, 3, 3).clone()}
        if "P" in variant:
            T = torch.eye(4).expand(b, 4, 4).clone()
            T[:, 0, 3] = 0.1 * i
            pri["pose"] = {"camera_pose": T}
        if "D" in variant:
            pri["depth"] = {"depthmap": 1 + torch.rand(b, h, w, generator=torch.Generator().manual_seed(i))}
        out.append({**v, "priors": pri})
    return out


def bench_priors(preset: str, size: tuple[int, int], args: argparse.Namespace) -> list[dict]:
    torch.manual_seed(0)
    plain = gcut3r.create_model(preset).eval()
    guided = gcut3r.GCUT3R(plain.config, guidance_for(plain.config)).eval()
    guided.load_state_dict(plain.state_dict(), strict=False)
    seq = synthetic_views(args.views, height=size[0], width=size[1])
    variants = {v: (plain if v == "cut3r" else guided, _prior_views(seq, v)) for v in args.priors}
    timer = _ModuleTimer(guided.guidance)
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        for p in args.precision:
            times: dict[str, list[float]] = {v: [] for v in variants}
            shares: dict[str, list[float]] = {v: [] for v in variants}
            for model, views in variants.values():  # warm-up
                _run(model, views, args.mode, p)
            timer.take()
            for _ in range(args.repeats):
                for v, (model, views) in variants.items():
                    t = _run(model, views, args.mode, p)
                    g = timer.take() / len(views)
                    times[v].append(t)
                    shares[v].append(g / (t - g))
            base = statistics.median(times[next(iter(variants))])
            base_min = min(times[next(iter(variants))])
            for v in variants:
                med = statistics.median(times[v])
                rows.append(
                    dict(
                        preset=preset,
                        size=f"{size[0]}x{size[1]}",
                        views=args.views,
                        threads=threads,
                        mode=args.mode,
                        precision=p,
                        priors=v,
                        s_per_frame=med,
                        min_s_per_frame=min(times[v]),
                        all_s_per_frame=times[v],
                        ratio_vs_first=med / base,
                        min_ratio_vs_first=min(times[v]) / base_min,
                        guidance_share=statistics.median(shares[v]),
                        all_guidance_shares=shares[v],
                    )
                )
                print(
                    f"{preset:<18} {size[0]}x{size[1]} threads={threads} {p} priors={v:<6}: {med:8.3f} s/frame "
                    f"(runs {', '.join(f'{t:.2f}' for t in times[v])}; x{med / base:.3f} of {next(iter(variants))}"
                    f" by median, x{min(times[v]) / base_min:.3f} by minimum; guidance in-run"
                    f" +{100 * statistics.median(shares[v]):.1f} %, runs {', '.join(f'{100 * x:.1f}' for x in shares[v])})",
                    flush=True,
                )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", default=["cut3r_224_linear", "cut3r_512_dpt"])
    parser.add_argument("--size", default=None, help="HxW for every preset (default: 224x224 / 384x512)")
    parser.add_argument("--views", type=int, default=4)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--mode", choices=["batched", "recurrent"], default="batched")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument(
        "--precision",
        nargs="+",
        choices=["fp32", "bf16"],
        default=["fp32"],
        help="fp32 = parity numerics; bf16 = torch.autocast('cpu', bfloat16), fast on AMX/AVX512-BF16 CPUs",
    )
    parser.add_argument(
        "--priors",
        nargs="+",
        default=None,
        choices=["cut3r", "none", "K", "P", "D", "KP", "KD", "PD", "KPD"],
        help="time G-CUT3R with these priors against the first entry (use 'cut3r' first for the overhead)",
    )
    parser.add_argument(
        "--official", type=Path, default=None, help="official CUT3R checkout: time gcut3r against it, side by side"
    )
    parser.add_argument("--rounds", type=int, default=3, help="side by side: processes per implementation")
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/bench_forward.json"))
    args = parser.parse_args()
    if args.official is not None:
        _side_by_side(args)
        return

    rows = []
    for preset in args.presets:
        size = tuple(int(s) for s in args.size.split("x")) if args.size else DEFAULT_SIZE.get(preset, (64, 96))
        rows += bench_priors(preset, size, args) if args.priors else bench_preset(preset, size, args)
    if args.priors:
        print(f"\ntorch {torch.__version__}, {platform.machine()}, {args.views} views, mode {args.mode}")
        print(
            f"| preset | size | threads | precision | priors | s/frame (median) | x {args.priors[0]} (median) "
            f"| x {args.priors[0]} (minimum) | guidance / rest, in-run (median) |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['preset']} | {r['size']} | {r['threads']} | {r['precision']} | {r['priors']} "
                f"| {r['s_per_frame']:.2f} | {r['ratio_vs_first']:.3f} | {r['min_ratio_vs_first']:.3f} "
                f"| +{100 * r['guidance_share']:.1f} % |"
            )
        _write(args, rows)
        return
    print(f"\ntorch {torch.__version__}, {platform.machine()}, {args.views} views, mode {args.mode}")
    print(f"| preset | size | threads | precision | s/frame | frames/s | speed-up vs {args.precision[0]} |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['preset']} | {r['size']} | {r['threads']} | {r['precision']} | {r['s_per_frame']:.2f} "
            f"| {1 / r['s_per_frame']:.2f} | {r['speedup_vs_first_precision']:.2f} |"
        )
    _write(args, rows)


def _side_by_side(args: argparse.Namespace) -> None:
    why = official_available(args.official)
    if why is not None:
        print(f"side-by-side skipped: {why}")
        return
    if args.mode != "batched" or args.precision != ["fp32"] or args.priors:
        raise SystemExit("--official times the official forward: use --mode batched, --precision fp32, no --priors")
    rows = []
    for preset in args.presets:
        size = tuple(int(s) for s in args.size.split("x")) if args.size else DEFAULT_SIZE[preset]
        for threads in args.threads:
            r = side_by_side("forward", args.official, preset, size, args.views, 1, threads, args.rounds, args.repeats)
            print_side_by_side(r)
            rows.append(r)
    _write(args, rows)


def _write(args: argparse.Namespace, rows: list[dict]) -> None:
    args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {"torch": torch.__version__, "machine": platform.machine(), "argv": vars(args) | {"json": str(args.json)}}
    args.json.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1, default=str))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
