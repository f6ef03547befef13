"""Protocol presets of ``gcut3r eval SUITE --protocol paper|official``: one table of what each
(suite, protocol) evaluates, so that a table is reproduced by naming it.

A preset pins the benchmarks, the sequences and frames of each, the image resize (``crop`` /
``stretch`` / ``dataset``, see :mod:`gcut3r.eval.inputs`), the resolution and (video depth) the
alignments reported. Explicit CLI flags override single fields (:func:`resolve`); the resolved
settings go into the report's ``meta``. Without ``--protocol`` the ``default`` preset applies:
today's behaviour, which equals ``official`` for mv_recon and relpose except that the resolution is
the checkpoint's, and for video depth is the paper's benchmarks at the official subsets' full
length with every alignment. Facts, sources and known mismatches: ``docs/evaluation.md``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence as Seq
from dataclasses import dataclass, field

from gcut3r.errors import ConfigError
from gcut3r.eval.benchmarks import READERS, FrameSelection, SequenceChoice
from gcut3r.eval.inputs import Resize
from gcut3r.eval.metrics.depth import ALIGNMENTS, Alignment

PROTOCOL_NAMES = ("paper", "official")


@dataclass(frozen=True)
class DatasetProtocol:
    """One benchmark of a protocol.

    Attributes:
        name: Benchmark (a key of :data:`gcut3r.eval.benchmarks.READERS`).
        sequences: Which sequences (:data:`gcut3r.eval.benchmarks.SequenceChoice`; None = the
            reader's official list).
        frames: Which frames of each sequence, counted in the reader's sequence (for the prepared
            ``_90`` / ``_110`` subsets: in the subset).
        note: Where the choice comes from, or that it is an assumption.
    """

    name: str
    sequences: SequenceChoice = None
    frames: FrameSelection = field(default_factory=FrameSelection)
    note: str = ""

    def describe(self) -> dict:
        seqs = self.sequences if self.sequences is None or isinstance(self.sequences, str) else list(self.sequences)
        return {
            "sequences": "official list" if seqs is None else seqs,
            "frames": self.frames.label(),
            "stride": self.frames.stride,
            "first": self.frames.first,
            **({"note": self.note} if self.note else {}),
        }


@dataclass(frozen=True)
class Protocol:
    """A (suite, protocol) preset.

    Attributes:
        suite: ``mv_recon`` | ``video_depth`` | ``relpose``.
        name: ``paper`` | ``official`` | ``default`` (no ``--protocol``).
        datasets: The benchmarks, in table order.
        resize: How images reach the model size.
        size: Resolution (512 / 224; None = the checkpoint's).
        alignments: Video-depth alignments reported (empty for the other suites).
        reference: Which published rows the preset reproduces.
        caveat: Rows it cannot reproduce, and why (empty if none known).
    """

    suite: str
    name: str
    datasets: tuple[DatasetProtocol, ...]
    resize: Resize
    size: int | None = None
    alignments: tuple[Alignment, ...] = ()
    reference: str = ""
    caveat: str = ""

    def dataset(self, name: str) -> DatasetProtocol:
        """The preset's entry for ``name``; a benchmark it does not list gets the reader's defaults."""
        return next((d for d in self.datasets if d.name == name), DatasetProtocol(name))


_BONN_110 = "the prepared rgb_110 subset (raw frames 30-139)"
_FIRST_10 = (
    "ASSUMPTION: the paper says 'sequences of length 10' without saying which frames; we take the "
    "first 10 frames of each sequence of the official subset"
)
_CUT3R_VIDEO_DEPTH = (
    "CUT3R paper Tab. 2 (cut3r_512_dpt_4_64): per-sequence scale Abs Rel / delta<1.25 Sintel "
    "0.421 / 47.9, Bonn 0.078 / 93.7, KITTI 0.118 / 88.1; metric scale Sintel 1.029 / 23.8, "
    "Bonn 0.103 / 88.5, KITTI 0.122 / 85.5"
)
_CUT3R_RELPOSE = (
    "CUT3R paper Tab. 3 (cut3r_512_dpt_4_64), ATE / RPE trans / RPE rot: Sintel 0.213 / 0.066 / "
    "0.621, TUM dynamics 0.046 / 0.015 / 0.473, ScanNet 0.099 / 0.022 / 0.600"
)
_CUT3R_MV_RECON = (
    "CUT3R paper Tab. 4 = G-CUT3R tab:metrics_3d row 'CUT3R 512' (cut3r_512_dpt_4_64), Acc / Comp / NC "
    "mean, med: 7-Scenes 0.126, 0.047 / 0.154, 0.031 / 0.727, 0.834; NRGBD 0.099, 0.031 / 0.076, "
    "0.026 / 0.837, 0.971"
)

_MV = (
    DatasetProtocol("7scenes", note="every 200th frame of each test sequence (3-5 views)"),
    DatasetProtocol("nrgbd", note="every min(500, N // 2)-th frame of each scene"),
)
_RP = (
    DatasetProtocol("sintel", note="the 14 official pose sequences, every frame"),
    DatasetProtocol("tum", note="every sequence folder, the prepared rgb_90 subset (first 90 frames at stride 3)"),
    DatasetProtocol("scannet", note="every scene folder, the prepared color_90 subset (frames 0, 3, ..., 267)"),
)

#: (suite, protocol) -> preset; ``default`` is what runs without ``--protocol``.
PROTOCOLS: dict[tuple[str, str], Protocol] = {
    (p.suite, p.name): p
    for p in (
        Protocol("mv_recon", "default", _MV, "dataset", None, reference=_CUT3R_MV_RECON),
        Protocol("mv_recon", "official", _MV, "dataset", 512, reference=_CUT3R_MV_RECON),
        Protocol(
            "mv_recon",
            "paper",
            _MV,
            "dataset",
            None,
            reference="G-CUT3R tab:metrics_3d (its 'CUT3R 512' row equals " + _CUT3R_MV_RECON + ")",
        ),
        Protocol(
            "video_depth",
            "default",
            (DatasetProtocol("bonn", note=_BONN_110), DatasetProtocol("scannet", note="the prepared color_90 subset")),
            "stretch",
            None,
            ALIGNMENTS,
            reference="none (the paper's benchmarks at the official subsets' full length)",
        ),
        Protocol(
            "video_depth",
            "official",
            (
                DatasetProtocol("sintel", "all", note="every training sequence, every frame"),
                DatasetProtocol("bonn", note=_BONN_110),
                DatasetProtocol("kitti", note="every sequence of the gathered val_selection_cropped"),
            ),
            "stretch",
            512,
            ("scale", "metric"),
            reference=_CUT3R_VIDEO_DEPTH,
        ),
        Protocol(
            "video_depth",
            "paper",
            (
                DatasetProtocol("bonn", frames=FrameSelection(first=10), note=_FIRST_10),
                DatasetProtocol("scannet", frames=FrameSelection(first=10), note=_FIRST_10),
            ),
            "stretch",
            None,
            ("metric",),
            reference="G-CUT3R tab:metrics_videodepth, CUT3R and G-CUT3R rows (metric depth, no alignment)",
            caveat="which 10 frames the paper used is not stated (our choice: the first 10); the other "
            "methods' rows there use scale alignment (--alignments scale)",
        ),
        Protocol("relpose", "default", _RP, "crop", None, reference=_CUT3R_RELPOSE),
        Protocol("relpose", "official", _RP, "crop", 512, reference=_CUT3R_RELPOSE),
        Protocol(
            "relpose",
            "paper",
            _RP,
            "crop",
            None,
            reference="G-CUT3R tab:metrics_relpose (states that it follows CUT3R's protocol)",
            caveat="the paper's CUT3R rows (512: Sintel 0.086 / 0.156 / 0.433, TUM 0.009 / 0.011 / 0.499, "
            "ScanNet 0.008 / 0.012 / 0.327) differ from CUT3R's published ones on the same protocol "
            "(" + _CUT3R_RELPOSE + "); the frames behind them (and the three seeds) are not described, so "
            "these rows cannot be reproduced; this preset runs the stated (official) protocol",
        ),
    )
}


def get_protocol(suite: str, name: str | None) -> Protocol:
    """The preset of ``suite`` for ``--protocol name`` (None = ``default``).

    Raises:
        ConfigError: An unknown protocol name (one line naming the choices).
    """
    key = (suite, name or "default")
    if (name is not None and name not in PROTOCOL_NAMES) or key not in PROTOCOLS:
        raise ConfigError(
            f"--protocol {name!r} is not a protocol of {suite}; choose one of: {', '.join(PROTOCOL_NAMES)}"
        )
    return PROTOCOLS[key]


@dataclass(frozen=True)
class ResolvedProtocol:
    """A preset after the explicit flags: what the run evaluates.

    Attributes:
        protocol: The preset.
        datasets: Final per-benchmark selection, in order.
        size: Resolution (None until :meth:`with_model_size` when neither flag nor preset sets it).
        resize: Image resize.
        alignments: Video-depth alignments (empty for the other suites).
        overridden: The flags that replaced preset fields (e.g. ``--max-frames``).
    """

    protocol: Protocol
    datasets: tuple[DatasetProtocol, ...]
    size: int | None
    resize: Resize
    alignments: tuple[Alignment, ...]
    overridden: tuple[str, ...]

    def with_model_size(self, model_size: int) -> ResolvedProtocol:
        """The checkpoint's resolution where neither ``--size`` nor the preset chose one."""
        return self if self.size is not None else dataclasses.replace(self, size=model_size)

    def meta(self) -> dict:
        """The report's ``meta`` entries of the protocol."""
        return {
            "protocol": self.protocol.name,
            "protocol_reference": self.protocol.reference,
            **({"protocol_caveat": self.protocol.caveat} if self.protocol.caveat else {}),
            "resize": self.resize,
            "size": self.size,
            **({"alignments": list(self.alignments)} if self.alignments else {}),
            "datasets": {d.name: d.describe() for d in self.datasets},
            "overridden": list(self.overridden),
        }


def _choice(sequences: SequenceChoice) -> SequenceChoice:
    return sequences if sequences is None or isinstance(sequences, str) else tuple(sequences)


def parse_alignments(text: str) -> tuple[Alignment, ...]:
    """``--alignments metric,scale`` -> ("metric", "scale") (``s&s`` also names scale&shift)."""
    names = [{"s&s": "scale&shift"}.get(a.strip(), a.strip()) for a in text.split(",") if a.strip()]
    bad = [a for a in names if a not in ALIGNMENTS]
    if bad or not names:
        raise ConfigError(f"--alignments {text!r}: choose from {', '.join(ALIGNMENTS)} (comma-separated)")
    return tuple(dict.fromkeys(names))  # type: ignore[return-value]


def resolve(
    protocol: Protocol,
    *,
    model_size: int | None = None,
    datasets: Seq[str] | None = None,
    sequences: SequenceChoice = None,
    max_frames: int | None = None,
    stride: int | None = None,
    size: int | None = None,
    alignments: Seq[Alignment] | None = None,
) -> ResolvedProtocol:
    """Apply the explicit flags (None = not given) over ``protocol``.

    Args:
        model_size: The checkpoint's resolution, used when neither the flag nor the preset sets one
            (None: leave ``size`` None for :meth:`ResolvedProtocol.with_model_size`).
        datasets: ``--datasets``: these benchmarks instead (a listed one keeps its preset entry).
        sequences: ``--sequences``: these names (or ``"all"``) in every benchmark.
        max_frames: ``--max-frames``: the first N (selected) frames of every sequence.
        stride: ``--stride``: every k-th frame of every sequence.
        size: ``--size``.
        alignments: ``--alignments`` (video depth only).

    Raises:
        ConfigError: An unknown benchmark, or alignments for a suite other than video_depth.
    """
    overridden = [
        flag
        for flag, value in (
            ("--datasets", datasets),
            ("--sequences", sequences),
            ("--max-frames", max_frames),
            ("--stride", stride),
            ("--size", size),
            ("--alignments", alignments),
        )
        if value is not None
    ]
    unknown = [d for d in datasets or () if d not in READERS]
    if unknown:
        raise ConfigError(f"--datasets: unknown benchmark {unknown[0]!r}; known: {', '.join(READERS)}")
    if alignments is not None and protocol.suite != "video_depth":
        raise ConfigError(f"--alignments applies to video_depth only, not {protocol.suite}")
    specs = []
    for name in datasets or [d.name for d in protocol.datasets]:
        d = protocol.dataset(name)
        frames = d.frames
        if stride is not None or max_frames is not None:
            frames = FrameSelection(
                stride=frames.stride if stride is None else stride,
                first=frames.first if max_frames is None else max_frames,
            )
        specs.append(
            dataclasses.replace(d, frames=frames, sequences=d.sequences if sequences is None else _choice(sequences))
        )
    return ResolvedProtocol(
        protocol=protocol,
        datasets=tuple(specs),
        size=size or protocol.size or model_size,
        resize=protocol.resize,
        alignments=tuple(alignments) if alignments is not None else protocol.alignments,
        overridden=tuple(overridden),
    )
