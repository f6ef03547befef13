"""Held-out scenes from official scene lists, for datasets whose processed tree has no split.

The official preprocessing of ScanNet++ and Waymo writes every processed scene into one tree and
the official loaders train on all of it. The datasets' own splits are scene lists: ScanNet++'s
``splits/nvs_sem_train.txt`` / ``nvs_sem_val.txt`` (in the ScanNet++ download), Waymo's
``training`` / ``validation`` buckets of segments. A converter selects the scenes of ``--split``
with :func:`select_scenes`: the list of that split, a plain text file under the root (one scene
name per line; blank lines and ``#`` comments are ignored).

Rule, deterministic and order-preserving:

* the split's list is there: the root's scenes named in it (none of them there: an error);
* ``train`` without its list: every scene of the root except those in the other splits' lists
  (with no list at all: every scene, as the official loaders do);
* another split without its list: an error naming the file to add.

Lists that share a scene are refused, so a held-out scene never reaches training.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from gcut3r.errors import ConfigError, InputError, MissingFileError


def read_scene_list(path: Path, normalise: Callable[[str], str] = str) -> set[str]:
    """The scene names of a list file (one per line, ``#`` comments and blank lines ignored)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read the scene list {path}: {err}") from err
    return {normalise(s) for s in (line.split("#", 1)[0].strip() for line in lines) if s}


def select_scenes(
    scenes: Sequence[str],
    root: Path,
    split: str,
    lists: dict[str, str],
    dataset: str,
    how: str,
    key: Callable[[str], str] = str,
    normalise: Callable[[str], str] = str,
) -> list[str]:
    """The scenes of ``split``, in the order of ``scenes``.

    Args:
        scenes: Every scene of the processed root (e.g. ``segment/camera`` names).
        root: The processed root; list paths are relative to it.
        split: The requested split (``train``, ``val``, ...).
        lists: split -> list file path relative to ``root`` (the splits this dataset has).
        dataset: Dataset name for the messages.
        how: How to get a missing list file (for the message).
        key: Scene -> the name a list holds (e.g. the segment of ``segment/camera``).
        normalise: Applied to list entries and keys before comparing them.

    Raises:
        ConfigError: unknown split, or lists sharing scenes.
        MissingFileError: a split other than ``train`` without its list file.
        InputError: the split's list names none of the root's scenes.
    """
    if split not in lists:
        raise ConfigError(f"--split {split!r} is not a split of {dataset}; use one of {', '.join(sorted(lists))}")
    found = {s: read_scene_list(root / f, normalise) for s, f in lists.items() if (root / f).is_file()}
    names = sorted(found)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            shared = found[a] & found[b]
            if shared:
                raise ConfigError(
                    f"{root / lists[a]} and {root / lists[b]} share {len(shared)} scenes (e.g. {min(shared)!r}); "
                    "a held-out scene must be in one list only"
                )
    if split in found:
        keep = [s for s in scenes if normalise(key(s)) in found[split]]
        if not keep:
            raise InputError(
                f"none of the {len(found[split])} scenes of {root / lists[split]} are in the processed {dataset} "
                f"root {root}; process them with the official preprocessing first"
            )
        return keep
    if split == "train":
        held = set().union(*found.values())
        return [s for s in scenes if normalise(key(s)) not in held]
    raise MissingFileError(
        f"--split {split} of {dataset} needs the scene list {root / lists[split]} (one scene per line); {how}"
    )
