"""gcut3r checkpoints as safetensors files: the tensors, plus the architecture as JSON metadata.

A ``.safetensors`` checkpoint holds the state dict of :func:`gcut3r.save_model` and, in the
file's string metadata: ``gcut3r_format`` (the checkpoint format version), ``config`` (the
:class:`~gcut3r.CUT3RConfig` as JSON), ``guidance`` (the :class:`~gcut3r.GuidanceConfig` as JSON,
G-CUT3R only), ``extra`` (JSON) and ``gcut3r_version``. Reading it unpickles nothing: safetensors is
a header of JSON and raw tensor bytes, so a file can hold no code.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from gcut3r.errors import ConfigError, UserError

SUFFIX = ".safetensors"


class WeightsFileError(UserError, RuntimeError):
    """A safetensors file that is not a gcut3r checkpoint (or not readable)."""


def is_safetensors(path: str | os.PathLike) -> bool:
    return str(path).endswith(SUFFIX)


def write_safetensors(payload: Mapping[str, Any], path: Path) -> None:
    """Write a :func:`gcut3r.save_model` payload (``model`` state dict, ``config``, optional
    ``guidance`` and ``extra``) to ``path`` via a temporary file."""
    from safetensors.torch import save_file

    from gcut3r import __version__

    # safetensors stores each tensor once: tensors that share memory (views) become copies
    tensors = {k: v.detach().contiguous().clone() for k, v in payload["model"].items()}
    meta = {
        "gcut3r_format": str(payload["gcut3r_format"]),
        "gcut3r_version": __version__,
        "config": json.dumps(payload["config"], sort_keys=True),
    }
    for key in ("guidance", "extra"):
        if payload.get(key) is not None:
            try:
                meta[key] = json.dumps(payload[key], sort_keys=True)
            except TypeError as err:
                raise ConfigError(
                    f"the checkpoint's {key} metadata must be plain JSON data for safetensors: {err}"
                ) from None
    tmp = Path(str(path) + ".tmp")
    save_file(tensors, str(tmp), metadata=meta)
    os.chmod(tmp, new_file_mode())  # safetensors creates its files 0600; .pth files get the umask's mode
    os.replace(tmp, path)


def new_file_mode() -> int:
    """The permissions a new file gets from ``open()`` under the current umask (0644 for 022)."""
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def read_safetensors(path: Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The checkpoint dict of a gcut3r safetensors file (the layout :func:`gcut3r.load_model`
    reads: ``gcut3r_format``, ``config``, ``guidance``, ``extra``, ``model``)."""
    from safetensors import SafetensorError, safe_open

    device = str(map_location)
    try:
        with safe_open(str(path), framework="pt", device=device) as f:
            meta = f.metadata() or {}
            state = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - safe_open has no items()
    except (SafetensorError, OSError) as err:
        raise WeightsFileError(f"{str(path)!r} is not a readable safetensors file: {err}") from None
    if "config" not in meta or "gcut3r_format" not in meta:
        raise WeightsFileError(
            f"{str(path)!r} is a safetensors file without gcut3r metadata (config, gcut3r_format); "
            "write it with `gcut3r export CKPT model.safetensors`"
        )
    try:
        version: int | str = int(meta["gcut3r_format"])
    except ValueError:
        version = meta["gcut3r_format"]  # refused, naming the file, by gcut3r.checkpoint.check_format
    try:
        out: dict[str, Any] = {
            "gcut3r_format": version,
            "config": json.loads(meta["config"]),
            "model": state,
            "guidance": json.loads(meta["guidance"]) if "guidance" in meta else None,
        }
        if "extra" in meta:
            out["extra"] = json.loads(meta["extra"])
    except ValueError as err:
        raise WeightsFileError(f"{str(path)!r}: its gcut3r metadata is not valid JSON ({err})") from None
    out["gcut3r_version"] = meta.get("gcut3r_version")
    return out
