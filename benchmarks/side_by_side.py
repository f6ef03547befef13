"""Time gcut3r against the official CUT3R code, one implementation per process, alternated.

Used by ``bench_forward.py --official PATH`` and ``bench_train.py --official PATH``; PATH is a local
checkout of the official repository (the folder that holds ``src/dust3r``). Nothing of it is
shipped or copied here: the worker process of the official side puts ``PATH/src`` on ``sys.path``
and builds ``ARCroco3DStereo`` from the preset's official constructor keywords. Without a checkout
the side-by-side mode says so and stops (exit code 0: skipped, not failed).

Protocol:

* The parent process creates the preset with ``torch.manual_seed(0)`` and saves its state dict
  and the inputs (synthetic views; for training, a synthetic scene batch with exact ground truth)
  to a temporary folder. Both sides load these same weights and inputs (the state-dict names are
  the official ones), so the outputs of the first round's warm-up calls are compared too.
* Each round starts one fresh process per implementation (the order alternates between rounds),
  which runs one warm-up call and ``--repeats`` timed calls with ``torch.set_num_threads(threads)``
  and reports the times and its peak RSS. Ratios are gcut3r / official of the medians and of the
  minima over all timed calls (interference on a shared host only ever adds time).
* Forward: ``CUT3R.forward_sequence(views, mode="batched")`` against the official
  ``model(views)`` (its ``forward``: all views encoded together, then the recurrent decoding),
  both under ``torch.inference_mode``. Time per frame = call time / V.
* Training step: encoder frozen (official ``set_freeze('encoder')`` / gcut3r
  ``apply_freeze(model, "encoder")``), the official criterion
  ``ConfLoss(Regr3DPoseBatchList(L21, norm_mode='?avg_dis'), alpha=0.2) + RGBLoss(MSE)`` on the
  official side and :class:`gcut3r.train.loss.CUT3RLoss` (its reimplementation) on ours, backward,
  and with ``optimizer`` an AdamW step over the trainable weights: ``torch.optim.AdamW`` over the
  official ``get_parameter_groups`` with its default kernel (as the official training script
  builds it) against :func:`gcut3r.train.optim.build_optimizer` with the default
  :class:`~gcut3r.train.optim.OptimConfig` (``implementation="auto"``).

RoPE on the official side: its compiled ``curope`` kernel is a CUDA extension and croco's
pure-PyTorch fallback cannot run CUT3R (it looks cos/sin up in a table, and the pose token sits at
position -1), so the worker gives the official attention layers :class:`gcut3r.layers.rope.RoPE2D`,
which evaluates the kernel's formula (the same formula the official CPU kernel evaluates, within
3.2e-7 of it on the reference fixture).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

# Official constructor keywords of the released presets (config/*.yaml of the official repository;
# ``landscape_only`` and the patch embedding as its ``load_model`` sets them).
OFFICIAL_MODEL = {
    "cut3r_224_linear": (
        "ARCroco3DStereo(ARCroco3DStereoConfig(freeze='encoder', state_size=768, state_pe='2d', "
        "pos_embed='RoPE100', rgb_head=True, pose_head=True, img_size=(224, 224), head_type='linear', "
        "output_mode='pts3d+pose', depth_mode=('exp', -inf, inf), conf_mode=('exp', 1, inf), "
        "pose_mode=('exp', -inf, inf), enc_embed_dim=1024, enc_depth=24, enc_num_heads=16, dec_embed_dim=768, "
        "dec_depth=12, dec_num_heads=12, landscape_only=False))"
    ),
    "cut3r_512_dpt": (
        "ARCroco3DStereo(ARCroco3DStereoConfig(freeze='encoder', state_size=768, state_pe='2d', "
        "pos_embed='RoPE100', rgb_head=True, pose_head=True, patch_embed_cls='PatchEmbedDust3R', "
        "img_size=(512, 512), head_type='dpt', output_mode='pts3d+pose', depth_mode=('exp', -inf, inf), "
        "conf_mode=('exp', 1, inf), pose_mode=('exp', -inf, inf), enc_embed_dim=1024, enc_depth=24, "
        "enc_num_heads=16, dec_embed_dim=768, dec_depth=12, dec_num_heads=12, landscape_only=False))"
    ),
}
IMPLS = ("gcut3r", "official")
# output keys compared between the two sides (present in both for the released presets)
COMPARED = ("pts3d_in_self_view", "conf_self", "pts3d_in_other_view", "conf", "camera_pose", "rgb")


def official_available(root: Path | None) -> str | None:
    """None when ``root`` looks like an official CUT3R checkout, else the reason it does not."""
    if root is None:
        return "no --official checkout given"
    if not (root / "src" / "dust3r" / "model.py").is_file():
        return f"{root} has no src/dust3r/model.py (pass the folder of an official CUT3R checkout)"
    return None


# --------------------------------------------------------------------------------------- parent


def side_by_side(
    task: str,
    root: Path,
    preset: str,
    size: tuple[int, int],
    views: int,
    batch: int,
    threads: int,
    rounds: int,
    repeats: int,
    optimizer: bool = True,
) -> dict[str, Any]:
    """Run the protocol of the module docstring; returns times, ratios and the output comparison.

    Args:
        task: ``"forward"`` or ``"train"``.
        root: Official checkout (see :func:`official_available`).
        preset: ``cut3r_224_linear`` or ``cut3r_512_dpt``.
        size: (H, W) of the inputs, multiples of 16.
        views, batch: V views of B samples.
        threads: Intra-op threads of every worker.
        rounds: Processes per implementation (alternated).
        repeats: Timed calls per process (after one warm-up).
        optimizer: Training step includes the AdamW step.
    """
    if preset not in OFFICIAL_MODEL:
        raise SystemExit(f"--preset {preset!r}: side-by-side runs need one of {sorted(OFFICIAL_MODEL)}")
    here = Path(__file__).resolve()
    with tempfile.TemporaryDirectory(prefix="gcut3r_sbs_") as tmp:
        work = Path(tmp)
        _prepare(work, task, preset, size, views, batch)
        runs: dict[str, list[dict]] = {impl: [] for impl in IMPLS}
        for r in range(rounds):
            order = IMPLS if r % 2 == 0 else IMPLS[::-1]
            for impl in order:
                out = work / f"{impl}_{r}.json"
                cmd = [sys.executable, str(here), "worker", "--impl", impl, "--task", task, "--work", str(work)]
                cmd += ["--official", str(root), "--threads", str(threads), "--repeats", str(repeats)]
                cmd += ["--out", str(out)]
                cmd += ["--save-outputs"] if r == 0 else []
                cmd += [] if optimizer else ["--no-optimizer"]
                env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
                subprocess.run(cmd, check=True, env=env)
                runs[impl].append(json.loads(out.read_text()))
                print(
                    f"  round {r + 1} {impl:<8} {', '.join(f'{t:.3f}' for t in runs[impl][-1]['times'])} s", flush=True
                )
        diff = _compare_outputs(work) if task == "forward" else _compare_losses(runs)
    times = {impl: [t for run in runs[impl] for t in run["times"]] for impl in IMPLS}
    unit = views if task == "forward" else 1
    med = {impl: statistics.median(times[impl]) / unit for impl in IMPLS}
    low = {impl: min(times[impl]) / unit for impl in IMPLS}
    rss = {impl: max(run["peak_rss_mb"] for run in runs[impl]) for impl in IMPLS}
    return {
        "task": task,
        "preset": preset,
        "size": f"{size[0]}x{size[1]}",
        "views": views,
        "batch": batch,
        "threads": threads,
        "optimizer": optimizer if task == "train" else None,
        "unit": "s/frame" if task == "forward" else "s/step",
        "median": med,
        "min": low,
        "peak_rss_mb": rss,
        "ratio_median": med["gcut3r"] / med["official"],
        "ratio_min": low["gcut3r"] / low["official"],
        "ratio_rss": rss["gcut3r"] / rss["official"],
        "agreement": diff,
        "times": times,
    }


def print_side_by_side(result: dict[str, Any]) -> None:
    """One markdown table row per implementation and the ratio line."""
    r = result
    what = "forward" if r["task"] == "forward" else ("train step" + (" + AdamW" if r["optimizer"] else ""))
    print(f"\n{r['preset']} {r['size']}, {r['views']} views, batch {r['batch']}, {r['threads']} thread(s), {what}")
    print(f"| implementation | median {r['unit']} | min {r['unit']} | peak RSS (MB) |")
    print("|---|---|---|---|")
    for impl in IMPLS:
        print(f"| {impl} | {r['median'][impl]:.3f} | {r['min'][impl]:.3f} | {r['peak_rss_mb'][impl]:.0f} |")
    print(
        f"| gcut3r / official | {r['ratio_median']:.3f} | {r['ratio_min']:.3f} | {r['ratio_rss']:.3f} |\n"
        f"agreement: {r['agreement']}"
    )


def _prepare(work: Path, task: str, preset: str, size: tuple[int, int], views: int, batch: int) -> None:
    import gcut3r

    torch.manual_seed(0)
    model = gcut3r.create_model(preset)
    torch.save(model.state_dict(), work / "weights.pth")
    h, w = size
    if task == "forward":
        from gcut3r.synthetic_views import synthetic_views

        seq = synthetic_views(views, height=h, width=w, batch=batch)
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from bench_train import _batch

        seq = _batch(views, h, w, batch)
    torch.save({"preset": preset, "views": seq}, work / "inputs.pth")


def _compare_outputs(work: Path) -> str:
    a = torch.load(work / "gcut3r_0.outputs.pth", weights_only=True)
    b = torch.load(work / "official_0.outputs.pth", weights_only=True)
    worst = []
    for key in COMPARED:
        pairs = [(x[key], y[key]) for x, y in zip(a, b, strict=True) if key in x and key in y]
        if not pairs:
            continue
        d = max(float((x - y).abs().max()) for x, y in pairs)
        scale = max(float(y.abs().max()) for _, y in pairs)
        worst.append(f"{key} max|diff| {d:.2e} (largest value {scale:.3g})")
    return "; ".join(worst)


def _compare_losses(runs: dict[str, list[dict]]) -> str:
    la, lb = runs["gcut3r"][0]["loss"], runs["official"][0]["loss"]
    return f"first-step loss gcut3r {la:.6f}, official {lb:.6f} (|diff| {abs(la - lb):.2e})"


# --------------------------------------------------------------------------------------- worker


def _worker(args: argparse.Namespace) -> None:
    torch.set_num_threads(args.threads)
    work = Path(args.work)
    inputs = torch.load(work / "inputs.pth", weights_only=True)
    weights = torch.load(work / "weights.pth", weights_only=True)
    preset, views = inputs["preset"], inputs["views"]
    if args.impl == "gcut3r":
        run = _ours(preset, weights, views, args)
    else:
        run = _official(Path(args.official), preset, weights, views, args)
    del weights
    first = run()  # warm-up: allocator, kernel selection
    if args.save_outputs and "outputs" in first:
        torch.save(first.pop("outputs"), work / Path(args.out).name.replace(".json", ".outputs.pth"))
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    Path(args.out).write_text(json.dumps({"times": times, "peak_rss_mb": peak, "loss": first.get("loss")}))


def _outputs(res: list[dict]) -> list[dict]:
    return [{k: v.detach().float().clone() for k, v in r.items() if k in COMPARED} for r in res]


def _ours(preset: str, weights: dict, views: list, args: argparse.Namespace) -> Callable[[], dict]:
    import gcut3r

    model = gcut3r.create_model(preset)
    model.load_state_dict(weights)
    if args.task == "forward":
        model.eval()

        def run() -> dict:
            with torch.inference_mode():
                return {"outputs": _outputs(model.forward_sequence(views, mode="batched"))}

        return run

    from gcut3r.train.freeze import apply_freeze
    from gcut3r.train.loss import CUT3RLoss
    from gcut3r.train.optim import OptimConfig, build_optimizer

    apply_freeze(model, "encoder")
    model.train()
    opt = build_optimizer(model, OptimConfig(), total_steps=1000)[0] if args.optimizer else None
    loss_fn = CUT3RLoss()

    def step() -> dict:
        model.zero_grad(set_to_none=True)
        loss, _ = loss_fn(views, model.forward_sequence(views, mode="batched"))
        loss.backward()
        if opt is not None:
            opt.step()
        return {"loss": float(loss.detach())}

    return step


def _official(root: Path, preset: str, weights: dict, views: list, args: argparse.Namespace) -> Callable[[], dict]:
    from gcut3r.backbone.official_args import parse_official_args

    sys.path.insert(0, str(root / "src"))
    import dust3r.utils.path_to_croco  # noqa: F401  (puts the croco folder on sys.path)
    import models.pos_embed as pos_embed

    from gcut3r.layers.rope import RoPE2D

    class KernelFormulaRoPE(RoPE2D):
        def __init__(self, freq: float = 100.0, F0: float = 1.0) -> None:
            super().__init__(base=freq)

    pos_embed.RoPE2D = KernelFormulaRoPE  # before croco's model module reads it
    from dust3r.model import ARCroco3DStereo, ARCroco3DStereoConfig

    model = ARCroco3DStereo(ARCroco3DStereoConfig(**parse_official_args(OFFICIAL_MODEL[preset])))
    missing, unexpected = torch.nn.Module.load_state_dict(model, weights, strict=True)
    assert not missing and not unexpected
    b, _, h, w = views[0]["img"].shape
    for v in views:  # keys the official forward reads that gcut3r's views may leave out
        v.setdefault("ray_map", torch.full((b, h, w, 6), torch.nan))
        v.setdefault("ray_mask", torch.zeros(b, dtype=torch.bool))
        v.setdefault("reset", torch.zeros(b, dtype=torch.bool))
        v.setdefault("update", torch.ones(b, dtype=torch.bool))
    if args.task == "forward":
        model.eval()

        def run() -> dict:
            with torch.inference_mode():
                return {"outputs": _outputs(model(views).ress)}

        return run

    _stand_in_unused_imports()
    from dust3r.losses import L21, MSE, ConfLoss, Regr3DPoseBatchList, RGBLoss

    model.set_freeze("encoder")
    model.train()
    criterion = ConfLoss(Regr3DPoseBatchList(L21, norm_mode="?avg_dis"), alpha=0.2) + RGBLoss(MSE)
    if args.optimizer:  # as the official training script builds it (lr and decay of its configs)
        from accelerate import PartialState  # the official helpers log through accelerate
        from croco.utils.misc import get_parameter_groups

        PartialState(cpu=True)

        opt = torch.optim.AdamW(get_parameter_groups(model, 0.05), lr=1e-5, betas=(0.9, 0.95))
    else:
        opt = None

    def step() -> dict:
        model.zero_grad(set_to_none=True)
        out = model(views)
        loss, _ = criterion(out.views, out.ress)
        loss.backward()
        if opt is not None:
            opt.step()
        return {"loss": float(loss.detach())}

    return step


def _stand_in_unused_imports() -> None:
    """The official losses module imports ``gsplat`` (CUDA rasteriser) and ``lpips`` at the top for
    its rendering losses, which the timed criterion does not use: where they are not installed,
    empty modules stand in so that the import succeeds."""
    import importlib.util
    import types

    for name, attrs in (("gsplat", ("rasterization",)), ("lpips", ())):
        if importlib.util.find_spec(name) is None:
            module = types.ModuleType(name)
            for attr in attrs:
                setattr(module, attr, None)
            sys.modules[name] = module


def main() -> None:
    p = argparse.ArgumentParser(description="worker of the side-by-side benchmarks (started by the parent)")
    sub = p.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("worker")
    w.add_argument("--impl", choices=IMPLS, required=True)
    w.add_argument("--task", choices=("forward", "train"), required=True)
    w.add_argument("--work", required=True)
    w.add_argument("--official", required=True)
    w.add_argument("--threads", type=int, default=1)
    w.add_argument("--repeats", type=int, default=2)
    w.add_argument("--out", required=True)
    w.add_argument("--save-outputs", action="store_true")
    w.add_argument("--no-optimizer", dest="optimizer", action="store_false")
    args = p.parse_args()
    _worker(args)


if __name__ == "__main__":
    main()
