"""Running a converter: clips -> equal-sized shards + index, in parallel, resumable."""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import sys
import tarfile
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from datamodules.converters.base import ClipRef, Converter, get_converter, recording
from datamodules.shards.format import FORMAT, VERSION, SampleError, encode_clip
from datamodules.shards.writer import INDEX, read_index, sha256_of, write_index, write_shard
from gcut3r.errors import InputError

FINGERPRINT = "convert.json"
#: One line per written shard: the files each of its clips read (path, size, mtime_ns, SHA-256).
JOURNAL = "inputs.jsonl"


def shard_name(dataset: str, split: str, index: int) -> str:
    return f"{dataset}-{split}-{index:06d}.tar"


def _count_samples(path: Path) -> int | None:
    """Samples in a shard, or None when it is not a complete plain tar (truncated, corrupt,
    compressed: mode ``r:`` never decompresses)."""
    try:
        with tarfile.open(path, "r:") as tar:
            return len({m.name.split(".", 1)[0] for m in tar.getmembers()})
    except (tarfile.TarError, OSError, EOFError):
        return None


def _records(paths: set[str], root: Path) -> list[list]:
    """[relative path, size, mtime_ns, sha256] of the files under ``root`` among ``paths``."""
    base = os.path.abspath(root)
    out = []
    for p in sorted(paths):
        rel = os.path.relpath(p, base)
        if rel == os.pardir or rel.startswith(os.pardir + os.sep) or not os.path.isfile(p):
            continue
        st = os.stat(p)
        out.append([rel, st.st_size, st.st_mtime_ns, sha256_of(Path(p))])
    return out


def _changed(records: object, root: Path, verify: bool) -> list[str]:
    """The recorded files that are gone or whose size or mtime (and with ``verify`` content) differ
    (a malformed record counts as changed)."""
    if not isinstance(records, list) or not all(isinstance(r, list) and len(r) == 4 for r in records):
        return ["(malformed record)"]
    out = []
    for rel, size, mtime_ns, digest in records:
        p = Path(root) / str(rel)
        try:
            st = p.stat()
        except OSError:
            out.append(rel)
            continue
        if st.st_size != size or st.st_mtime_ns != mtime_ns or (verify and sha256_of(p) != digest):
            out.append(rel)
    return out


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
    """Write one shard; the entry carries ``inputs``: per clip the records of the files it read."""
    converter, refs, path, depth_format = job
    inputs: dict[str, list[list]] = {}

    def samples():
        for ref in refs:
            with recording() as paths:
                sample = _encode(converter, ref, depth_format)
            inputs[ref.clip] = _records(paths, converter.root) if converter.reads_files else []
            yield sample

    return {**write_shard(path, samples()), "inputs": inputs}


def fingerprint(converter: Converter, refs: list[ClipRef], samples_per_shard: int, depth_format: str) -> dict:
    """What a shard directory holds: the converter, its settings (root, split, clip length...),
    a digest of the clip list (names and frames), the shard size, the depth format and the format
    version. A conversion resumes only into a directory with the same fingerprint; the contents of
    the files it read are compared per clip (:func:`convert_clips`)."""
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


#: Keys of ``convert.json`` beside the fingerprint: the planned shard names and the records of
#: the files read while listing the clips (shared by every clip).
_RECORD_KEYS = ("shards", "shared_inputs")


def _core(fp: dict | None) -> dict | None:
    return None if fp is None else {k: v for k, v in fp.items() if k not in _RECORD_KEYS}


def _previous_fingerprint(out: Path) -> dict | None:
    path = out / FINGERPRINT
    if path.is_file():
        try:
            fp = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            return None
        return fp if isinstance(fp, dict) else None
    try:
        fp = (read_index(out) or {}).get("fingerprint")
    except InputError:
        return None
    return fp if isinstance(fp, dict) else None


def _plain_shard_name(name: object) -> bool:
    return isinstance(name, str) and name.endswith(".tar") and Path(name).name == name and "/" not in name


