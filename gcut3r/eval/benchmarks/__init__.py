"""Readers for the raw layouts of the evaluation benchmarks (see README.md in this folder)."""

from collections.abc import Callable
from pathlib import Path

from gcut3r.eval.benchmarks.base import (
    BenchmarkError,
    Frame,
    FrameSelection,
    Sequence,
    SequenceChoice,
    select_frames,
)
from gcut3r.eval.benchmarks.bonn import read_bonn
from gcut3r.eval.benchmarks.kitti import read_kitti
from gcut3r.eval.benchmarks.nrgbd import read_nrgbd
from gcut3r.eval.benchmarks.scannet import read_scannet
from gcut3r.eval.benchmarks.sevenscenes import read_7scenes
from gcut3r.eval.benchmarks.sintel import read_sintel
from gcut3r.eval.benchmarks.tum import read_tum

#: name -> (reader, folder under --data, as in the official ``data/`` tree)
READERS: dict[str, tuple[Callable[..., list[Sequence]], str]] = {
    "7scenes": (read_7scenes, "7scenes"),
    "nrgbd": (read_nrgbd, "neural_rgbd"),
    "bonn": (read_bonn, "bonn"),
    "scannet": (read_scannet, "scannetv2"),
    "tum": (read_tum, "tum"),
    "sintel": (read_sintel, "sintel"),
    "kitti": (read_kitti, "kitti"),
}


def read_benchmark(
    name: str, data_root: str | Path, sequences: SequenceChoice = None, frames: FrameSelection | None = None
) -> list[Sequence]:
    """Sequences of benchmark ``name`` from ``data_root/<its folder>``.

    Args:
        sequences: Names, ``"all"`` or None (the benchmark's official list; see :data:`SequenceChoice`).
        frames: Keep only these frames of every sequence (None = all the reader lists).
    """
    if name not in READERS:
        raise BenchmarkError(f"unknown benchmark {name!r}; known: {', '.join(READERS)}")
    reader, folder = READERS[name]
    return select_frames(reader(Path(data_root) / folder, sequences=sequences), frames)


__all__ = ["READERS", "BenchmarkError", "Frame", "FrameSelection", "Sequence", "SequenceChoice", "read_benchmark"]
