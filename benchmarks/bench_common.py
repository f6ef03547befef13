"""What several benchmarks build the same way."""

from __future__ import annotations

import gcut3r
from gcut3r.backbone.config import CUT3RConfig
from modalities import PAPER


def guidance_for(config: CUT3RConfig) -> gcut3r.GuidanceConfig:
    """The paper's guidance (three priors, 4-block 768-d prior ViTs, 5 taps) for the official
    presets; for the tiny backbone (3 decoder blocks), the same priors with a guidance that fits it
    (2 heads, 3 prior blocks, taps 0-3)."""
    if config.dec_depth >= 4:
        return gcut3r.GuidanceConfig(PAPER)
    return gcut3r.GuidanceConfig(PAPER, num_heads=2, encoder_depth=3, taps=(0, 1, 2, 3))
