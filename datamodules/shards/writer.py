"""Writing shards: deterministic tar files written atomically, and the per-dataset index."""

from __future__ import annotations

import hashlib
import io
import json
import os
import tarfile
import time
from collections.abc import Iterable
from pathlib import Path

from datamodules.shards.format import FORMAT, VERSION
from gcut3r.errors import InputError

INDEX = "index.json"


def write_shard(path: Path, samples: Iterable[dict[str, bytes | str]]) -> dict:
    """Write one tar shard (members ``<key>.<field>``, sorted, mtime 0) to ``path`` atomically.

    POSIX (pax) tar: member names longer than ustar's 100 characters (Waymo segment names, DL3DV
    hashes) get an extended header; shorter ones are written byte for byte as in ustar.

    Returns:
        ``{"file", "samples", "bytes", "sha256"}``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    count = 0
    with tarfile.open(tmp, "w", format=tarfile.PAX_FORMAT) as tar:
        for sample in samples:
            key = sample["__key__"]
            for field in sorted(k for k in sample if not k.startswith("__")):
                data = sample[field]
                data = data.encode() if isinstance(data, str) else data
                info = tarfile.TarInfo(f"{key}.{field}")
                info.size = len(data)
                info.mtime = 0
                info.mode = 0o444
                tar.addfile(info, io.BytesIO(data))
            count += 1
    digest = sha256_of(tmp)
    os.replace(tmp, path)
    return {"file": path.name, "samples": count, "bytes": path.stat().st_size, "sha256": digest}


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_index(directory: Path) -> dict | None:
    """The parsed ``index.json`` of a shard folder, or None when there is none.

    Raises:
        InputError: The index is not valid JSON or not an object with a list of shards.
    """
    p = Path(directory) / INDEX
    if not p.is_file():
        return None
    try:
        index = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{p} is not valid JSON ({err}); rewrite it with `gcut3r shards convert`") from err
    if not isinstance(index, dict) or not isinstance(index.get("shards"), list):
        raise InputError(f"{p} is not a gcut3r shard index (no list of shards)")
    return index


def verify_index(directory: Path, checksums: bool = False) -> list[str]:
    """Problems of a shard folder against its ``index.json`` (empty when none): entries that are
    not plain file names inside the folder (``../x.tar`` is refused), listed shards that are
    missing, have another size or are compressed, and with ``checksums`` another SHA-256 or a
    member whose tar header declares more than the member size limit
    (:func:`datamodules.shards.reader.shard_problems`)."""
    from datamodules.shards.reader import shard_problems

    directory = Path(directory)
    index = read_index(directory)
    if index is None:
        return [f"{directory} has no {INDEX}"]
    problems = []
    for entry in index["shards"]:
        name = entry.get("file") if isinstance(entry, dict) else None
        if not isinstance(name, str) or not name or Path(name).name != name or name in (".", ".."):
            problems.append(f"entry {name!r} is not a file name inside {directory} (refused)")
            continue
        path = directory / name
        if not path.is_file():
            problems.append(f"{name} is listed but missing")
            continue
        size = path.stat().st_size
        found = shard_problems(path, members=checksums)
        if found:
            problems += found
        elif entry.get("bytes") is not None and size != entry["bytes"]:
            problems.append(f"{name} has {size} bytes, the index says {entry['bytes']} (damaged or replaced)")
        elif checksums and entry.get("sha256") and sha256_of(path) != entry["sha256"]:
            problems.append(f"{name} has another SHA-256 than the index records (damaged or replaced)")
    return problems


def write_index(directory: Path, dataset: str, shards: list[dict], **extra) -> dict:
    """``index.json``: the shards (file, samples, bytes, sha256) of a dataset, and totals."""
    index = {
        "format": FORMAT,
        "version": VERSION,
        "dataset": dataset,
        "samples": sum(s["samples"] for s in shards),
        "shards": sorted(shards, key=lambda s: s["file"]),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **extra,
    }
    tmp = Path(directory) / (INDEX + ".tmp")
    tmp.write_text(json.dumps(index, indent=1))
    os.replace(tmp, Path(directory) / INDEX)
    return index
