"""Why the demo's tiny base does not see camera motion: short from-scratch trainings of the base
(``recipes/demo.yaml`` + ``recipes/demo_base.yaml``) that change one factor at a time, validated on
synthetic clips of *other seeds* than the demo's 32 held-out test scenes (split ``val``, seed 1).

    python benchmarks/demo_base_diagnosis.py                                  # every variant, 1000 steps
    python benchmarks/demo_base_diagnosis.py --variants tiny pose_weight_10 --steps 500
    python benchmarks/demo_base_diagnosis.py --probe workflows/demo/assets/cut3r_tiny_base.pth
    python benchmarks/demo_base_diagnosis.py --probe CKPT --probe-train      # on 32 of the training clips

Each variant is one ``gcut3r fit`` process (``OMP_NUM_THREADS=1``) under ``--out/<variant>``; a
finished run's ``metrics.csv`` is reused. Printed: the validation rotation error (degrees, views
2..4 against view 1) and the validation point-map L2 at every validation step, and the training
throughput, and the probe below of each run's last weights. The cosine schedule ends at ``--steps``, so runs of different lengths are not
directly comparable: compare variants at the same ``--steps``.

``--probe CKPT`` asks where a trained base loses the camera motion, on the same validation clips:
the rotation error of its pose head and of the rotation that aligns each view's own point map
with its point map in the first camera's frame (Procrustes), against the ground-truth rotations
(what a "no motion" predictor scores), and how much view i's outputs change when view 1 is replaced
by another sequence's first view (0 = view i ignores the others); and the same for views 2..V
given only by their ray maps (queries answered from the state: their L2, and how much view 2's
answer depends on view 1).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]


@dataclasses.dataclass(frozen=True)
class Variant:
    """One factor changed from the base recipe.

    Args:
        preset: Fields of ``cut3r_tiny_dpt`` replaced (the architecture).
        fit_args: Extra ``gcut3r fit`` arguments (loss, optimiser).
        dataset_keys: Extra keys of the training dataset's entry (view sampling), e.g. ``", max_stride: 1"``.
        scene: ``SceneConfig`` fields replaced when rendering this variant's own training clips
            (the camera motion); empty = the shared training clips. Validation clips never change.
        train_clips: Train on only the first this many training clips (the data size; None = all).
        init_from: Start from the last weights of this variant's run of the same length (a
            curriculum; None = random weights).
    """

    preset: dict[str, Any] = dataclasses.field(default_factory=dict)
    fit_args: tuple[str, ...] = ()
    dataset_keys: str = ""
    scene: dict[str, Any] = dataclasses.field(default_factory=dict)
    train_clips: int | None = None
    init_from: str | None = None


#: 8-pixel patches (96 tokens at 64 x 96 instead of 24), a 64-wide decoder with 4 heads, 64 state
#: tokens; the linear head (the DPT head of the tiny preset is built for 16-pixel patches)
WIDE: dict[str, Any] = dict(
    head_type="linear", patch_size=8, dec_embed_dim=64, dec_num_heads=4, state_dec_num_heads=4, state_size=64
)

VARIANTS: dict[str, Variant] = {
    "tiny": Variant(),
    "patch8_dec64_state64": Variant(preset=WIDE),
    "pose_weight_10": Variant(fit_args=("--model.init_args.loss.pose_weight=10",)),
    # the weight at which benchmarks/shift_pairs.py's tiny CUT3R learns whole-token shifts
    "pose_weight_100": Variant(fit_args=("--model.init_args.loss.pose_weight=100",)),
    "pose_weight_100_patch8_dec64_state64": Variant(preset=WIDE, fit_args=("--model.init_args.loss.pose_weight=100",)),
    "lr_1e-3": Variant(fit_args=("--model.init_args.optim.lr=1e-3",)),
    "stride_1": Variant(dataset_keys=", max_stride: 1"),
    # a third of the camera displacement per frame (and so of the rotation between views)
    "motion_third": Variant(scene=dict(step_fraction=0.08 / 3)),
    # cameras that also pan (up to 10 degrees per frame), so a rotation shifts the whole image
    "pan_10": Variant(scene=dict(pan_deg=10.0)),
    # cameras that only turn (no displacement): the relative pose is an image shift
    "pan_only": Variant(scene=dict(step_fraction=0.0, pan_deg=10.0)),
    # the data size: 64 of the 2048 clips
    "clips_64": Variant(train_clips=64),
    # 8 clips, lr 1e-3, no augmentation: memorised through the cross-view path
    "memorise_8": Variant(
        train_clips=8,
        fit_args=(
            "--model.init_args.optim.lr=1e-3",
            "--data.init_args.aug_crop=0",
            "--data.init_args.color_jitter=false",
        ),
    ),
    # a curriculum: the 8-clip run, whose poses depend on view 1, continued on all clips
    "after_memorise_8": Variant(init_from="memorise_8"),
    # the official loaders' ray-map views: 15 % of views 2..V are queries answered from the state
    "ray_maps": Variant(fit_args=("--data.init_args.ray_map_views=[0.8, 0.15, 0.05]",)),
    "ray_maps_40": Variant(fit_args=("--data.init_args.ray_map_views=[0.5, 0.4, 0.1]",)),
    "ray_maps_40_patch8_dec64_state64": Variant(
        preset=WIDE, fit_args=("--data.init_args.ray_map_views=[0.5, 0.4, 0.1]",)
    ),
    "no_weight_decay": Variant(fit_args=("--model.init_args.optim.weight_decay=0",)),
    # the simplest cross-view problem: pairs of consecutive frames
    "views_2_stride_1": Variant(fit_args=("--data.init_args.num_views=2",), dataset_keys=", max_stride: 1"),
    # the easiest relative pose there is: pairs of views of a camera that only turns (an image
    # shift), no crop augmentation, lr 1e-3 (as memorise_8), long (--steps 4000)
    "pan_only_pairs": Variant(
        scene=dict(step_fraction=0.0, pan_deg=10.0),
        fit_args=("--data.init_args.num_views=2", "--data.init_args.aug_crop=0", "--model.init_args.optim.lr=1e-3"),
    ),
    # the pose head's raw quaternion kept near unit norm (output-preserving rescale after each step)
    "quaternion_norm": Variant(fit_args=("--model.init_args.quaternion_norm_max=2",)),
}


def _train_shards(variant: str, shards: Path) -> Path:
    """The training shards of ``variant``: the shared ones, or its own clips if it changes the scenes."""
    v = VARIANTS[variant]
    return shards / ("train" if not (v.scene or v.train_clips) else f"train_{variant}")


def _fit(variant: str, out: Path, shards: Path, steps: int) -> None:
    """In this process: register the variant's preset and run ``gcut3r fit`` on it."""
    from gcut3r.backbone.config import CUT3RConfig, get_preset, register_preset
    from workflows.cli import main

    v = VARIANTS[variant]
    name = "diagnosis_" + variant.replace("-", "_").replace(".", "_")

    def preset() -> CUT3RConfig:
        return dataclasses.replace(get_preset("cut3r_tiny_dpt"), **v.preset)

    preset.__name__ = name
    register_preset(preset)
    init = []
    if v.init_from:
        weights = out.parent / f"{v.init_from}_{steps}" / "init.pth"
        if not weights.is_file():
            source = weights.parent / "checkpoints" / "last.ckpt"
            subprocess.run([sys.executable, "-m", "workflows.cli", "export", str(source), str(weights)], check=True)
        init = [f"--model.init_args.init_checkpoint={weights}"]
    args = [
        "fit",
        "--config",
        str(REPO / "recipes/demo.yaml"),
        "--config",
        str(REPO / "recipes/demo_base.yaml"),
        f"--model.init_args.preset={name}",
        f"--trainer.max_steps={steps}",
        f"--trainer.val_check_interval={min(250, steps)}",
        f"--trainer.default_root_dir={out}",
        f"--data.init_args.datasets=[{{name: synthetic, urls: {_train_shards(variant, shards)}{v.dataset_keys}}}]",
        f"--data.init_args.val_datasets=[{{name: synthetic_val, urls: {shards / 'val'}}}]",
        f"--data.init_args.test_datasets=[{{name: synthetic_val, urls: {shards / 'val'}}}]",
        "--trainer.enable_progress_bar=false",
        *init,
        *v.fit_args,
    ]
    sys.exit(main(args))


