"""Does the demo's fine-tune use its priors? The demo pipeline, run on validation clips.

Each variant is ``gcut3r demo`` (recipes/demo.yaml, seed 0) with some overrides, but its table
is computed on 32 clips of split ``val`` / seed 1 (8 frames, 64x96) instead of the demo's test
scenes, so that what is chosen from it is never chosen on the scenes the demo reports. It prints
per prior combination: mean L2, scale-free L2, ATE (m) and the rotation error (deg).

    python benchmarks/demo_prior_use.py --variants demo pose_only_exact
    python benchmarks/demo_prior_use.py --variants pose_only_exact --max-steps 800

``rescaled_base`` starts from the shipped base with its pose head's raw quaternion rescaled to
unit norm (:mod:`gcut3r.backbone.heads.quaternion_norm`; the same outputs). docs/demo.md
("Why the fine-tune does not use pose priors") has the measured table.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

POSE_ROTATION = (
    "--model.init_args.guidance.modality_args={intrinsics: {ray_mode: paper}, "
    "pose: {rotation: canonical_rays}, depth: {scale: log, max_depth: 100.0}}"
)
POSE_ONLY_EXACT = ("--model.init_args.priors.probabilities={pose: 1.0}", "--model.init_args.priors.simulate=false")

#: name -> (extra recipe files, extra fit arguments, start from the rescaled base)
VARIANTS: dict[str, tuple[tuple[str, ...], tuple[str, ...], bool]] = {
    "demo": ((), (), False),
    "pose_token": (("recipes/ablations/demo_streams_pose_token.yaml",), (), False),
    "pose_only_exact": ((), POSE_ONLY_EXACT, False),
    "pose_rotation": ((), (POSE_ROTATION,), False),
    "rescaled_base": ((), (), True),
    "rescaled_base_pose_rotation": ((), (POSE_ROTATION,), True),
}


def _rescaled_base(out: Path) -> Path:
    """The shipped base with its raw quaternion rescaled to mean norm 1 on the validation clips."""
    import torch

    from gcut3r.backbone.heads.quaternion_norm import last_pose_layer, raw_quaternion_norm, rescale_quaternion
    from gcut3r.checkpoint import load_model, save_model
    from workflows.demo.base import held_out_loader, recipe_init_checkpoint, resolve_checkpoint
    from workflows.demo.pipeline import DEFAULT_RECIPE

    path = out / "base_unit_quaternion.pth"
    if path.is_file():
        return path
    model = load_model(resolve_checkpoint(recipe_init_checkpoint([DEFAULT_RECIPE]))).eval()
    norms = []
    hook = last_pose_layer(model).register_forward_hook(lambda m, i, o: norms.append(raw_quaternion_norm(o)))
    with torch.no_grad():
        for batch in held_out_loader(out / "shards" / "val"):
            model(batch.views)
    hook.remove()
    rescale_quaternion(last_pose_layer(model), 1.0 / float(torch.cat(norms).mean()))
    save_model(model, path)
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variants", nargs="+", choices=sorted(VARIANTS), default=["demo"])
    p.add_argument("--max-steps", type=int, help="override the recipe's 200 steps")
    p.add_argument("--out", type=Path, default=Path("runs/demo_prior_use"))
    p.add_argument("--train-clips", type=int, default=256, help="training clips (the demo's 256)")
    p.add_argument("--val-clips", type=int, default=32, help="validation clips (split val, seed 1)")
    args = p.parse_args()

    import workflows.demo.pipeline as pipeline
    from datamodules.synthetic.shards import write_synthetic_shards

    shards = {"train": args.out / "shards" / "train", "test": args.out / "shards" / "val"}
    for split, clips, seed in (("train", args.train_clips, 0), ("val", args.val_clips, 1)):
        target = args.out / "shards" / split
        if not (target / "index.json").is_file():
            write_synthetic_shards(target, clips, split=split, seed=seed, frames=8, progress=False)
    pipeline.make_shards = lambda options: shards  # the table of validation clips, not the test scenes
    for name in args.variants:
        configs, fit_args, rescaled = VARIANTS[name]
        extra = list(fit_args)
        if rescaled:
            extra.append(f"--model.init_args.init_checkpoint={_rescaled_base(args.out)}")
        options = pipeline.DemoOptions(
            out=args.out / name,
            configs=[pipeline.DEFAULT_RECIPE, *(REPO / c for c in configs)],
            max_steps=args.max_steps,
            fit_args=extra,
            progress=False,
        )
        rows = pipeline.run_demo(options)
        print(f"\n{name}: validation clips (split val, seed 1)\n")
        print("| priors | mean L2 | scale-free L2 | ATE (m) | rotation error (deg) |\n|---|--:|--:|--:|--:|")
        for r in rows:
            label = f"{r.model}: {r.key}" if r.model else r.key
            print(f"| {label} | {r.mean_l2:.3f} | {r.l2_scale_free:.3f} | {r.ate:.4f} | {r.rot_err_deg:.2f} |")


if __name__ == "__main__":
    main()
