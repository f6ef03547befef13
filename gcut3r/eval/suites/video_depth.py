"""Video depth (Abs Rel, delta < 1.25) with metric, scale and / or scale & shift alignment, the
official protocol: images resized (not cropped) to the model size, predicted depth (z of
``pts3d_in_self_view``, float32) resized bicubically to the GT size, the GT in its official reader's
dtype, one alignment per sequence with the official numerics (:mod:`gcut3r.eval.metrics.depth`),
sequence metrics averaged weighted by valid pixels. Benchmarks: Bonn and ScanNet by default; the
official protocol uses Sintel, Bonn and KITTI (:mod:`gcut3r.eval.protocols`).
"""

from __future__ import annotations

from collections.abc import Sequence as Seq

import cv2
import numpy as np

from gcut3r.errors import ConfigError
from gcut3r.eval.benchmarks.base import Sequence
from gcut3r.eval.inputs import SequenceInputs, SkipSequence
from gcut3r.eval.metrics.depth import ALIGNMENTS, Alignment, sequence_depth_metrics
from gcut3r.eval.suites.base import Metric, Suite

SHORT = {"metric": "metric", "scale": "scale", "scale&shift": "s&s"}


class VideoDepth(Suite):
    name = "video_depth"
    datasets = ("bonn", "scannet")
    resize = "stretch"

    def __init__(self, alignments: tuple[Alignment, ...] = ALIGNMENTS, device: str | None = None) -> None:
        """``alignments``: those computed and reported, in column order; ``device``: where the
        metrics run (None: the GPU when there is one, as the official evaluation)."""
        bad = [a for a in alignments if a not in ALIGNMENTS]
        if bad or not alignments:
            raise ConfigError(f"video_depth alignments {list(alignments)}: choose from {', '.join(ALIGNMENTS)}")
        self.alignments, self.device = tuple(alignments), device
        self.metrics = tuple(
            m
            for a in self.alignments
            for m in (
                Metric(f"{SHORT[a]}/abs_rel", f"AbsRel ({SHORT[a]})"),
                Metric(f"{SHORT[a]}/delta_1.25", f"δ<1.25 ({SHORT[a]})", lower_is_better=False),
            )
        )

    def evaluate_sequence(
        self, seq: Sequence, inputs: SequenceInputs, outputs: list[dict[str, np.ndarray]]
    ) -> dict[str, float]:
        gts, preds = [], []
        for i, o in enumerate(outputs):
            g = seq.depth(i)
            if g is None:
                raise SkipSequence(f"{seq.dataset}/{seq.name} frame {i} has no GT depth")
            z = o["pts3d_in_self_view"][..., 2].astype(np.float32)
            preds.append(cv2.resize(z, (g.shape[1], g.shape[0]), interpolation=cv2.INTER_CUBIC))
            gts.append(g)
        row: dict[str, float] = {}
        for a in self.alignments:
            m = sequence_depth_metrics(
                preds, gts, a, max_depth=seq.max_depth, post_clip=seq.post_clip, device=self.device
            )
            for k, v in m.items():
                row[f"{SHORT[a]}/{k}"] = v
        row["_valid_pixels"] = row[f"{SHORT[self.alignments[0]]}/valid_pixels"]
        return row

    def aggregate(self, rows: Seq[dict[str, float]]) -> dict[str, float]:
        w = np.array([r["_valid_pixels"] for r in rows])
        keys = [k for k in rows[0] if not k.startswith("_") and not k.endswith(("valid_pixels", "/scale", "/shift"))]
        return {k: float(np.sum(w * np.array([r[k] for r in rows])) / w.sum()) for k in keys}
