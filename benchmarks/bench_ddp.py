"""What DDP's ``find_unused_parameters=True`` costs a guided training step (CPU, gloo, 2 ranks).

A guided model trained on random prior subsets leaves the encoders of the priors absent from a
batch without gradient, so the recipes use ``strategy: ddp_find_unused_parameters_true``: after
every forward DDP walks the autograd graph to mark those parameters ready. This script measures
that walk. Each rank holds two copies of the same model, wrapped with
``find_unused_parameters=True`` and ``False``; every step gives all priors to every view, so that
every trainable parameter is used and both wrappers are valid (parameters that no input ever
reaches — the DPT heads' ``refinenet4.resConfUnit1``, which only runs on a skip input the
deepest fusion block does not have — are found by one step and frozen in both); steps alternate between the two,
and the reported time (forward + loss + backward with the gradient all-reduce, then AdamW) is the
median per setting over ``--steps`` steps after one warm-up each. The ratio is the cost of the
graph walk in one run::

    python benchmarks/bench_ddp.py                                   # tiny preset, 64 x 96, 4 views
    python benchmarks/bench_ddp.py --preset cut3r_224_linear --size 224x224 --views 2 --steps 3

The alternatives to the walk were examined for correctness, not timed: ``static_graph=True``
requires the same set of used parameters in every iteration (random prior subsets change it), and
registering absent priors' parameters with a zero gradient (``loss + 0 * sum(p)``) would let AdamW
move them (weight decay and the running first moment act on a zero gradient, while DDP leaves the
gradient of a parameter unused on every rank at None, so AdamW skips it).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch.nn.parallel import DistributedDataParallel as DDP

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _model(preset: str) -> torch.nn.Module:
    from bench_common import guidance_for

    import gcut3r

    torch.manual_seed(0)
    config = gcut3r.get_preset(preset)
    return gcut3r.GCUT3R(config, guidance_for(config))


def _never_used(model: torch.nn.Module, views: list, loss_fn: torch.nn.Module) -> dict[str, torch.nn.Parameter]:
    """Trainable parameters that get no gradient from a step that gives every view every prior
    (so none of them depends on the prior subset)."""
    loss, _ = loss_fn(views, model(views))
    loss.backward()
    never = {n: p for n, p in model.named_parameters() if p.requires_grad and p.grad is None}
    model.zero_grad(set_to_none=True)
    return never


def _rank(rank: int, args: argparse.Namespace, port: int, out: str) -> None:
    from bench_train import _batch

    from gcut3r.train.freeze import apply_freeze
    from gcut3r.train.loss import CUT3RLoss
    from gcut3r.train.optim import OptimConfig, build_optimizer
    from gcut3r.train.priors import PriorSampler, PriorSampling

    torch.set_num_threads(args.threads)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=2)
    h, w = (int(x) for x in args.size.split("x"))
    batch = _batch(args.views, h, w, args.batch)
    loss_fn = CUT3RLoss()
    wrapped = {}
    for find in (True, False):
        model = _model(args.preset)
        apply_freeze(model, "encoder")
        sampler = PriorSampler(dict(model.guidance.modalities), PriorSampling(simulate=False))
        views, _ = sampler.apply(batch, torch.Generator().manual_seed(rank), combos=[["KPD"] * args.batch] * len(batch))
        never = _never_used(model.train(), views, loss_fn)
        for p in never.values():  # e.g. the DPT's refinenet4.resConfUnit1: it only runs on a skip input
            p.requires_grad_(False)
        ddp = DDP(model, find_unused_parameters=find)
        wrapped[find] = (ddp, build_optimizer(model, OptimConfig(), total_steps=1000)[0], views)

    def step(find: bool) -> float:
        ddp, opt, views = wrapped[find]
        dist.barrier()
        t0 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss, _ = loss_fn(views, ddp(views))
        loss.backward()
        opt.step()
        return time.perf_counter() - t0

    times: dict[bool, list[float]] = {True: [], False: []}
    for find in (True, False):
        step(find)
    for _ in range(args.steps):
        for find in (True, False):
            times[find].append(step(find))
    unused = [n for n, p in wrapped[False][0].module.named_parameters() if p.requires_grad and p.grad is None]
    if rank == 0:
        result = {"times": {str(k): v for k, v in times.items()}, "unused": unused, "never_used": sorted(never)}
        Path(out).write_text(json.dumps(result))
    dist.destroy_process_group()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="cut3r_tiny_dpt")
    p.add_argument("--size", default="64x96", help="HxW")
    p.add_argument("--views", type=int, default=4)
    p.add_argument("--batch", type=int, default=2)
    p.add_argument("--threads", type=int, default=1, help="intra-op threads per rank")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/bench_ddp.json"))
    args = p.parse_args()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    args.json.parent.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    mp.spawn(_rank, args=(args, port, str(args.json)), nprocs=2, join=True)
    result = json.loads(args.json.read_text())
    find, plain = result["times"]["True"], result["times"]["False"]
    if result["unused"]:
        raise SystemExit(f"parameters without gradient with every prior present: {result['unused'][:5]}")
    print(f"\n{args.preset} {args.size}, {args.views} views, batch {args.batch} per rank, 2 gloo ranks")
    never = sorted({n.rsplit(".", 2)[0] for n in result["never_used"]})
    print(f"trainable but never used, frozen in both settings: {len(result['never_used'])} tensors in {never}")
    print("| find_unused_parameters | median s/step | min s/step |")
    print("|---|---|---|")
    for name, t in (("True", find), ("False", plain)):
        print(f"| {name} | {statistics.median(t):.4f} | {min(t):.4f} |")
    ratio = statistics.median(find) / statistics.median(plain)
    print(f"| True / False | {ratio:.3f} | {min(find) / min(plain):.3f} |")
    result.update(args={k: str(v) for k, v in vars(args).items()}, ratio_median=ratio)
    args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