def _indexed_shards(out: Path) -> set[str]:
    """The shard names the previous conversion's ``index.json`` and ``convert.json`` record
    (plain ``*.tar`` names inside ``out`` only)."""
    try:
        entries = (read_index(out) or {}).get("shards", [])
    except InputError:
        entries = []
    names = {e.get("file") for e in entries if isinstance(e, dict)}
    planned = (_previous_fingerprint(out) or {}).get("shards", [])
    names |= set(planned) if isinstance(planned, list) else set()
    return {n for n in names if _plain_shard_name(n)}


def _clear(out: Path) -> None:
    """Remove the previous conversion's files: the shards its index and fingerprint name (and
    their ``.tmp`` leftovers), the index, the fingerprint and the input journal; nothing else."""
    names = _indexed_shards(out)
    files = [n for name in names for n in (name, name + ".tmp")]
    files += [f for name in (INDEX, FINGERPRINT, JOURNAL) for f in (name, name + ".tmp")]
    for name in files:
        p = out / name
        if p.is_file() or p.is_symlink():
            p.unlink()


def _prepare(out: Path, wanted: dict, overwrite: bool) -> bool:
    """Refuse to resume onto another conversion's shards (unless ``overwrite``: then clear them).

    Returns:
        Whether the shards there may be resumed (False after clearing: every shard is written).
    """
    has_shards = any(out.glob("*.tar")) or (out / INDEX).is_file()
    if not has_shards:
        return True
    old = _core(_previous_fingerprint(out))
    if old == wanted:
        return True
    if overwrite:
        _clear(out)
        return False
    if old is None:
        raise InputError(
            f"--out {out} holds .tar files without a conversion fingerprint (written by another tool or an older "
            "version); choose another folder, or pass --overwrite to convert there anyway (files of the "
            "shards' names are replaced, other files stay)"
        )
    keys = sorted(k for k in set(old) | set(wanted) if old.get(k) != wanted.get(k))
    raise InputError(
        f"--out {out} holds the shards of another conversion (different {', '.join(keys)}); pass --overwrite "
        "to replace them (only the shards its index.json names are removed), or choose another folder"
    )


def _read_journal(out: Path) -> dict[str, dict]:
    """Per shard file, the input records of its clips (the last line of each file wins; a line cut
    short by a crash is ignored)."""
    path = out / JOURNAL
    found: dict[str, dict] = {}
    if not path.is_file():
        return found
    for line in path.read_text(errors="replace").splitlines():
        try:
            item = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(item, dict) and isinstance(item.get("file"), str) and isinstance(item.get("clips"), dict):
            found[item["file"]] = item["clips"]
    return found


def _journal(out: Path, entry: dict) -> dict:
    """Append a written shard's input records to the journal; the index entry without them."""
    inputs = entry.pop("inputs")
    with open(out / JOURNAL, "a") as f:
        f.write(json.dumps({"file": entry["file"], "clips": inputs}) + "\n")
    return entry