def _curve(out: Path) -> tuple[list[tuple[int, float, float]], float | None]:
    """[(step, val rotation error in degrees, val L2)] and the last logged views/s of a run."""
    files = sorted(out.glob("csv/version_*/metrics.csv"))
    if not files:
        return [], None
    rows = list(csv.DictReader(files[-1].open()))
    curve = [
        (int(r["step"]) + 1, float(r["val/none/rot_err_deg"]), float(r["val/none/L2"]))
        for r in rows
        if r.get("val/none/rot_err_deg")
    ]
    speeds = [float(r["train/views_per_s"]) for r in rows if r.get("train/views_per_s")]
    return curve, (speeds[-1] if speeds else None)


def _as_query(view: dict[str, Any], first: dict[str, Any]) -> dict[str, Any]:
    """``view`` (batched) given by its ray map relative to ``first`` instead of its image."""
    from gcut3r.geometry import ray_map

    h, w = view["img"].shape[-2:]
    rel = torch.linalg.inv(first["camera_pose"].double()) @ view["camera_pose"].double()
    rays = ray_map(view["camera_intrinsics"].double(), rel, h, w).float()
    n = rays.shape[0]
    return {
        **view,
        "ray_map": rays,
        "img_mask": torch.zeros(n, dtype=torch.bool),
        "ray_mask": torch.ones(n, dtype=torch.bool),
    }


