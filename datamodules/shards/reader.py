"""Reading shards: plain tar files only, every member's declared size bounded before it is read.

``tarfile`` (and WebDataset, which uses it with mode ``r|*``) decompresses gzip, bzip2 and xz
archives transparently, so a small file could inflate into gigabytes; gcut3r's writer never
writes compressed shards, so a shard whose first bytes are a compression format's magic number is
refused. A member whose tar header declares more than :data:`MAX_MEMBER_BYTES` is refused before
its data is read (a sparse member declares its expanded size, so it is bounded the same way).
"""

from __future__ import annotations

import re
import tarfile
from collections.abc import Callable, Iterator
from pathlib import Path

from datamodules.shards.format import MAX_META_BYTES, SampleError
from gcut3r.io.images import MAX_IMAGE_PIXELS

#: The largest member of a sample: a float32 ``.npy`` depth map of the largest image
#: (4 bytes x MAX_IMAGE_PIXELS: 400 MB; an 8-bit RGB PNG or a JPEG of that image is smaller)
#: plus 1 MiB for headers. ``cams.npz`` of any real clip is far smaller; ``.json`` members have
#: their own limit (:data:`~datamodules.shards.format.MAX_META_BYTES`: JSON is parsed into objects).
MAX_MEMBER_BYTES = 4 * MAX_IMAGE_PIXELS + (1 << 20)

#: Magic numbers of the compression formats tarfile would unpack on the fly.
COMPRESSED = {
    b"\x1f\x8b": "gzip",
    b"BZh": "bzip2",
    b"\xfd7zXZ\x00": "xz",
    b"\x28\xb5\x2f\xfd": "zstd",
    b"\x04\x22\x4d\x18": "lz4",
}

_KEY = re.compile(r"^((?:.*/|)[^./]+)\.([^/]*)$")  # WebDataset's split: key up to the first dot


def compression_problem(head: bytes, name: str) -> str | None:
    """Why the shard whose first bytes are ``head`` is refused as compressed, or None."""
    for magic, kind in COMPRESSED.items():
        if head.startswith(magic):
            return (
                f"{name} is a {kind}-compressed file, not a plain tar shard (gcut3r writes uncompressed "
                "shards; compressed ones are refused: they can inflate far beyond their size)"
            )
    return None


def member_problem(member: tarfile.TarInfo, name: str) -> str | None:
    """Why a tar member is refused for its declared size, or None."""
    json_member = member.name.lower().endswith(".json")
    limit, which = (
        (MAX_META_BYTES, "format.MAX_META_BYTES") if json_member else (MAX_MEMBER_BYTES, "reader.MAX_MEMBER_BYTES")
    )
    if member.size > limit:
        return (
            f"{name}: member {member.name} declares {member.size:,} bytes, more than the limit of "
            f"{limit:,} (datamodules.shards.{which})"
        )
    return None


def shard_problems(path: Path, members: bool = False) -> list[str]:
    """Problems of one local shard file: a compressed file, and with ``members`` every member
    header over the size limit (headers only; no member data is read)."""
    with open(path, "rb") as f:
        problem = compression_problem(f.read(8), path.name)
    if problem or not members:
        return [problem] if problem else []
    try:
        with tarfile.open(path, "r:") as tar:
            return [p for m in tar if (p := member_problem(m, path.name)) is not None]
    except (tarfile.TarError, OSError, EOFError) as err:
        return [f"{path.name} is not a readable tar file ({type(err).__name__}: {err})"]


class _Prefixed:
    """A stream whose first bytes were already read (to look at them) and are served again."""

    def __init__(self, head: bytes, stream) -> None:
        self.head, self.stream = head, stream

    def read(self, size: int = -1) -> bytes:
        if not self.head:
            return self.stream.read(size)
        if size is None or size < 0:
            out, self.head = self.head + self.stream.read(), b""
            return out
        out, self.head = self.head[:size], self.head[size:]
        return out + (self.stream.read(size - len(out)) if len(out) < size else b"")


def iter_samples(url: str, on_error: Callable[[BaseException], object]) -> Iterator[dict[str, bytes]]:
    """The samples (``{"__key__", "__url__", "<field>": bytes}``) of one shard, in order.

    ``url`` is a local path or anything WebDataset's ``gopen`` opens (``pipe:...``). A compressed
    shard, or one that is not a tar file, is reported to ``on_error`` and yields nothing more; a
    sample with a member over :data:`MAX_MEMBER_BYTES` is reported and skipped, the member unread.
    """
    from webdataset.gopen import gopen

    try:
        stream = gopen(url, "rb")
    except (OSError, ValueError) as err:  # missing file, failed pipe, unknown scheme: counted
        on_error(err)
        return
    try:
        head = stream.read(8)
        problem = compression_problem(head, url)
        if problem:
            on_error(SampleError(problem))
            return
        with tarfile.open(fileobj=_Prefixed(head, stream), mode="r|") as tar:  # "r|": never decompress
            yield from _samples(tar, url, on_error)
    except (tarfile.TarError, OSError, EOFError) as err:
        on_error(SampleError(f"{url}: unreadable tar data ({type(err).__name__}: {err})"))
    finally:
        try:
            stream.close()
        except OSError as err:  # a pipe that exited with an error
            on_error(err)


def _samples(tar: tarfile.TarFile, url: str, on_error: Callable) -> Iterator[dict[str, bytes]]:
    """Members grouped by key (consecutive members of one key form a sample, as in WebDataset)."""
    key, sample, bad = None, {}, False
    for member in tar:
        tar.members = []  # stream mode: keep no list of members
        match = _KEY.match(member.name)
        if not member.isreg() or match is None or Path(member.name).name.startswith("__"):
            continue
        name, field = match.group(1), match.group(2).lower()
        if name != key:
            if sample and not bad:
                yield sample
            key, sample, bad = name, {"__key__": name, "__url__": url}, False
        if bad:
            continue
        problem = member_problem(member, url)
        if problem:
            on_error(SampleError(problem))
            bad = True
            continue
        sample[field] = tar.extractfile(member).read()
    if sample and not bad:
        yield sample
