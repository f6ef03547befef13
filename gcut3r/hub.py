"""Checkpoints on the Hugging Face Hub: ``hf://ORG/REPO[@REVISION]/PATH/IN/REPO``.

:func:`resolve_checkpoint` turns such a name into a local file through ``huggingface_hub`` (the
optional extra ``gcut3r[hub]``), which keeps its own cache (``HF_HUB_CACHE`` / ``HF_HOME``) and
honours ``HF_HUB_OFFLINE=1`` (cached files only, no network). Anything else is a local path and
is returned as it is. gcut3r never uploads: ``gcut3r export --hub-dir`` prepares a folder for
``huggingface-cli upload``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

from gcut3r.errors import ConfigError, UserError

PREFIX = "hf://"
#: The huggingface_hub versions this is tested with (pyproject.toml's ``hub`` extra).
HUB_RANGE = ">=2.7,<3"


class HubError(UserError, RuntimeError):
    """An ``hf://`` checkpoint that cannot be had (not on the Hub, not cached offline, ...)."""


#: Hub revisions that contain "/" and are recognised as they are written: pull-request refs
#: (``refs/pr/7``) and converted branches (``refs/convert/parquet``).
_SLASHED_REFS = (("refs", "pr"), ("refs", "convert"))
#: One part of a Hub repository id (``ORG`` or ``REPO``), as the Hub allows them: letters, digits,
#: ``-``, ``_``, ``.``, at most 96, neither starting nor ending with ``-`` or ``.``.
_REPO_PART = re.compile(r"[A-Za-z0-9_](?:[A-Za-z0-9_.-]{0,94}[A-Za-z0-9_])?")
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")
#: A licence identifier of the Hub's model-card header (``cc-by-nc-sa-4.0``, ``mit``, ``other``).
_LICENSE = re.compile(r"[A-Za-z0-9][A-Za-z0-9.+_-]{0,99}")


@dataclass(frozen=True)
class HubPath:
    """A parsed ``hf://ORG/REPO[@REVISION]/FILE``.

    REVISION is a branch, tag or commit hash; one with ``/`` in it is written either as a Hub ref
    (``@refs/pr/7``, ``@refs/convert/NAME``) or URL-encoded (``@feature%2Fx`` for the branch
    ``feature/x``)."""

    repo_id: str
    filename: str
    revision: str | None = None

    @classmethod
    def parse(cls, text: str) -> HubPath:
        rest = text[len(PREFIX) :]
        parts = rest.split("/")
        usage = f"{text!r}: write a Hub checkpoint as hf://ORG/REPO[@REVISION]/FILE, e.g. hf://me/gcut3r-512/model.safetensors"
        if len(parts) < 3 or not all(parts):
            raise ConfigError(usage)
        org, repo, *path = parts
        revision = None
        if "@" in repo:
            repo, revision = repo.split("@", 1)
            if not repo or not revision:
                raise ConfigError(f"{text!r}: the revision goes after the repository, hf://ORG/REPO@REVISION/FILE")
            if (revision, path[0]) in _SLASHED_REFS:
                if len(path) < 3:
                    raise ConfigError(f"{text!r}: a ref revision is written @{revision}/{path[0]}/NAME/FILE")
                revision = "/".join([revision, *path[:2]])
                path = path[2:]
            revision = unquote(revision)
        _check_names(text, org, repo, path, revision)
        return cls(f"{org}/{repo}", "/".join(path), revision)


def _check_names(text: str, org: str, repo: str, path: list[str], revision: str | None) -> None:
    """Refuse what could leave the Hub cache or is no Hub name: ``.`` / ``..`` in any part
    (the revision after URL-decoding, so ``@..%2F..`` too), control characters, repository ids
    the Hub does not allow (one line naming the name)."""
    for part in (org, repo):
        if not _REPO_PART.fullmatch(part) or "--" in part or ".." in part:
            raise ConfigError(
                f"{text!r}: {part!r} is not a Hub organisation or repository name (letters, digits, '-', '_', '.'; "
                "at most 96; no '--' or '..'; not starting or ending with '-' or '.')"
            )
    parts = [*path, *(revision.split("/") if revision is not None else [])]
    if any(p in (".", "..") for p in parts) or _CONTROL.search("/".join(parts)):
        raise ConfigError(
            f"{text!r}: the file and revision of a Hub name may not contain '.' or '..' parts or control "
            "characters (write hf://ORG/REPO[@REVISION]/FILE)"
        )
    if revision is not None and (revision.startswith("/") or revision.endswith("/") or "//" in revision):
        raise ConfigError(f"{text!r}: the revision {revision!r} has an empty part")