@torch.no_grad()
def probe(checkpoint: Path, shards: Path, show: bool = True) -> tuple[dict[str, float], dict[str, float]]:
    """Where a plain CUT3R loses the camera motion (see the module docstring): the mean rotation
    errors (degrees) and the mean relative changes when view 1 is swapped, printed if ``show``."""
    from gcut3r.backbone.pose_encoding import pose_encoding_to_c2w
    from gcut3r.checkpoint import load_model
    from gcut3r.eval.metrics.pose import umeyama
    from gcut3r.geometry import rotation_angle_deg_np
    from gcut3r.train.metrics import sequence_metrics
    from workflows.demo.base import held_out_loader

    torch.set_num_threads(1)
    model = load_model(checkpoint).eval()
    errors: dict[str, list[float]] = {"ground-truth rotation (no-motion error)": [], "pose head": [], "point maps": []}
    change: dict[str, list[float]] = {}
    for batch in held_out_loader(shards):
        views = batch.views
        if not views:
            continue
        preds = model(views)
        in0 = torch.linalg.inv(views[0]["camera_pose"].double())
        for i in range(1, len(views)):
            gt = (in0 @ views[i]["camera_pose"].double()).numpy()[:, :3, :3]
            head = pose_encoding_to_c2w(preds[i]["camera_pose"].double()).numpy()[:, :3, :3]
            own = preds[i]["pts3d_in_self_view"].double().numpy()
            first = preds[i]["pts3d_in_other_view"].double().numpy()
            valid = views[i]["valid_mask"].bool().numpy()
            for b in range(gt.shape[0]):
                errors["ground-truth rotation (no-motion error)"].append(float(rotation_angle_deg_np(gt[b])))
                errors["pose head"].append(float(rotation_angle_deg_np(head[b].T @ gt[b])))
                r, _, _ = umeyama(own[b][valid[b]], first[b][valid[b]])
                errors["point maps"].append(float(rotation_angle_deg_np(r.T @ gt[b])))
        n = views[0]["img"].shape[0]
        other = {
            k: torch.roll(v, 1, 0) if torch.is_tensor(v) and v.shape[:1] == (n,) else v for k, v in views[0].items()
        }
        swapped = model([other, *views[1:]])
        for i in range(1, len(views)):
            for key in ("pts3d_in_other_view", "camera_pose"):
                x, y = preds[i][key], swapped[i][key]
                change.setdefault(f"view {i + 1} {key}", []).append(float((x - y).norm() / x.norm()))
        # ray-map queries: views 2..V given only by their ray maps, answered from the state
        queries = [views[0], *(_as_query(v, views[0]) for v in views[1:])]
        answered = model(queries)
        swapped_queries = model([other, *queries[1:]])
        for name, out in (("image views", preds), ("ray-map queries", answered)):
            l2 = sequence_metrics(views, out)["L2"]
            change.setdefault(f"L2 of views 1..V, {name}", []).append(float(l2.mean()))
        x, y = answered[1]["pts3d_in_other_view"], swapped_queries[1]["pts3d_in_other_view"]
        change.setdefault("view 2 pts3d_in_other_view, as a ray-map query", []).append(float((x - y).norm() / x.norm()))
    means = {k: float(np.mean(v)) for k, v in errors.items()}, {k: float(np.mean(v)) for k, v in change.items()}
    if not show:
        return means
    print("\n| rotation of views 2..V vs view 1 | mean (deg) | median | 90th pct |\n|---|--:|--:|--:|")
    for name, values in errors.items():
        v = np.array(values)
        print(f"| {name} | {v.mean():.2f} | {np.median(v):.2f} | {np.percentile(v, 90):.2f} |")
    print("\n| output, view 1 replaced by another scene's (L2 rows: the L2 itself) | relative change |\n|---|--:|")
    for name, values in change.items():
        print(f"| {name} | {np.mean(values):.4f} |")
    return means