def _plan(
    converter: Converter, refs: list[ClipRef], out: Path, samples_per_shard: int, fmt: str, reuse: dict
) -> tuple[list, list, list[str]]:
    """(jobs to write, entries kept, names of the clips whose inputs changed). A shard is kept when
    it is complete and ``reuse`` (its journal record, or None to write every shard) shows the same
    clips with unchanged input files; ``reuse["changed"]`` marks every clip as changed."""
    jobs, done, changed = [], [], []
    journal = reuse.get("journal")
    for i in range(0, len(refs), samples_per_shard):
        path = out / shard_name(converter.name, converter.split, i // samples_per_shard)
        chunk = refs[i : i + samples_per_shard]
        record = journal.get(path.name) if journal is not None else None
        stale = []
        if record is not None:
            stale = [
                r.clip
                for r in chunk
                if reuse["changed"] or _changed(record.get(r.clip, []), converter.root, reuse["verify"])
            ]
        keep = record is not None and set(record) == {r.clip for r in chunk} and not stale
        if keep and path.is_file() and _count_samples(path) == len(chunk):
            entry = {"file": path.name, "samples": len(chunk), "bytes": path.stat().st_size, "sha256": sha256_of(path)}
            done.append((entry, record))
        else:
            jobs.append((converter, chunk, path, fmt))
            changed += stale
    return jobs, done, changed


def _say_changed(changed: list[str], shared: list[str]) -> None:
    if not changed:
        return
    n = len(changed)
    names = ", ".join(changed[:5]) + (f" and {n - 5} more" if n > 5 else "")
    why = f"; shared inputs changed: {', '.join(shared[:5])}" if shared else ""
    print(
        f"gcut3r shards: {n} clip{'s' if n > 1 else ''} changed since the last conversion ({names}{why}): "
        "converting their shards again",
        file=sys.stderr,
    )


def _begin(
    converter: Converter, refs: list[ClipRef], out: Path, wanted: dict, listed: set[str], overwrite: bool, verify: bool
) -> tuple[list, list]:
    """Check ``out`` (:func:`_prepare`), compare the recorded inputs, write ``convert.json`` (the
    fingerprint, the planned shard names, the inputs read while listing the clips) and name the
    changed clips: the jobs to run and the (entry, record) pairs of the shards kept."""
    sps, fmt = wanted["samples_per_shard"], wanted["depth_format"]
    resume = _prepare(out, wanted, overwrite)
    old_shared = (_previous_fingerprint(out) or {}).get("shared_inputs") if resume else None
    shared = _records(listed, converter.root) if converter.reads_files else []
    shared_changed = _changed(old_shared, converter.root, verify) if isinstance(old_shared, list) else []
    names = [shard_name(converter.name, converter.split, i) for i in range(-(-len(refs) // sps))]
    reuse = {"journal": _read_journal(out) if resume else None, "changed": bool(shared_changed), "verify": verify}
    jobs, kept, changed = _plan(converter, refs, out, sps, fmt, reuse)
    if shared_changed:  # before the new records are written: an interrupted run must keep no shard
        (out / JOURNAL).unlink(missing_ok=True)
    tmp = out / (FINGERPRINT + ".tmp")
    tmp.write_text(json.dumps({**wanted, "shards": names, "shared_inputs": shared}, indent=1))
    os.replace(tmp, out / FINGERPRINT)
    _say_changed(changed, shared_changed)
    return jobs, kept


def convert_clips(
    converter: Converter,
    out: str | Path,
    samples_per_shard: int = 32,
    workers: int = 1,
    max_clips: int | None = None,
    depth_format: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
    verify: bool = False,
    **index_extra: Any,
) -> dict:
    """Write the converter's clips to ``out`` as shards of ``samples_per_shard`` samples (the
    last one may be smaller) and ``out/index.json``.

    Running it again on the same ``out`` resumes the *same* conversion — same fingerprint
    (:func:`fingerprint`): a complete shard (written atomically) is kept, its checksum recomputed,
    when the files its clips read (recorded in ``inputs.jsonl``: path, size, mtime, SHA-256; the
    files read while listing the clips in ``convert.json``) have the same sizes and mtimes (and
    with ``verify`` the same SHA-256); the shards of clips whose inputs changed, and truncated or
    corrupt shards, are written again, and the changed clips are named on stderr. A folder holding
    another conversion's shards is refused unless ``overwrite``, which removes the shards its
    ``index.json`` / ``convert.json`` name (and those files and ``inputs.jsonl``), never others."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is a file; give a folder for the shards")
    with recording() as listed:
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
    jobs, kept = _begin(converter, refs, out, wanted, listed, overwrite, verify)
    records = {entry["file"]: record for entry, record in kept}
    done = [entry for entry, _ in kept]
    bar = tqdm(total=len(jobs) + len(done), initial=len(done), desc=f"{converter.name} shards", disable=not progress)

    def finished(entry: dict) -> None:
        records[entry["file"]] = entry["inputs"]
        done.append(_journal(out, entry))
        bar.update()

    if workers > 1 and len(jobs) > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            for entry in pool.imap_unordered(_write_job, jobs):
                finished(entry)
    else:
        for job in jobs:
            finished(_write_job(job))
    bar.close()
    _compact_journal(out, records)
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


def _compact_journal(out: Path, records: dict[str, dict]) -> None:
    """Rewrite the journal with one line per shard of this conversion."""
    tmp = out / (JOURNAL + ".tmp")
    tmp.write_text("".join(json.dumps({"file": f, "clips": c}) + "\n" for f, c in sorted(records.items())))
    os.replace(tmp, out / JOURNAL)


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
