"""Can a from-scratch CUT3R learn the simplest correspondence there is?

Each sample is two views of a random-texture plane facing the camera at depth Z (1.5-4 m); the
second camera is translated along its x axis by s * Z / f metres, so that view 2 is exactly view 1
shifted by s pixels (|s| <= --max-shift, a multiple of --quantum; OpenCV axes, camera-to-world,
the first camera at the origin). Ground truth is exact (constant depth, the shared K), and the
only thing that tells s is the correspondence between the two views: a model that does not match
them can only predict a constant translation.

The model trains on fresh pairs with the official loss (:class:`gcut3r.train.loss.CUT3RLoss`,
AdamW, warm-up then cosine) and every ``--eval-every`` steps prints, on 64 fixed held-out pairs,
the correlation between its predicted t_x (view 2's pose head) and s, the share of pairs with
|s| >= 5 whose sign it gets right, and the spread of its t_x (a constant predictor: ~0).

    python benchmarks/shift_pairs.py --steps 2000
    python benchmarks/shift_pairs.py --preset wide --steps 1500
    python benchmarks/shift_pairs.py --quantum 16 --max-shift 32               # whole-token shifts
    python benchmarks/shift_pairs.py --quantum 16 --max-shift 32 --loss tx     # pose-only loss
    python benchmarks/shift_pairs.py --preset pairwise --quantum 16 --max-shift 32
    python benchmarks/shift_pairs.py --preset stacked_cnn                      # the control

docs/demo.md ("Why the base does not see camera motion") has the measured table.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import default_collate

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from datamodules.views import make_views  # noqa: E402

HEIGHT, WIDTH, FOCAL = 64, 96, 70.0


def pair(rng: np.random.Generator, max_shift: int, quantum: int, pad: int = 24) -> tuple[list[dict], int]:
    """Two views (:func:`datamodules.views.make_views`) of a textured plane and the shift s (px);
    the texture strip is ``max(pad, max_shift)`` pixels wider than a view on each side."""
    pad = max(pad, max_shift)
    size = (WIDTH + 2 * pad, HEIGHT)
    coarse = rng.uniform(0, 255, (HEIGHT // 4 + 1, size[0] // 4 + 1, 3)).astype(np.float32)
    texture = cv2.resize(coarse, size, interpolation=cv2.INTER_CUBIC) + rng.normal(0, 20, (HEIGHT, size[0], 3))
    texture = np.clip(texture, 0, 255).astype(np.uint8)
    s = int(rng.integers(-max_shift // quantum, max_shift // quantum + 1)) * quantum
    depth = float(rng.uniform(1.5, 4.0))
    images = np.stack([texture[:, pad : pad + WIDTH], texture[:, pad + s : pad + s + WIDTH]])
    c2w = np.stack([np.eye(4), np.eye(4)])
    c2w[1, 0, 3] = s * depth / FOCAL  # content moves left by s px when the camera moves right
    K = np.array([[FOCAL, 0, (WIDTH - 1) / 2], [0, FOCAL, (HEIGHT - 1) / 2], [0, 0, 1]])
    return make_views(images, np.full((2, HEIGHT, WIDTH), depth, np.float32), np.stack([K, K]), c2w), s


def batch(
    rng: np.random.Generator, size: int, max_shift: int, quantum: int, pad: int = 24
) -> tuple[list[dict], torch.Tensor]:
    """``size`` pairs as 2 batched views, and their shifts (size,)."""
    items = [pair(rng, max_shift, quantum, pad) for _ in range(size)]
    views = [default_collate([views[v] for views, _ in items]) for v in range(2)]
    return views, torch.tensor([s for _, s in items], dtype=torch.float32)


class PairwiseShift(torch.nn.Module):
    """A reference that is not CUT3R: view 2's tokens cross-attend to view 1's directly (as in
    DUSt3R's decoder; no recurrent state) and a pose token regresses t_x / Z (= s / f).

    Args:
        dim: Token width. depth: Encoder and decoder blocks each. heads: Attention heads.
        absolute: Also add a learned absolute position embedding to the patch tokens (CUT3R has
            RoPE only, whose positions reach the attention weights but never the values).
    """

    def __init__(self, dim: int = 32, depth: int = 3, heads: int = 2, absolute: bool = False) -> None:
        super().__init__()
        from gcut3r.layers.block import Block
        from gcut3r.layers.decoder_block import DecoderBlock
        from gcut3r.layers.patch_embed import PatchEmbed
        from gcut3r.layers.rope import RoPE2D

        rope = RoPE2D(100.0)
        self.embed = PatchEmbed(3, dim, 16)
        self.encoder = torch.nn.ModuleList(Block(dim, heads, rope=rope) for _ in range(depth))
        self.decoder = torch.nn.ModuleList(DecoderBlock(dim, heads, rope=rope) for _ in range(depth))
        self.pose_token = torch.nn.Parameter(torch.zeros(1, 1, dim))
        self.head = torch.nn.Linear(dim, 1)
        n = (HEIGHT // 16) * (WIDTH // 16)
        self.absolute = torch.nn.Parameter(torch.randn(1, n, dim) * 0.02) if absolute else None

    def forward(self, views: list[dict]) -> list[dict[str, torch.Tensor]]:
        """2 batched views -> [{}, {"camera_pose": (B, 7)}] with only t_x (= s / f) set."""
        feats = []
        for view in views:
            x, pos = self.embed(view["img"])
            if self.absolute is not None:
                x = x + self.absolute
            for blk in self.encoder:
                x = blk(x, pos)
            feats.append((x, pos))
        (x1, p1), (x2, p2) = feats
        b = x2.shape[0]
        x = torch.cat([self.pose_token.expand(b, -1, -1), x2], dim=1)
        xpos = torch.cat([torch.full((b, 1, 2), -1, dtype=p2.dtype), p2], dim=1)
        for blk in self.decoder:
            x = blk(x, x1, xpos, p1)
        pose = torch.zeros(b, 7)
        pose[:, 0] = self.head(x[:, 0])[:, 0]
        return [{}, {"camera_pose": pose}]


class StackedCNN(torch.nn.Module):
    """The control: a 3-layer CNN on the two images stacked as 6 channels, regressing t_x / Z
    (= s / f). Convolutions see both views at the same pixel, so the shift is local to them."""

    def __init__(self) -> None:
        super().__init__()
        nn = torch.nn
        self.net = nn.Sequential(
            nn.Conv2d(6, 32, 5, padding=2),
            nn.ReLU(),
            nn.Conv2d(32, 32, 5, padding=2, stride=2),
            nn.ReLU(),
            nn.Conv2d(32, 64, 5, padding=2, stride=2),
            nn.ReLU(),
            nn.AdaptiveAvgPool2d(1),
            nn.Flatten(),
            nn.Linear(64, 1),
        )

    def forward(self, views: list[dict]) -> list[dict[str, torch.Tensor]]:
        """2 batched views -> [{}, {"camera_pose": (B, 7)}] with only t_x (= s / f) set."""
        out = self.net(torch.cat([views[0]["img"], views[1]["img"]], dim=1))[:, 0]
        return [{}, {"camera_pose": torch.nn.functional.pad(out[:, None], (0, 6))}]


def build(preset: str) -> torch.nn.Module:
    """A model by name: ``tiny_stateS`` the tiny CUT3R with S state tokens; ``wide`` the
    diagnosis' 8-px-patch, 64-wide-decoder, 64-state-token tiny; ``pairwise`` /
    ``pairwise_absolute`` :class:`PairwiseShift` (without / with absolute positions);
    ``stacked_cnn`` :class:`StackedCNN`; anything else a registered model preset."""
    from gcut3r.backbone.config import get_preset
    from gcut3r.backbone.factory import create_model
    from gcut3r.backbone.model import CUT3R

    if preset.startswith("tiny_state"):  # the tiny CUT3R with another number of state tokens
        return CUT3R(dataclasses.replace(get_preset("cut3r_tiny_dpt"), state_size=int(preset[len("tiny_state") :])))
    if preset == "stacked_cnn":
        return StackedCNN()
    if preset in ("pairwise", "pairwise_absolute"):
        return PairwiseShift(absolute=preset == "pairwise_absolute")
    if preset == "wide":
        sys.path.insert(0, str(REPO / "benchmarks"))
        from demo_base_diagnosis import WIDE

        return CUT3R(dataclasses.replace(get_preset("cut3r_tiny_dpt"), **WIDE))
    return create_model(preset)


@torch.no_grad()
def evaluate(model: torch.nn.Module, held_out: list[tuple[list[dict], torch.Tensor]]) -> dict[str, float]:
    """Correlation of view 2's predicted t_x with the shift, sign agreement (|s| >= 5), std of t_x."""
    model.eval()
    tx = torch.cat([model(views)[1]["camera_pose"][:, 0] for views, _ in held_out])
    shift = torch.cat([s for _, s in held_out])
    model.train()
    big = shift.abs() >= 5
    corr = float(torch.corrcoef(torch.stack([tx, shift]))[0, 1]) if float(tx.std()) > 0 else 0.0
    return {
        "corr": corr,
        "sign": float(((tx[big] > 0) == (shift[big] > 0)).float().mean()),
        "std": float(tx.std()),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--preset", default="cut3r_tiny_dpt", help="a model preset, 'wide', 'pairwise' or 'pairwise_absolute'"
    )
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--batch", type=int, default=8, help="pairs per step")
    p.add_argument("--max-shift", type=int, default=20, help="largest |s| in pixels")
    p.add_argument("--quantum", type=int, default=1, help="shifts are multiples of this (16: whole tokens)")
    p.add_argument("--pad", type=int, default=24, help="texture margin beyond a view, pixels (>= max shift)")
    p.add_argument(
        "--loss",
        choices=("official", "tx"),
        default="official",
        help="CUT3R models: the official loss, or only an L1 on view 2's t_x against s / f (the references' loss)",
    )
    p.add_argument("--pose-weight", type=float, default=1.0, help="the official loss' pose weight")
    p.add_argument("--eval-every", type=int, default=250)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    from gcut3r.train.loss import CUT3RLoss, LossConfig

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    model = build(args.preset).train()
    criterion = CUT3RLoss(LossConfig(pose_weight=args.pose_weight))
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=0.05, betas=(0.9, 0.95))
    warmup = min(100, max(1, args.steps // 10))

    def factor(k: int) -> float:
        progress = min(k, args.steps) / max(1, args.steps)
        return min(1.0, (k + 1) / warmup) * (0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * progress)))

    sched = torch.optim.lr_scheduler.LambdaLR(opt, factor)
    held_out = [batch(np.random.default_rng(10_000 + i), 8, args.max_shift, args.quantum, args.pad) for i in range(8)]
    rng = np.random.default_rng(args.seed)
    print("| step | corr(t_x, shift) | sign right (abs(s) >= 5) | std of t_x | seconds |\n|--:|--:|--:|--:|--:|")
    t0 = time.perf_counter()
    for step in range(args.steps + 1):
        if step % args.eval_every == 0 or step == args.steps:
            m = evaluate(model, held_out)
            print(f"| {step} | {m['corr']:+.3f} | {m['sign']:.2f} | {m['std']:.4f} | {time.perf_counter() - t0:.0f} |")
        if step == args.steps:
            break
        views, shift = batch(rng, args.batch, args.max_shift, args.quantum, args.pad)
        if args.loss == "tx" or isinstance(model, (PairwiseShift, StackedCNN)):  # t_x / Z = s / f only
            loss = (model(views)[1]["camera_pose"][:, 0] - shift / FOCAL).abs().mean()
        else:
            loss, _ = criterion(views, model(views))
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()


if __name__ == "__main__":
    main()