def _val_shards(variant: str, shards: Path) -> Path:
    """Validation clips with the camera paths of ``variant`` (for ``--probe-on``; training
    always validates on the shared ones)."""
    return shards / ("val" if not VARIANTS[variant].scene else f"val_{variant}")


def _shards(shards: Path, train_clips: int | None, val_clips: int, variants: list[str]) -> None:
    """Render the training clips (split train, seed 0: those of recipes/demo_base.yaml), those of
    variants that change the scenes (same seeds, other camera paths) and the validation clips
    (split val, seed 1) once; ``train_clips`` None: the validation clips only."""
    from datamodules.synthetic.shards import write_synthetic_shards

    for variant in ["tiny", *variants]:
        out = _train_shards(variant, shards)
        if train_clips and not (out / "index.json").is_file():
            v = VARIANTS[variant]
            write_synthetic_shards(out, v.train_clips or train_clips, workers=2, progress=False, **v.scene)
    for variant in ["tiny", *variants]:
        out = _val_shards(variant, shards)
        if not (out / "index.json").is_file():
            write_synthetic_shards(out, val_clips, split="val", seed=1, progress=False, **VARIANTS[variant].scene)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variants", nargs="+", choices=sorted(VARIANTS), default=list(VARIANTS))
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--out", type=Path, default=Path("runs/demo_base_diagnosis"))
    p.add_argument("--train-clips", type=int, default=2048, help="training clips rendered (the base's 2048)")
    p.add_argument("--val-clips", type=int, default=32, help="validation clips rendered (split val, seed 1)")
    p.add_argument("--probe", type=Path, help="a plain CUT3R checkpoint to probe instead of training")
    p.add_argument(
        "--probe-on", choices=sorted(VARIANTS), default="tiny", help="probe on the validation clips of this variant"
    )
    p.add_argument(
        "--probe-train",
        action="store_true",
        help="probe on the first --val-clips training clips instead (seen in training: memorised or not)",
    )
    p.add_argument("--fit", choices=sorted(VARIANTS), help=argparse.SUPPRESS)  # the child process
    args = p.parse_args()
    args.out = args.out.resolve()
    shards = args.out / "shards"
    if args.fit:
        _fit(args.fit, args.out / f"{args.fit}_{args.steps}", shards, args.steps)
    if args.probe and args.probe_train:
        seen = shards / f"seen_{args.probe_on}"
        if not (seen / "index.json").is_file():
            from datamodules.synthetic.shards import write_synthetic_shards

            write_synthetic_shards(seen, args.val_clips, progress=False, **VARIANTS[args.probe_on].scene)
        probe(args.probe, seen)
        return
    if args.probe:
        _shards(shards, None, args.val_clips, [args.probe_on])
        probe(args.probe, _val_shards(args.probe_on, shards))
        return
    _shards(shards, args.train_clips, args.val_clips, args.variants)
    for variant in args.variants:
        out = args.out / f"{variant}_{args.steps}"
        if not _curve(out)[0] or _curve(out)[0][-1][0] < args.steps:
            cmd = [sys.executable, __file__, "--fit", variant, "--steps", str(args.steps), "--out", str(args.out)]
            subprocess.run(cmd, check=True, env={**os.environ, "OMP_NUM_THREADS": "1"}, cwd=REPO)
    head = "| variant | steps | val rotation error (deg) | val L2 | probe: pose head (deg) | view 2 pose change | views/s |"
    print(f"\n{head}\n|---|--:|---|---|--:|--:|--:|")
    still = None
    for variant in args.variants:
        out = args.out / f"{variant}_{args.steps}"
        curve, speed = _curve(out)
        rot = " / ".join(f"{r:.2f}" for _, r, _ in curve)
        l2 = " / ".join(f"{x:.3f}" for _, _, x in curve)
        errors, change = probe(out / "checkpoints" / "last.ckpt", shards / "val", show=False)
        still = errors["ground-truth rotation (no-motion error)"]
        cells = f"{errors['pose head']:.2f} | {change['view 2 camera_pose']:.4f}"
        print(f"| {variant} | {' / '.join(str(s) for s, _, _ in curve)} | {rot} | {l2} | {cells} | {speed or 0:.1f} |")
    print(f"\nno-motion rotation error of the validation clips: {still:.2f} deg")


if __name__ == "__main__":
    main()