def check_license(text: str, option: str = "license") -> str:
    """A licence identifier for the model card's YAML header: one line of letters, digits and
    ``. + _ -`` (no newline, control character, space or YAML syntax), at most 100 characters."""
    if not _LICENSE.fullmatch(text):
        raise ConfigError(
            f"{option} {text!r}: give a licence identifier on one line (e.g. cc-by-nc-sa-4.0, mit, apache-2.0): "
            "letters, digits and . + _ -, no newlines, spaces or control characters, at most 100 characters"
        )
    return text


def is_hub_path(path: str | os.PathLike) -> bool:
    return str(path).startswith(PREFIX)


def resolve_checkpoint(path: str | os.PathLike) -> Path:
    """The local file of a checkpoint name: ``hf://...`` downloaded (or found in the cache), any
    other name as a path."""
    if not is_hub_path(path):
        return Path(path)
    hub = HubPath.parse(str(path))
    try:
        import huggingface_hub
        from huggingface_hub import constants, errors
    except ImportError:
        raise ConfigError(
            f"{path}: hf:// checkpoints need huggingface_hub{HUB_RANGE}: pip install 'gcut3r[hub]'"
        ) from None
    from gcut3r import __version__

    offline = constants.HF_HUB_OFFLINE
    try:
        local = huggingface_hub.hf_hub_download(
            hub.repo_id, hub.filename, revision=hub.revision, library_name="gcut3r", library_version=__version__
        )
    except errors.LocalEntryNotFoundError:
        where = constants.HF_HUB_CACHE
        if offline:
            raise HubError(
                f"{path} is not in the Hugging Face cache ({where}) and offline mode is set (HF_HUB_OFFLINE=1): "
                "download it once online (or unset HF_HUB_OFFLINE)"
            ) from None
        raise HubError(f"{path}: the Hub cannot be reached and the file is not in the cache ({where})") from None
    except errors.RepositoryNotFoundError:
        raise HubError(
            f"{path}: no repository {hub.repo_id} on the Hub (or it is private: log in with `hf auth login`)"
        ) from None
    except errors.RevisionNotFoundError:
        raise HubError(f"{path}: the repository {hub.repo_id} has no revision {hub.revision!r}") from None
    except errors.EntryNotFoundError:
        raise HubError(f"{path}: the repository {hub.repo_id} has no file {hub.filename!r}") from None
    except errors.HfHubHTTPError as err:  # 401 (log in), 5xx, ...: the Hub's own message
        raise HubError(f"{path}: the Hub refused the download: {err}") from None
    return Path(local)


def write_hub_dir(model, folder: Path, source: str, license: str, dtype=None) -> list[Path]:
    """A folder ready for ``huggingface-cli upload ORG/REPO FOLDER``: ``model.safetensors``, a
    ``config.json`` (architecture, guidance, format and gcut3r versions) and a model card
    (``README.md`` with the Hub's YAML header: licence, library, tags). Returns the files."""
    import json

    from gcut3r import __version__
    from gcut3r.checkpoint import FORMAT_VERSION, save_model

    check_license(license)
    folder.mkdir(parents=True, exist_ok=True)
    weights = folder / "model.safetensors"
    save_model(model, weights, extra={"exported_from": source}, dtype=dtype)
    guidance = getattr(model, "guidance_config", None)
    n = sum(p.numel() for p in model.parameters())
    config = {
        "gcut3r_format": FORMAT_VERSION,
        "gcut3r_version": __version__,
        "architecture": type(model).__name__,
        "parameters": n,
        "config": model.config.to_dict(),
        "guidance": guidance.to_dict() if guidance is not None else None,
    }
    (folder / "config.json").write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
    priors = ", ".join(guidance.modalities) if guidance is not None else "none (plain CUT3R)"
    card = f"""---
license: {license}
library_name: gcut3r
tags:
- 3d-reconstruction
- cut3r
- g-cut3r
- depth-estimation
- camera-pose-estimation
---

# {type(model).__name__} ({n / 1e6:.1f} M parameters)

A {type(model).__name__} checkpoint for gcut3r (guided feed-forward 3-D reconstruction), exported from
`{Path(source).name}`
with gcut3r {__version__}. Priors it reads: {priors}.

```python
import gcut3r

model = gcut3r.load_model("hf://ORG/REPO/model.safetensors")  # this repository's name
```

or on the command line: `gcut3r reconstruct images/ --ckpt hf://ORG/REPO/model.safetensors --out recon/`.
`config.json` holds the architecture; `model.safetensors` the weights with the same configuration
as metadata (no pickle).

## Licence

`{license}`. Weights fine-tuned from the official CUT3R checkpoints are derived from them and carry
their licence (CC BY-NC-SA 4.0, non-commercial); set another licence (`gcut3r export --license`)
only for weights you trained without them.
"""
    (folder / "README.md").write_text(card)
    return [weights, folder / "config.json", folder / "README.md"]
