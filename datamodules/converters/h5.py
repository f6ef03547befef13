"""Opening the official HDF5 side files (Waymo ``invalid_files.h5``, BlendedMVS ``new_overlap.h5``).

h5py is the optional extra ``gcut3r[h5]``: a converter calls :func:`open_h5` only when the file is
there, and a file that is there is never skipped silently: without h5py the conversion stops
with the install command.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from gcut3r.errors import ConfigError, InputError

INSTALL = "pip install 'gcut3r[h5]'"


def open_h5(path: str | Path, what: str) -> Any:
    """``h5py.File(path, "r")`` (use it as a context manager).

    Args:
        path: An existing HDF5 file.
        what: What the file holds, for the error messages (e.g. "the Waymo frames to skip").

    Raises:
        ConfigError: h5py is not installed (the message names the file and the install command).
        InputError: the file is not a readable HDF5 file.
    """
    try:
        import h5py
    except ImportError as err:
        raise ConfigError(
            f"{path} ({what}) is an HDF5 file and reading it needs h5py, which is not installed: {INSTALL}"
        ) from err
    from datamodules.converters.base import note_read

    note_read(path)  # HDF5 opens the file in C: recorded for the conversion fingerprint
    try:
        return h5py.File(path, "r")
    except OSError as err:
        raise InputError(f"cannot read {path} ({what}) as HDF5: {err}; download it again") from err


def as_str(value: Any) -> str:
    """A string stored by h5py (bytes or str) as str."""
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)
