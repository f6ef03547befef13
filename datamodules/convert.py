"""Running a converter: clips -> equal-sized shards + index, in parallel, resumable."""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import tarfile
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from datamodules.converters.base import ClipRef, Converter, get_converter
from datamodules.shards.format import FORMAT, VERSION, SampleError, encode_clip
from datamodules.shards.writer import INDEX, read_index, sha256_of, write_index, write_shard
from gcut3r.errors import InputError

FINGERPRINT = "convert.json"


def shard_name(dataset: str, split: str, index: int) -> str:
    return f"{dataset}-{split}-{index:06d}.tar"


def _count_samples(path: Path) -> int | None:
    """Samples in a shard, or None when it is not a complete tar (truncated, corrupt)."""
    try:
        with tarfile.open(path) as tar:
            return len({m.name.split(".", 1)[0] for m in tar.getmembers()})
    except (tarfile.TarError, OSError, EOFError):
        return None


def _encode(converter: Converter, ref: ClipRef, depth_format: str) -> dict:
    try:
        return encode_clip(converter.load_clip(ref), depth_format=depth_format)
    except (SampleError, ValueError) as err:  # invalid cameras, a zero quaternion...: the data's fault
        if isinstance(err, InputError):
            raise
        raise InputError(
            f"{converter.name} {converter.root}, clip {ref.clip}: {err}; fix or remove those frames (invalid "
            "cameras never reach a shard)"
        ) from err


def _write_job(job: tuple[Converter, list[ClipRef], Path, str]) -> dict:
    converter, refs, path, depth_format = job
    return write_shard(path, (_encode(converter, ref, depth_format) for ref in refs))


def fingerprint(converter: Converter, refs: list[ClipRef], samples_per_shard: int, depth_format: str) -> dict:
    """What a shard directory holds: the converter, its settings (root, split, clip length...),
    a digest of the clip list (names and frames), the shard size, the depth format and the format
    version. A conversion resumes only into a directory with the same fingerprint."""
    clips = hashlib.sha256("\n".join(f"{r.clip}:{','.join(r.frames)}" for r in refs).encode()).hexdigest()
    return {
        "format": FORMAT,
        "version": VERSION,
        "converter": converter.name,
        "settings": converter.settings(),
        "clips": len(refs),
        "clips_sha256": clips,
        "samples_per_shard": samples_per_shard,
        "depth_format": depth_format,
    }


def _previous_fingerprint(out: Path) -> dict | None:
    path = out / FINGERPRINT
    if path.is_file():
        try:
            return json.loads(path.read_text())
        except json.JSONDecodeError:
            return None
    return (read_index(out) or {}).get("fingerprint")


def _clear(out: Path) -> None:
    """Remove a previous conversion's files (shards, index, fingerprint) and nothing else."""
    for p in [*out.glob("*.tar"), *out.glob("*.tar.tmp"), out / INDEX, out / FINGERPRINT]:
        if p.is_file():
            p.unlink()


def _prepare(out: Path, wanted: dict, overwrite: bool) -> None:
    """Refuse to resume onto another conversion's shards (unless ``overwrite``: then clear them)."""
    has_shards = any(out.glob("*.tar")) or (out / INDEX).is_file()
    if not has_shards:
        return
    old = _previous_fingerprint(out)
    if old == wanted:
        return
    if overwrite:
        _clear(out)
        return
    if old is None:
        why = "holds shards without a conversion fingerprint (written by another tool or an older version)"
    else:
        keys = sorted(k for k in set(old) | set(wanted) if old.get(k) != wanted.get(k))
        why = f"holds the shards of another conversion (different {', '.join(keys)})"
    raise InputError(f"--out {out} {why}; pass --overwrite to replace them, or choose another folder")


def convert_clips(
    converter: Converter,
    out: str | Path,
    samples_per_shard: int = 32,
    workers: int = 1,
    max_clips: int | None = None,
    depth_format: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
    **index_extra: Any,
) -> dict:
    """Write the converter's clips to ``out`` as shards of ``samples_per_shard`` samples (the
    last one may be smaller) and ``out/index.json``. An interrupted conversion resumes where it
    stopped: complete shards (written atomically) of the *same* conversion — same fingerprint
    (:func:`fingerprint`) — are kept and their checksums recomputed; a truncated or corrupt shard
    is written again. A folder holding another conversion's shards is refused unless
    ``overwrite`` (which removes them first)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file; give a folder for the shards")
    refs = converter.clips()
    if max_clips is not None:
        refs = refs[:max_clips]
    if not refs:
        raise InputError(
            f"no clips found under {converter.root} for dataset {converter.name!r} (split {converter.split!r})"
        )
    fmt = depth_format or converter.depth_format
    wanted = json.loads(json.dumps(fingerprint(converter, refs, samples_per_shard, fmt)))  # as stored (tuples -> lists)
    out.mkdir(parents=True, exist_ok=True)
    _prepare(out, wanted, overwrite)
    tmp = out / (FINGERPRINT + ".tmp")
    tmp.write_text(json.dumps(wanted, indent=1))
    os.replace(tmp, out / FINGERPRINT)
    jobs, done = [], []
    for i in range(0, len(refs), samples_per_shard):
        path = out / shard_name(converter.name, converter.split, i // samples_per_shard)
        chunk = refs[i : i + samples_per_shard]
        if path.is_file() and _count_samples(path) == len(chunk):
            done.append(
                {"file": path.name, "samples": len(chunk), "bytes": path.stat().st_size, "sha256": sha256_of(path)}
            )
        else:
            jobs.append((converter, chunk, path, fmt))
    bar = tqdm(total=len(jobs) + len(done), initial=len(done), desc=f"{converter.name} shards", disable=not progress)
    if workers > 1 and len(jobs) > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            for entry in pool.imap_unordered(_write_job, jobs):
                done.append(entry)
                bar.update()
    else:
        for job in jobs:
            done.append(_write_job(job))
            bar.update()
    bar.close()
    return write_index(
        out,
        converter.name,
        done,
        split=converter.split,
        is_metric=converter.is_metric,
        is_video=converter.is_video,
        depth_format=fmt,
        samples_per_shard=samples_per_shard,
        clip_length=converter.clip_length,
        frame_step=converter.frame_step,
        max_stride=converter.max_stride,
        fingerprint=wanted,
        **index_extra,
    )


def convert(
    dataset: str,
    root: str | Path,
    out: str | Path,
    split: str = "train",
    clip_length: int | None = None,
    frame_step: int | None = None,
    **kw: Any,
) -> dict:
    """``gcut3r shards convert``: build the converter named ``dataset`` on ``root`` and convert
    (``clip_length`` / ``frame_step`` None: the converter's defaults, ``datamodules/FORMAT.md``)."""
    converter = get_converter(dataset)(root, split=split, clip_length=clip_length, frame_step=frame_step)
    return convert_clips(converter, out, **kw)
