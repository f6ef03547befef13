"""GPU check (run by ``benchmarks/gpu_check.sh`` on a lent accelerator, < 5 minutes).

1. Parity of the tiny official fixture (``tests/fixtures/tiny_dpt``) on the GPU: fp32 (TF32 off)
   must match the official CPU recordings within 1e-4; bf16 autocast is reported (max |diff| and
   relative error of the point maps), not asserted.
2. Throughput at 512 (``cut3r_512_dpt`` random weights, 384 x 512, bf16 autocast, streaming
   ``model.step`` as ``gcut3r reconstruct`` runs it): plain CUT3R, G-CUT3R without priors and with
   all three priors, timed in alternation -> frames/s and the ratio to CUT3R.

3. The memory planner against the CUDA allocator: ``gcut3r plan``'s activation model, measured
   on the CPU from B = 1 steps with 2 and 4 views, predicts the activation peak of a real CUDA
   training step (G-CUT3R with the paper's guidance and every prior, 224 linear preset at
   224 x 224, fp32, encoder frozen) at a larger batch and view count; measured as
   ``torch.cuda.max_memory_allocated()`` during forward + loss + backward minus what was allocated
   before it (weights and pre-allocated gradients, which the plan counts separately). Reported with
   the ratio predicted / measured; the plan's aim is within 15 %.

Writes ``benchmarks/results/gpu_check.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from bench_common import guidance_for
from bench_forward import _prior_views  # the same synthetic priors as the CPU overhead benchmark

import gcut3r
from gcut3r.synthetic_views import synthetic_views
from modalities import PAPER

FIXTURE = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "tiny_dpt"
KEYS = ["pts3d_in_self_view", "conf_self", "pts3d_in_other_view", "conf", "camera_pose", "rgb"]
CASES = [("images", "batched", "forward"), ("raymap", "batched", "forward"), ("portrait", "batched", "forward")]


def _views(data: np.lib.npyio.NpzFile, device: str) -> list[dict]:
    per_view: dict[int, dict] = {}
    for key in data.files:
        parts = key.split("/")
        if parts[0] != "in" or data[key].dtype.kind in "US":
            continue
        per_view.setdefault(int(parts[1][1:]), {})[parts[2]] = torch.from_numpy(data[key]).to(device)
    return [per_view[i] for i in sorted(per_view)]


def parity(device: str) -> list[dict]:
    torch.backends.cuda.matmul.allow_tf32 = False
    torch.backends.cudnn.allow_tf32 = False
    model = gcut3r.load_model(FIXTURE / "model.pth").to(device).eval()
    rows = []
    for case, mode, prefix in CASES:
        data = np.load(FIXTURE / f"case_{case}.npz")
        views = _views(data, device)
        for precision in ("fp32", "bf16"):
            with torch.no_grad(), torch.autocast("cuda", dtype=torch.bfloat16, enabled=precision == "bf16"):
                outs = model.forward_sequence(views, mode=mode)
            worst, rel = 0.0, 0.0
            for i, out in enumerate(outs):
                for key in KEYS:
                    ref = data[f"{prefix}/v{i}/{key}"].astype(np.float64)
                    got = out[key].float().cpu().numpy().astype(np.float64)
                    err = float(np.abs(got - ref).max())
                    worst = max(worst, err)
                    if key.startswith("pts3d"):
                        rel = max(rel, float(np.abs(got - ref).mean() / (np.abs(ref).mean() + 1e-12)))
            ok = worst <= 1e-4 if precision == "fp32" else None
            rows.append(dict(case=case, precision=precision, max_abs_diff=worst, pts_mean_rel_err=rel, ok=ok))
            flag = {True: "PASS", False: "FAIL", None: "info"}[ok]
            print(f"parity {case:<9} {precision}: max |diff| {worst:.2e}, point-map mean rel err {rel:.2e} [{flag}]")
    return rows


def _to(x: Any, device: str) -> Any:
    """Move the tensors of (nested) view dicts to ``device``."""
    if isinstance(x, torch.Tensor):
        return x.to(device)
    if isinstance(x, dict):
        return {k: _to(v, device) for k, v in x.items()}
    return x


def throughput(device: str, frames: int, repeats: int) -> list[dict]:
    torch.manual_seed(0)
    plain = gcut3r.create_model("cut3r_512_dpt").to(device).eval()
    guided = gcut3r.GCUT3R(plain.config, gcut3r.GuidanceConfig(PAPER)).to(device).eval()
    guided.load_state_dict(plain.state_dict(), strict=False)
    seq = synthetic_views(frames, height=384, width=512)
    variants = {
        "cut3r": (plain, [_to(v, device) for v in seq]),
        "none": (guided, [_to(v, device) for v in seq]),
        "KPD": (guided, [_to(v, device) for v in _prior_views(seq, "KPD")]),
    }

    def stream(model: torch.nn.Module, views: list[dict]) -> float:
        torch.cuda.synchronize()
        t0 = time.perf_counter()
        with torch.inference_mode(), torch.autocast("cuda", dtype=torch.bfloat16):
            state = None
            for view in views:
                _, state = model.step(view, state)
        torch.cuda.synchronize()
        return len(views) / (time.perf_counter() - t0)

    for model, views in variants.values():
        stream(model, views[:4])  # warm-up
    fps: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(repeats):
        for k, (model, views) in variants.items():
            fps[k].append(stream(model, views))
    base = statistics.median(fps["cut3r"])
    rows = []
    for k in variants:
        med = statistics.median(fps[k])
        rows.append(dict(variant=k, frames_per_s=med, runs=fps[k], time_ratio_vs_cut3r=base / med))
        print(f"512 DPT 384x512 bf16 streaming, {k:<5}: {med:6.1f} frames/s (time x{base / med:.3f} of CUT3R)")
    return rows


def step_peak_cuda(module: torch.nn.Module, batch: list[dict], device: str) -> int:
    """Bytes the CUDA allocator held at its peak during one training step of ``module`` on
    ``batch`` (forward, loss, backward) beyond what it held before the step."""
    module = module.to(device)
    batch = [_to(v, device) for v in batch]
    for p in module.model.parameters():  # gradients exist before the step, as in the plan
        if p.requires_grad and p.grad is None:
            p.grad = torch.zeros_like(p)
    torch.cuda.synchronize()
    torch.cuda.reset_peak_memory_stats(device)
    before = torch.cuda.memory_allocated(device)
    preds = module.model.forward_sequence(batch, mode=module.mode)
    loss, _ = module.criterion(batch, preds)
    loss.backward()
    del preds, loss
    torch.cuda.synchronize()
    return torch.cuda.max_memory_allocated(device) - before


def planner(device: str, batch: int = 2, views: int = 6, preset: str = "cut3r_224_linear") -> dict:
    from workflows.plan.planner import Setup, build_module, fit_activations, synthetic_batch

    size = {"cut3r_224_linear": (224, 224), "cut3r_tiny_dpt": (64, 96)}.get(preset, (384, 512))
    setup = Setup(
        preset=preset,
        guidance=guidance_for(gcut3r.get_preset(preset)).to_dict(),
        freeze="encoder",
        checkpointing=False,
        views=views,
        batch=batch,
        size=size,
        precision="32-true",
        world_size=1,
    )
    module = build_module(setup)
    fit = fit_activations(module, setup)  # on the CPU, as gcut3r plan measures
    predicted = fit.bytes(batch, views)
    measured = step_peak_cuda(module, synthetic_batch(module, batch, views, size), device)
    ratio = predicted / measured
    print(
        f"planner {preset} {size[0]}x{size[1]} B={batch} V={views} fp32: predicted {predicted / 2**20:.0f} MiB, "
        f"CUDA peak {measured / 2**20:.0f} MiB, predicted / measured {ratio:.3f} [{'ok' if abs(ratio - 1) <= 0.15 else 'off'}]"
    )
    return dict(preset=preset, batch=batch, views=views, predicted=predicted, measured=measured, ratio=ratio)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=32)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/gpu_check.json"))
    args = p.parse_args()
    if not torch.cuda.is_available():
        raise SystemExit("gpu_check: no CUDA device visible")
    name = torch.cuda.get_device_name(0)
    print(f"device: {name}, torch {torch.__version__}")
    result = {"device": name, "torch": torch.__version__, "parity": parity("cuda")}
    result["throughput"] = throughput("cuda", args.frames, args.repeats)
    result["planner"] = planner("cuda")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1))
    print(f"wrote {args.json}")
    if any(r["ok"] is False for r in result["parity"]):
        raise SystemExit("gpu_check: fp32 parity FAILED")


if __name__ == "__main__":
    main()
