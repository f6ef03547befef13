"""Prior files for ``gcut3r reconstruct``: ``--prior NAME=PATH[:key=value...]`` for any registered
modality, read by the modality's own :meth:`~gcut3r.guidance.Modality.read_files`.

Conventions: priors in files belong to the *input* images (their pixels, their resolution); row i
of a per-frame file belongs to input frame i, counted before ``--stride``. Each modality documents
its formats (``gcut3r reconstruct --help`` lists them; ``modalities/*.py`` for the built-ins).

Everything here runs before the model is loaded: a file that cannot belong to the capture is
refused with an :class:`~gcut3r.errors.InputError` naming the file and the fix.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from gcut3r.errors import InputError, MissingFileError
from gcut3r.guidance.errors import PriorError
from gcut3r.guidance.modality import Modality, PriorContext, PriorTrack
from gcut3r.guidance.registry import create_modality, get_modality_class, list_modalities
from gcut3r.io.frames import FrameTable


@dataclass(frozen=True)
class PriorSpec:
    """One ``--prior NAME=PATH[:key=value...]``: the modality, the file or folder (None when only
    options are given, ``NAME=:key=value``), and the options."""

    name: str
    path: Path | None = None
    options: dict[str, str] = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str) -> PriorSpec:
        """``"depth=captures/d:scale=0.0002"`` -> PriorSpec("depth", Path("captures/d"), {"scale": "0.0002"}).

        Options are the trailing ``:key=value`` pieces whose key is an identifier, so a path that
        contains a colon (a Windows drive, ``runs/12:30``) stays whole. A key given twice is an
        error (neither value would be the obvious one)."""
        name, sep, rest = text.partition("=")
        name = name.strip()
        if not sep or not name:
            raise InputError(
                f"--prior {text!r}: expected NAME=PATH[:key=value...] (NAME from {', '.join(list_modalities())})"
            )
        get_modality_class(name)  # unknown names: the error lists the registered modalities
        options: list[tuple[str, str]] = []
        path = rest
        while ":" in path:
            head, _, tail = path.rpartition(":")
            key, eq, value = tail.partition("=")
            if not eq or not key.strip().isidentifier():
                break
            options.insert(0, (key.strip(), value.strip()))
            path = head
        keys = [k for k, _ in options]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise InputError(f"--prior {text!r}: the option {', '.join(twice)} is given twice; give each option once")
        return cls(name, Path(path) if path.strip() else None, dict(options))


def merge_specs(specs: Sequence[PriorSpec]) -> list[PriorSpec]:
    """One spec per modality: a later spec's path and options complete an earlier one's (aliases
    like ``--depth DIR --depth-scale X`` arrive as two specs); two different paths, or two
    different values of one option, are an error."""
    merged: dict[str, PriorSpec] = {}
    for s in specs:
        old = merged.get(s.name)
        if old is None:
            merged[s.name] = s
            continue
        if old.path is not None and s.path is not None and old.path != s.path:
            raise InputError(f"the {s.name} prior is given twice ({old.path} and {s.path}); give one")
        clash = sorted(k for k in set(old.options) & set(s.options) if old.options[k] != s.options[k])
        if clash:
            k = clash[0]
            raise InputError(
                f"the {s.name} prior's option {k} is given twice ({old.options[k]} and {s.options[k]}, e.g. by "
                "--prior and an alias like --depth-scale); give it once"
            )
        merged[s.name] = PriorSpec(s.name, s.path or old.path, {**old.options, **s.options})
    return list(merged.values())


def read_prior_files(specs: Sequence[PriorSpec], frames: FrameTable) -> dict[str, PriorTrack]:
    """Read and check every prior file against the capture, before any model is loaded (so with
    each modality built with its default arguments and no encoder: ``read_files`` and
    ``validate`` must not depend on the checkpoint's ``modality_args``; ``Reconstructor.run``
    checks the tracks again with the checkpoint's own modalities).

    Checks: rows refer to existing frames; a modality with ``needs_first_view`` covers the first
    reconstructed frame; every prior passes its modality's ``validate`` at the input images'
    resolution (items the reader can check cheaply, e.g. depth image sizes from the file header,
    are checked that way; the first reconstructed frame is always loaded and validated).

    Returns:
        {modality name: its track}, in the order given.
    """
    tracks = {}
    for spec in merge_specs(specs):
        modality = create_modality(spec.name, build_encoder=False)
        if spec.path is not None and not spec.path.exists():
            raise MissingFileError(
                f"--prior {spec.name}={spec.path}: no such file or folder (paths are relative to the current directory; "
                f"the {spec.name} prior reads: {modality.file_help or 'no files'})"
            )
        try:
            track = modality.read_files(spec.path, spec.options, frames)
        except NotImplementedError as err:
            raise InputError(f"--prior {spec.name}: {err}") from err
        check_track(modality, track, frames)
        tracks[spec.name] = track
    return tracks


def check_track(modality: Modality, track: PriorTrack, frames: FrameTable) -> None:
    """The checks of :func:`read_prior_files` for one track (see there)."""
    n = frames.count
    beyond = sorted(i for i in track.items if i < 0 or (n is not None and i >= n))
    if beyond:
        raise InputError(
            f"{track.source} refers to frame {beyond[0]} but the input has only {n} frames ({len(beyond)} entries "
            "without an image); check that the file belongs to this capture"
        )
    # a video that does not report its length: every frame a file names, or the first
    kept = frames.kept if frames.kept is not None else (sorted(track.items) or [0])
    first = frames.first_kept
    if modality.needs_first_view and first is not None and not track.covers(first):
        name = frames.frames[first].name if first < len(frames.frames) else str(first)
        raise InputError(
            f"{track.source}: the {modality.name} prior is given for {len(track.items)} frames but not for the "
            f"first frame ({name}); it enters relative to the first frame, so give it there too (or drop it)"
        )
    names = {f.index: f.name for f in frames.frames}
    w, h = frames.size
    covered = [i for i in kept if track.covers(i)]
    for k, index in enumerate(covered):
        item = track.item(index)
        if track.check is not None and k > 0:
            track.check(item)
            continue
        if track.check is not None:
            track.check(item)
        prior = track.load(item)
        frame = names.get(index, str(index))
        ctx = PriorContext.single(modality.name, (h, w), frame=frame, index=index)
        try:
            modality.validate(prior, ctx)
        except PriorError as err:
            raise InputError(f"{track.source}: {err}") from err
        if k == 0 and not modality.informative(prior):
            raise InputError(
                f"{track.source}: the {modality.name} prior of frame {frame} carries no information (e.g. no valid "
                f"depth pixel); check the file and its options ({', '.join(modality.file_options) or 'none'})"
            )


def priors_for_frame(tracks: Mapping[str, PriorTrack], index: int) -> dict[str, dict]:
    """{modality name: raw prior (batch 1, input-image pixels)} of input frame ``index``."""
    out = {}
    for name, track in tracks.items():
        prior = track.prior(index)
        if prior is not None:
            out[name] = prior
    return out
