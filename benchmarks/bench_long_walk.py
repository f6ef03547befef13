"""Trajectory error of long captures: state resets (``--reset-every``, ``--reset-overlap``) and the
TTT3R state update (``--state-update ttt3r``) against one plain recurrent run, on synthetic walks.

Each seed renders one long orbit (``datamodules.synthetic``, ground-truth poses); its first 64,
128, ... frames are the walks of each length. Every configuration runs the same model through
:class:`gcut3r.eval.predictors.ModelPredictor` (what ``gcut3r eval`` runs). Reported per length and
configuration: the ATE after a Sim(3) alignment of the camera centres (as ``gcut3r eval
relpose``), in % of the scene size, as the mean over seeds with its 95 % t interval, and the
paired difference to the plain run with a verdict (``better`` / ``worse`` only when the interval of
the difference excludes 0, else ``inconclusive``). Two references beside them: "no motion" (every
pose the first: the ATE of a model that sees no movement) and, for ``ttt3r``, the mean per-token
update rate b over all views after the first (b = 1 is CUT3R's rule)::

    python benchmarks/bench_long_walk.py                                   # the demo's tiny base
    python benchmarks/bench_long_walk.py --ckpt cut3r_512_dpt_4_64.pth --height 384 --width 512

The default model is the demo's shipped tiny CUT3R, trained on 4-view clips of 64 x 96 pixels:
its numbers say how the mechanisms behave on that model only, not what they do for the official
checkpoints (run those with ``--ckpt``).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BASE = ROOT / "workflows" / "demo" / "assets" / "cut3r_tiny_base.pth"


@dataclass(frozen=True)
class Setting:
    """One way of running a long capture."""

    name: str
    state_update: str = "cut3r"
    reset_every: int | None = None
    reset_overlap: int = 1


def settings(reset_every: int, overlap: int) -> list[Setting]:
    return [
        Setting("plain"),
        Setting(f"reset {reset_every}", reset_every=reset_every),
        Setting(f"reset {reset_every} overlap {overlap}", reset_every=reset_every, reset_overlap=overlap),
        Setting("ttt3r", state_update="ttt3r"),
        Setting(f"ttt3r + reset {reset_every} overlap {overlap}", "ttt3r", reset_every, overlap),
    ]


def render_walk(seed: int, frames: int, height: int, width: int):
    """One orbit of ``frames`` views (the synthetic scenes' orbit, small steps so that it stays
    in the scene however long it is)."""
    from datamodules.synthetic.scenes import SceneConfig, render_clip

    cfg = SceneConfig(
        height=height, width=width, num_views=frames, orbit_probability=1.0, step_fraction=0.03, outdoor_probability=0
    )
    return render_clip(seed, cfg)


def sequence_inputs(clip, n: int):
    """The first ``n`` views of ``clip`` as :class:`gcut3r.eval.inputs.SequenceInputs` (model input
    = the rendered size)."""
    from gcut3r.eval.inputs import SequenceInputs
    from gcut3r.geometry.image_transform import ImageTransform
    from gcut3r.geometry.images import to_model_image_tensor

    h, w = clip.images.shape[1:3]
    views = [{"img": to_model_image_tensor(img)[None], "true_shape": torch.tensor([[h, w]])} for img in clip.images[:n]]
    transform = ImageTransform((w, h), (w, h), (0, 0), (w, h))
    return SequenceInputs(
        views=views,
        images=clip.images[:n],
        K=clip.intrinsics[:n].astype(np.float64),
        c2w=[T.astype(np.float64) for T in clip.c2w[:n]],
        depth=clip.depth[:n],
        transform=transform,
        used=(),
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ckpt", default=str(BASE), help="checkpoint (default: the demo's tiny base)")
    p.add_argument("--lengths", nargs="+", type=int, default=[64, 128, 256])
    p.add_argument("--seeds", type=int, default=6, help="walks (one scene each)")
    p.add_argument("--height", type=int, default=64)
    p.add_argument("--width", type=int, default=96)
    p.add_argument("--reset-every", type=int, default=16)
    p.add_argument("--reset-overlap", type=int, default=4)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", type=Path, default=Path("benchmarks/results/bench_long_walk.json"))
    args = p.parse_args()
    torch.set_num_threads(args.threads)

    import gcut3r
    from gcut3r.backbone.state import RecurrentState
    from gcut3r.eval.metrics.pose import trajectory_errors
    from gcut3r.eval.predictors import ModelPredictor
    from workflows.ablate.stats import mean_interval, paired_difference

    model = gcut3r.load_model(args.ckpt).eval()
    runs = settings(args.reset_every, args.reset_overlap)
    ate: dict[tuple[int, str], dict[int, float]] = {}
    rates: list[float] = []
    plain_update = RecurrentState.updated

    def recording_update(self, new_state_feat, new_mem, update, reset, rate=None):  # the rates, for the table
        if rate is not None and self.num_views > 0:
            rates.append(float(rate.float().mean()))
        return plain_update(self, new_state_feat, new_mem, update, reset, rate)

    RecurrentState.updated = recording_update
    t0 = time.perf_counter()
    for seed in range(args.seeds):
        clip = render_walk(seed, max(args.lengths), args.height, args.width)
        gt = clip.c2w.astype(np.float64)
        for n in args.lengths:
            inputs = sequence_inputs(clip, n)
            still = np.repeat(np.eye(4)[None], n, axis=0)
            ate.setdefault((n, "no motion"), {})[seed] = trajectory_errors(still, gt[:n])["ate"] / clip.scale * 100
            for run in runs:
                model.set_state_update(run.state_update)
                if run.reset_every is not None and n <= run.reset_every:
                    continue
                pred = ModelPredictor(model, reset_every=run.reset_every, reset_overlap=run.reset_overlap)(inputs)
                est = np.stack([f["c2w"] for f in pred])
                err = trajectory_errors(est, gt[:n])["ate"] / clip.scale * 100
                ate.setdefault((n, run.name), {})[seed] = err
        print(f"seed {seed} done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    model.set_state_update("cut3r")
    RecurrentState.updated = plain_update

    rows = []
    print(f"\n{Path(args.ckpt).name}, {args.height}x{args.width}, {args.seeds} walks, {args.threads} threads")
    print("ATE (Sim(3)-aligned camera centres) in % of the scene size; mean [95 % t interval] over walks;")
    print("difference to the plain run, paired by walk.")
    if rates:
        print(f"ttt3r: mean update rate b = {np.mean(rates):.4f} (min over views {np.min(rates):.4f}; 1 = CUT3R)")
    print()
    print("| frames | setting | ATE % | vs plain (Δ, 95 % interval) | verdict |")
    print("|---|---|---|---|---|")
    for n in args.lengths:
        ref = ate[(n, "plain")]
        for run in [Setting("no motion"), *runs]:
            vals = ate.get((n, run.name))
            if not vals:
                continue
            iv = mean_interval(list(vals.values()))
            if run.name == "plain":
                diff_text, verdict = "—", "reference"
                d = None
            else:
                d = paired_difference(vals, ref, "lower")
                diff_text = f"{d.difference.mean:+.2f} [{d.difference.low:+.2f}, {d.difference.high:+.2f}]"
                verdict = d.verdict
            print(f"| {n} | {run.name} | {iv.mean:.2f} [{iv.low:.2f}, {iv.high:.2f}] | {diff_text} | {verdict} |")
            rows.append(
                dict(
                    frames=n,
                    setting=run.name,
                    ate_percent=vals,
                    mean=iv.mean,
                    low=iv.low,
                    high=iv.high,
                    diff=None if d is None else [d.difference.mean, d.difference.low, d.difference.high],
                    verdict=verdict,
                )
            )
    args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        "machine": platform.machine(),
        "seconds": time.perf_counter() - t0,
        "ttt3r_mean_rate": float(np.mean(rates)) if rates else None,
    } | {k: str(v) for k, v in vars(args).items()}
    args.json.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
