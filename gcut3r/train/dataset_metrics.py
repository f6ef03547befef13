"""Validation metrics per dataset: the paper's Table 3 reports L2/1..4 separately for Waymo and
ScanNet++ while a validation run streams both in one mix.

Per-sample values (B,) are summed per (dataset, prior combination, metric) on each rank; at the end
of the run the sums are added over ranks (the key sets may differ between ranks: every rank first
learns the union, so the collective calls match) and logged as
``{stage}/{dataset}/{combination}/{metric}`` means over samples.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence

import torch
import torch.distributed as dist
from torch import Tensor

#: The metrics kept per dataset (:func:`gcut3r.train.metrics.sequence_metrics` names; ``/i`` per view).
PER_DATASET = ("L2", "L2m")


class DatasetMetrics:
    """Running per-dataset sums of per-sample metrics."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = defaultdict(float)
        self.counts: dict[str, float] = defaultdict(float)

    def add(self, datasets: Sequence[str], combination: str, metrics: Mapping[str, Tensor]) -> None:
        """Add one batch: ``datasets`` names each of the B samples; ``metrics`` {name: (B,)}."""
        for name, value in metrics.items():
            if name.split("/")[0] not in PER_DATASET:
                continue
            values = value.detach().float().cpu().tolist()
            for dataset, x in zip(datasets, values, strict=True):
                self.sums[f"{dataset}/{combination}/{name}"] += x
                self.counts[f"{dataset}/{combination}/{name}"] += 1.0

    def reduce(self, device: torch.device) -> dict[str, float]:
        """Means over every rank's samples: {``dataset/combination/metric``: mean}; collective
        when a process group runs (every rank must call it)."""
        keys = sorted(self.sums)
        if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
            gathered: list[list[str] | None] = [None] * dist.get_world_size()
            dist.all_gather_object(gathered, keys)
            keys = sorted({k for part in gathered for k in (part or [])})
        if not keys:
            return {}
        table = torch.tensor([[self.sums.get(k, 0.0), self.counts.get(k, 0.0)] for k in keys], dtype=torch.float64)
        if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
            table = table.to(device)
            dist.all_reduce(table)
            table = table.cpu()
        return {k: float(s / c) for k, (s, c) in zip(keys, table.tolist(), strict=True) if c > 0}

    def clear(self) -> None:
        self.sums.clear()
        self.counts.clear()
