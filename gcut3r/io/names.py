"""Names read from files a user passes (frame names, file names, scene labels) and the paths built
from them: one rule for every reader and writer of such names (:mod:`gcut3r.io.scene_folder`, the
scene-format writers, capture folders)."""

from __future__ import annotations

import unicodedata
from pathlib import Path

from gcut3r.errors import InputError

#: Longest name (UTF-8 bytes) of a frame or scene; file systems allow 255 with the suffix.
NAME_MAX_BYTES = 240
#: Unicode categories refused in names: control (newline, NUL, DEL), surrogates, line and
#: paragraph separators; and the bidirectional controls (which show a name reordered).
_REFUSED = {"Cc", "Cs", "Zl", "Zp"}
_BIDI = {chr(c) for c in (0x061C, 0x200E, 0x200F, *range(0x202A, 0x202F), *range(0x2066, 0x206A))}
#: The fix named when a folder's names break the rule (the folder was edited or crafted).
FIX = "the folder was not written as it is by gcut3r; re-run the verb that wrote it"


def short_repr(value: object) -> str:
    """``repr(value)``, cut to about 100 characters (for messages about untrusted values)."""
    text = repr(value)
    return text if len(text) <= 120 else text[:100] + "...'"


def name_problem(value: object) -> str | None:
    """Why ``value`` is not a plain file name (see :func:`check_file_name`), or None."""
    if not isinstance(value, str):
        return "not a string"
    if value in ("", ".", ".."):
        return "empty or a folder reference"
    if "/" in value or "\\" in value:
        return "holds a path separator"
    if any(unicodedata.category(c) in _REFUSED or c in _BIDI for c in value):
        return "holds a control character"
    if len(value.encode("utf-8", "surrogatepass")) > NAME_MAX_BYTES:
        return f"longer than {NAME_MAX_BYTES} bytes"
    return None


def check_file_name(value: object, where: str, fix: str = FIX) -> str:
    """``value`` when it is a plain file name: a non-empty string that is not ``.`` or ``..``,
    without a path separator (``/``, ``\\``) or control characters (newline, NUL, bidirectional
    controls) and at most :data:`NAME_MAX_BYTES` long; else an InputError naming ``where`` (the
    file and its field), the value and ``fix``."""
    problem = name_problem(value)
    if problem is not None:
        raise InputError(f"{where} = {short_repr(value)} is not a plain file name ({problem}); {fix}")
    return value  # type: ignore[return-value]


def path_inside(folder: str | Path, *parts: str) -> Path:
    """``folder / parts...``, refused (InputError) unless it resolves inside ``folder``: a link
    in the way that leads out of it is not followed."""
    folder = Path(folder)
    path = folder.joinpath(*parts)
    base, target = folder.resolve(), path.resolve()
    if target != base and base not in target.parents:
        raise InputError(
            f"{path} leads outside {folder} (a link to {target}); gcut3r writes no such links: remove it, or re-run "
            "the verb that wrote the folder"
        )
    return path
