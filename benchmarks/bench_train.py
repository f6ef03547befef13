"""Time of one optimiser step (forward + backward + AdamW) with the official loss.

Default: the 224 linear preset, encoder frozen (the official fine-tuning policy), 2 views of
224 x 224, batch 1, random weights, a synthetic scene with exact ground truth. Prints a table and
writes JSON::

    python benchmarks/bench_train.py                        # cut3r_224_linear, plain vs all priors
    python benchmarks/bench_train.py --preset cut3r_tiny_dpt --size 64x96 --views 4 --batch 4 \\
        --freeze none --threads 1 2 --head-batch 1 64       # the demo's step: threads, batched heads

Every (variant, threads, head batch) setting is timed in alternation (after one warm-up step
each); the reported time is the median. ``--head-batch 1`` runs the heads once per view (as the
official code does), larger values stack the views (``CUT3R.max_head_batch``; same outputs).
Peak memory is by default measured for each variant alone, in a child process that builds only
that variant's model and runs a warm-up and one step (``--peak isolated``): in the timing process
the models of all variants, their gradients and AdamW moments coexist, so its monotonic maximum
(``--peak shared``) charges a later variant with the earlier ones' memory.

On a GPU, the paper recipe's step (its per-GPU batch, bf16 autocast, gradient checkpointing)::

    python benchmarks/bench_train.py --preset cut3r_512_dpt --size 384x512 --views 4 --batch 4 \
        --device cuda --bf16 --gradient-checkpointing --variants cut3r KPD

With ``--official PATH`` (a local checkout of the official CUT3R code) the script times our step
against the official one (encoder frozen; official criterion there, its reimplementation here;
AdamW unless ``--no-optimizer``), one implementation per process, alternated over ``--rounds``
rounds, same weights and batch (protocol: ``benchmarks/side_by_side.py``); without a checkout it
says so and exits 0::

    python benchmarks/bench_train.py --official ~/src/CUT3R --threads 1

GPU steps are synchronised before and after timing; "peak" is then the CUDA allocator's maximum
memory in MB. GPU-hours of a run = s/step x steps x GPUs / 3600 (``docs/reproducing.md``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

import gcut3r
from datamodules.synthetic.scenes import SceneConfig, render_clip
from datamodules.views import make_views
from gcut3r.train.freeze import apply_freeze
from gcut3r.train.loss import CUT3RLoss
from gcut3r.train.priors import PriorSampler, PriorSampling

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import guidance_for
from side_by_side import official_available, print_side_by_side, side_by_side


def _batch(views: int, h: int, w: int, batch: int) -> list[dict]:
    samples = []
    for b in range(batch):
        clip = render_clip(b, SceneConfig(height=h, width=w, num_views=views, outdoor_probability=0.0))
        samples.append(make_views(clip.images, clip.depth, clip.intrinsics, clip.c2w, clip.sky))
    out = []
    for v in range(views):
        first = samples[0][v]
        out.append(
            {
                k: torch.stack([s[v][k] for s in samples])
                if isinstance(first[k], torch.Tensor)
                else [s[v][k] for s in samples]
                for k in first
            }
        )
    return out


def _probe_peak(variant: str) -> float:
    """Peak memory (MB) of ``variant`` alone: this script re-run in a child process with only that
    variant, which takes a warm-up and one step and reports its peak."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "peak.json"
        cmd = [sys.executable, __file__, *sys.argv[1:], "--variants", variant, "--probe-peak", str(out)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        return float(json.loads(out.read_text()))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="cut3r_224_linear")
    p.add_argument("--size", default="224x224", help="HxW")
    p.add_argument("--views", type=int, default=2)
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--threads", type=int, nargs="+", default=[2])
    p.add_argument("--head-batch", type=int, nargs="+", default=[64], help="CUT3R.max_head_batch values")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--freeze", default="encoder", choices=["none", "encoder", "backbone"])
    p.add_argument("--variants", nargs="+", default=["cut3r", "KPD"], choices=["cut3r", "none", "KPD"])
    p.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N")
    p.add_argument("--bf16", action="store_true", help="bf16 autocast (the recipes' bf16-mixed)")
    p.add_argument("--gradient-checkpointing", action="store_true", help="recompute block activations")
    p.add_argument(
        "--official", type=Path, default=None, help="official CUT3R checkout: time our step against it, side by side"
    )
    p.add_argument("--rounds", type=int, default=3, help="side by side: processes per implementation")
    p.add_argument("--no-optimizer", dest="optimizer", action="store_false", help="side by side: no AdamW step")
    p.add_argument(
        "--peak",
        choices=["isolated", "shared"],
        default="isolated",
        help="peak memory per variant from a process of its own running that variant alone (isolated), or this "
        "process's maximum so far (shared: also counts the other variants' models and AdamW moments)",
    )
    p.add_argument("--probe-peak", type=Path, default=None, help=argparse.SUPPRESS)
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/bench_train.json"))
    args = p.parse_args()
    if args.official is not None:
        _side_by_side(args)
        return
    if args.peak == "isolated" and args.probe_peak is None:
        isolated = {v: _probe_peak(v) for v in args.variants}  # before this process holds any model
    device = torch.device(args.device)
    cuda = device.type == "cuda"
    h, w = (int(x) for x in args.size.split("x"))
    batch = _batch(args.views, h, w, args.batch)
    torch.manual_seed(0)
    plain = gcut3r.create_model(args.preset)
    guided = None
    if set(args.variants) - {"cut3r"}:  # only the models the variants need
        guided = gcut3r.GCUT3R(plain.config, guidance_for(plain.config))
        guided.load_state_dict(plain.state_dict(), strict=False)
        guided = guided.to(device)
    plain = plain.to(device) if "cut3r" in args.variants else None
    for model in (plain, guided):
        if model is not None and args.gradient_checkpointing:
            model.set_gradient_checkpointing()
    batch = [{k: x.to(device) if isinstance(x, torch.Tensor) else x for k, x in view.items()} for view in batch]
    loss_fn = CUT3RLoss()
    setups = {}
    for v in args.variants:
        model = plain if v == "cut3r" else guided
        counts = apply_freeze(model, args.freeze)
        opt = torch.optim.AdamW([q for q in model.parameters() if q.requires_grad], lr=1e-5)
        views = batch
        if v == "KPD":
            sampler = PriorSampler(dict(guided.guidance.modalities), PriorSampling(simulate=False))
            combos = [["KPD"] * args.batch for _ in batch]
            views, _ = sampler.apply(batch, torch.Generator().manual_seed(0), combos=combos)
        setups[v] = (model.train(), opt, views, counts)
    settings = list(itertools.product(args.variants, args.threads, args.head_batch))

    def step(setting: tuple[str, int, int]) -> float:
        v, threads, head_batch = setting
        model, opt, views, _ = setups[v]
        torch.set_num_threads(threads)
        model.max_head_batch = head_batch
        if cuda:
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=args.bf16):
            loss, _ = loss_fn(views, model.forward_sequence(views, mode="batched"))
        loss.backward()
        opt.step()
        if cuda:
            torch.cuda.synchronize(device)
        return time.perf_counter() - t0

    def peak_mb() -> float:
        if cuda:
            return torch.cuda.max_memory_allocated(device) / 2**20
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    if args.probe_peak is not None:  # one variant, fresh process: warm-up and one step
        step(settings[0])
        step(settings[0])
        args.probe_peak.write_text(json.dumps(peak_mb()))
        return
    times: dict[tuple, list[float]] = {s: [] for s in settings}
    rss: dict[tuple, float] = {}
    for s in settings:
        step(s)
        rss[s] = isolated[s[0]] if args.peak == "isolated" else peak_mb()
    for _ in range(args.repeats):
        for s in settings:
            times[s].append(step(s))
    base = statistics.median(times[settings[0]])
    rows = []
    precision = "bf16 autocast" if args.bf16 else "fp32"
    where = torch.cuda.get_device_name(device) if cuda else "cpu"
    print(
        f"\n{args.preset} {h}x{w}, {args.views} views, batch {args.batch}, freeze={args.freeze}, {precision}, "
        f"checkpointing={args.gradient_checkpointing}, {where}"
    )
    peak = "peak CUDA memory (MB)" if cuda else "peak RSS (MB)"
    print(f"| variant | threads | head batch | trainable params (M) | s/step | x first | {peak} |")
    print("|---|---|---|---|---|---|---|")
    for s in settings:
        v, threads, head_batch = s
        med = statistics.median(times[s])
        trainable = sum(q.numel() for q in setups[v][0].parameters() if q.requires_grad)
        rows.append(
            dict(
                variant=v,
                threads=threads,
                head_batch=head_batch,
                s_per_step=med,
                runs=times[s],
                ratio=med / base,
                peak_rss_mb=rss[s],
                trainable=trainable,
            )
        )
        print(
            f"| {v} | {threads} | {head_batch} | {trainable / 1e6:.2f} | {med:.3f} | {med / base:.2f} | {rss[s]:.0f} |"
        )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "torch": torch.__version__,
        "machine": platform.machine(),
        "device": where,
        "argv": vars(args) | {"json": str(args.json)},
    }
    args.json.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"\nwrote {args.json}")


def _side_by_side(args: argparse.Namespace) -> None:
    why = official_available(args.official)
    if why is not None:
        print(f"side-by-side skipped: {why}")
        return
    if args.device != "cpu" or args.bf16 or args.gradient_checkpointing or args.freeze != "encoder":
        raise SystemExit("--official times the official fp32 CPU step: no --device, --bf16, checkpointing or --freeze")
    size = tuple(int(x) for x in args.size.split("x"))
    rows = []
    for threads in args.threads:
        r = side_by_side(
            "train",
            args.official,
            args.preset,
            size,
            args.views,
            args.batch,
            threads,
            args.rounds,
            args.repeats,
            optimizer=args.optimizer,
        )
        print_side_by_side(r)
        rows.append(r)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(
        json.dumps({"meta": {"torch": torch.__version__, "argv": vars(args)}, "rows": rows}, indent=1, default=str)
    )
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
