"""Learning-rate sweep of the demo's fine-tune: does the no-prior row stay at the base CUT3R, and
what do the priors buy, per learning rate of the backbone and multiplier of the guidance's?

    python benchmarks/demo_lr_sweep.py                       # lr 1e-4, 3e-4, 1e-3 x guidance scale 1; seed 0
    python benchmarks/demo_lr_sweep.py --lrs 1e-4 3e-4 --scales 1 10 30 --steps 200

Each (lr, scale, seed) is one ``gcut3r demo`` run (its own process and output folder under ``--out``;
a finished run's ``results.json`` is reused). Printed per run: the base CUT3R's mean L2 and ATE on
the held-out scenes, the fine-tuned model's no-prior row (drift against the base, %), its
all-priors row (change against the base, %) and the same for ATE. JSON: ``--out/sweep.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path


def run(out: Path, lr: float, scale: float, seed: int, steps: int | None) -> dict:
    results = out / "results.json"
    if not results.is_file():
        cmd = [sys.executable, "-m", "workflows.cli", "demo", "--out", str(out), "--seed", str(seed), "--no-progress"]
        if steps is not None:
            cmd += ["--max-steps", str(steps)]
        cmd += ["--", f"--model.init_args.optim.lr={lr}", f"--model.init_args.optim.guidance_lr_scale={scale}"]
        print("+", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    return json.loads(results.read_text())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--lrs", type=float, nargs="+", default=[1e-4, 3e-4, 1e-3])
    p.add_argument("--scales", type=float, nargs="+", default=[1.0], help="optim.guidance_lr_scale values")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--steps", type=int, default=None, help="fine-tuning steps (default: the recipe's)")
    p.add_argument("--out", type=Path, default=Path("runs/demo_lr_sweep"))
    args = p.parse_args()
    rows = []
    for lr, scale, seed in ((a, b, c) for a in args.lrs for b in args.scales for c in args.seeds):
        data = run(args.out / f"lr{lr:g}_g{scale:g}_seed{seed}", lr, scale, seed, args.steps)
        by = {(r["model"], r["combination"]): r for r in data["results"]}
        base = by["base CUT3R", "none"]
        none = by["trained", "none"]
        best = data["results"][-1]
        rows.append(
            {
                "lr": lr,
                "guidance_lr_scale": scale,
                "seed": seed,
                "steps": data["meta"]["steps"],
                "base_L2": base["L2_mean"],
                "none_L2": none["L2_mean"],
                "all_L2": best["L2_mean"],
                "base_ATE": base["ATE_m"],
                "none_ATE": none["ATE_m"],
                "all_ATE": best["ATE_m"],
            }
        )
    print(
        "\n| lr | seed | steps | base L2 | no priors: L2 (vs base) | all priors: L2 (vs base) | ATE m: base / none / all |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        drift = 100 * (r["none_L2"] / r["base_L2"] - 1)
        gain = 100 * (r["all_L2"] / r["base_L2"] - 1)
        print(
            f"| {r['lr']:g} | {r['guidance_lr_scale']:g} | {r['seed']} | {r['steps']} | {r['base_L2']:.3f} | {r['none_L2']:.3f} ({drift:+.1f} %) | "
            f"{r['all_L2']:.3f} ({gain:+.1f} %) | {r['base_ATE']:.3f} / {r['none_ATE']:.3f} / {r['all_ATE']:.3f} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sweep.json").write_text(json.dumps(rows, indent=1) + "\n")
    print(f"\nwrote {args.out / 'sweep.json'}")


if __name__ == "__main__":
    main()
