"""Procedural scenes written as shards (the embedded default data of the demo and the tests)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from datamodules.convert import convert_clips
from datamodules.converters.base import ClipRef, Converter
from datamodules.shards.format import ClipData
from datamodules.synthetic.scenes import SceneConfig, render_clip


class SyntheticScenes(Converter):
    """A "converter" whose clips are rendered procedurally (see ``scenes.py``).

    Args:
        num_clips: Clips to render.
        frames: Frames per clip (views are sampled from them).
        height, width: Image size.
        seed: Clip i uses seed ``seed * 1_000_003 + i``.
        split: Name written in the shard files.
    """

    name = "synthetic"
    is_metric = True
    is_video = True
    max_interval = 2
    reads_files = False

    def __init__(
        self,
        num_clips: int,
        frames: int = 8,
        height: int = 64,
        width: int = 96,
        seed: int = 0,
        split: str = "train",
        **scene: Any,
    ) -> None:
        self.root = Path(".")
        self.split = split
        self.clip_length = frames
        self.frame_step = 1
        self.num_clips = num_clips
        self.seed = seed
        self.config = SceneConfig(height=height, width=width, num_views=frames, **scene)

    def settings(self) -> dict[str, Any]:
        """Rendered, not read: the seed and the scene configuration decide the output."""
        scene = dataclasses.asdict(self.config)
        if scene["pan_deg"] == 0:  # no pan renders what shards written before the option hold: keep them reusable
            del scene["pan_deg"]
        return {"split": self.split, "frames": self.clip_length, "seed": self.seed, "scene": scene}

    def clips(self) -> list[ClipRef]:
        return [
            ClipRef(f"scene{i:06d}", [str(f) for f in range(self.clip_length)], f"{self.split}/{i:06d}")
            for i in range(self.num_clips)
        ]

    def load_clip(self, ref: ClipRef) -> ClipData:
        i = int(ref.clip.split("/")[-1])
        clip = render_clip(self.seed * 1_000_003 + i + (0 if self.split == "train" else 500_000_000), self.config)
        return ClipData(
            dataset=self.name,
            scene=ref.scene,
            clip=ref.clip,
            images=list(clip.images),
            depth=list(clip.depth),
            intrinsics=clip.intrinsics,
            c2w=clip.c2w,
            frame_ids=ref.frames,
            is_metric=True,
            is_video=True,
            sky=list(clip.sky) if clip.sky.any() else None,
            max_stride=self.max_stride,
            extra={"scale_m": clip.scale, "outdoor": clip.outdoor},
        )


def write_synthetic_shards(
    out: str | Path,
    num_clips: int,
    split: str = "train",
    samples_per_shard: int = 32,
    workers: int = 1,
    progress: bool = True,
    overwrite: bool = False,
    **kw: Any,
) -> dict:
    """Render ``num_clips`` clips into shards under ``out`` (same format as converted datasets;
    resumes and refuses like :func:`datamodules.convert.convert_clips`)."""
    return convert_clips(
        SyntheticScenes(num_clips, split=split, **kw),
        out,
        samples_per_shard=samples_per_shard,
        workers=workers,
        progress=progress,
        overwrite=overwrite,
    )
