"""Safe loading of official CUT3R checkpoints and of gcut3r's own.

Nothing here executes code from a checkpoint:

* Files are read with ``torch.load(weights_only=True)``, PyTorch's restricted unpickler.
* The released CUT3R files also pickle the training configuration as an OmegaConf ``DictConfig``,
  which ``weights_only`` refuses. For those (and only those) the load is retried with a short list
  of inert stand-in classes registered under the OmegaConf names: they record the pickled data and
  have no behaviour. OmegaConf itself is never imported. Any other object in the pickle is refused.
* The model's constructor string is parsed (:mod:`gcut3r.backbone.official_args`), never ``eval``-ed.

Supported layouts:

* official: ``{"model": state_dict, "args": <object or dict with .model / ["model"]>, ...}``,
  optional ``module.`` key prefixes, optional missing ``dec_blocks_state.*`` (filled from
  ``dec_blocks.*`` as the official loader does); the reference fixture's ``args["dpt_overrides"]``;
* gcut3r: ``{"gcut3r_format": 1, "config": {...}, "model": state_dict}`` (:func:`save_model`).
"""

from __future__ import annotations

import os
import pickle
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from gcut3r.backbone.config import CUT3RConfig
from gcut3r.backbone.model import CUT3R
from gcut3r.backbone.official_args import config_from_official_args
from gcut3r.errors import ConfigError, MissingFileError, UserError
from gcut3r.guidance.config import GuidanceConfig
from gcut3r.guidance.model import GCUT3R

FORMAT_VERSION = 1
GUIDANCE_PREFIX = "guidance."

OFFICIAL_CHECKPOINTS_HINT = (
    "The official CUT3R checkpoints (cut3r_512_dpt_4_64.pth, cut3r_224_linear_4.pth) are linked from "
    "the README of https://github.com/CUT3R/CUT3R; download one and pass its path to "
    "gcut3r.load_model(path)."
)


class CheckpointError(UserError, RuntimeError):
    """A checkpoint that cannot be loaded safely or does not match the model (a user error: the
    file is wrong, not the code; also a ``RuntimeError`` for code written against older versions)."""


# ---------------------------------------------------------------------------------------------
# inert stand-ins for the classes an OmegaConf DictConfig pickle refers to


class _Inert:
    """Holds pickled state as plain data; has no behaviour of its own."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._args = args

    def __setstate__(self, state: Any) -> None:
        self.__dict__["_state"] = state

    def __reduce__(self):  # never re-pickle a stand-in as if it were the real class
        raise TypeError("stand-ins for checkpoint metadata cannot be pickled")

    @property
    def state(self) -> dict[str, Any]:
        state = self.__dict__.get("_state")
        return state if isinstance(state, dict) else {}


class InertDictConfig(_Inert):
    """Stand-in for ``omegaconf.DictConfig``: read values with ``cfg["key"]`` or ``cfg.key``."""

    def to_dict(self) -> dict[str, Any]:
        content = self.state.get("_content")
        if not isinstance(content, dict):
            return {}
        return {str(k): _plain(v) for k, v in content.items()}

    def __getitem__(self, key: str) -> Any:
        return self.to_dict()[key]

    def __getattr__(self, key: str) -> Any:
        if key.startswith("_"):
            raise AttributeError(key)
        try:
            return self.to_dict()[key]
        except KeyError:
            raise AttributeError(key) from None

    def get(self, key: str, default: Any = None) -> Any:
        return self.to_dict().get(key, default)

    def __contains__(self, key: object) -> bool:
        return key in self.to_dict()


class InertListConfig(_Inert):
    """Stand-in for ``omegaconf.ListConfig``."""

    def to_list(self) -> list[Any]:
        content = self.state.get("_content")
        return [_plain(v) for v in content] if isinstance(content, list) else []


class InertValueNode(_Inert):
    """Stand-in for OmegaConf value nodes (``AnyNode``, ``StringNode``, ...)."""

    @property
    def value(self) -> Any:
        return self.state.get("_val")


class InertMetadata(_Inert):
    """Stand-in for OmegaConf ``Metadata`` / ``ContainerMetadata``."""


class InertNamespace(_Inert):
    """Stand-in for ``argparse.Namespace`` (older DUSt3R-family checkpoints)."""

    def to_dict(self) -> dict[str, Any]:
        return {k: _plain(v) for k, v in self.state.items()}

    def __getattr__(self, key: str) -> Any:
        if key.startswith("_"):
            raise AttributeError(key)
        try:
            return self.to_dict()[key]
        except KeyError:
            raise AttributeError(key) from None


def _plain(value: Any) -> Any:
    if isinstance(value, InertValueNode):
        return _plain(value.value)
    if isinstance(value, InertDictConfig | InertNamespace):
        return value.to_dict()
    if isinstance(value, InertListConfig):
        return value.to_list()
    return value


class _AnySentinel:
    """Stands for ``typing.Any`` inside OmegaConf metadata."""


def _default_dict(*args: Any) -> dict:
    """Stand-in for ``collections.defaultdict(factory)``: a plain dict."""
    return {}


_NODE_NAMES = ["AnyNode", "StringNode", "IntegerNode", "FloatNode", "BooleanNode", "BytesNode", "PathNode", "EnumNode"]
_OMEGACONF_GLOBALS: list[tuple[Any, str]] = [
    (InertDictConfig, "omegaconf.dictconfig.DictConfig"),
    (InertListConfig, "omegaconf.listconfig.ListConfig"),
    (InertMetadata, "omegaconf.base.Metadata"),
    (InertMetadata, "omegaconf.base.ContainerMetadata"),
    *[(InertValueNode, f"omegaconf.nodes.{n}") for n in _NODE_NAMES],
    (InertNamespace, "argparse.Namespace"),
    (_AnySentinel, "typing.Any"),
    (_default_dict, "collections.defaultdict"),
    (dict, "builtins.dict"),
    (list, "builtins.list"),
    (int, "builtins.int"),
    (float, "builtins.float"),
    (str, "builtins.str"),
    (bool, "builtins.bool"),
]


def checkpoint_available(path: str | os.PathLike) -> bool:
    """Whether a checkpoint name can be tried: a Hub name (``hf://``, resolved on load) or a file."""
    from gcut3r.hub import is_hub_path

    return is_hub_path(path) or Path(path).is_file()


def safe_load(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint without running code from the file: ``torch.load`` restricted to
    tensors, containers and the metadata classes of official checkpoints, or a ``.safetensors``
    file (:mod:`gcut3r.weights_file`, no pickle at all). ``hf://ORG/REPO[@REV]/FILE`` names are
    fetched through the Hugging Face cache first (:mod:`gcut3r.hub`).

    Raises:
        FileNotFoundError: no such file (the message says where official checkpoints come from).
        CheckpointError: the pickle refers to anything but tensors, containers and the OmegaConf
            metadata classes of official checkpoints.
    """
    from gcut3r.hub import resolve_checkpoint
    from gcut3r.weights_file import is_safetensors, read_safetensors

    path = resolve_checkpoint(path)
    if not path.is_file():
        raise MissingFileError(f"no checkpoint at {str(path)!r}. {OFFICIAL_CHECKPOINTS_HINT}")
    if is_safetensors(path):
        return read_safetensors(path, map_location)
    try:
        obj = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        if "omegaconf" not in str(err) and "argparse" not in str(err):
            raise _refused(path, err) from None
        try:
            with torch.serialization.safe_globals(_OMEGACONF_GLOBALS):
                obj = torch.load(path, map_location=map_location, weights_only=True)
        except pickle.UnpicklingError as err2:
            raise _refused(path, err2) from None
    except (RuntimeError, EOFError, OSError) as err:
        raise CheckpointError(f"{str(path)!r} is not a readable PyTorch checkpoint: {err}") from None
    if not isinstance(obj, Mapping):
        raise CheckpointError(f"{str(path)!r} holds a {type(obj).__name__}, expected a dict with a 'model' state dict")
    return dict(obj)


def _refused(path: Path, err: Exception) -> CheckpointError:
    """The refusal, naming the global the pickle asked for (torch's advice to retry with
    ``weights_only=False`` is exactly what gcut3r never does, so it is not repeated)."""
    found = re.findall(r"GLOBAL ([\w.]+)", str(err))
    what = f"refers to {found[0]}" if found else "refers to code"
    return CheckpointError(
        f"refused to load {str(path)!r}: its pickle {what}, outside the weights-only allow-list "
        "(tensors, containers, numbers, strings). gcut3r never executes code from checkpoint files. If the file "
        "is yours and trusted, re-save only its tensors: torch.save({'model': state_dict, 'args': {'model': "
        "model_string}}, path)."
    )


# ---------------------------------------------------------------------------------------------
# layouts


def _args_field(args: Any, key: str) -> Any:
    if args is None:
        return None
    if isinstance(args, Mapping):
        return args.get(key)
    if isinstance(args, InertDictConfig | InertNamespace):
        try:
            return getattr(args, key)
        except AttributeError:
            return None
    return getattr(args, key, None)


def from_lightning(ckpt: dict[str, Any]) -> dict[str, Any]:
    """A checkpoint written by ``gcut3r fit`` (Lightning: ``state_dict`` with ``model.`` keys plus
    ``gcut3r`` metadata) in gcut3r's own layout; other checkpoints are returned unchanged."""
    meta = ckpt.get("gcut3r")
    if not (isinstance(meta, Mapping) and isinstance(ckpt.get("state_dict"), Mapping)):
        return ckpt
    sd = {k[len("model.") :]: v for k, v in ckpt["state_dict"].items() if k.startswith("model.")}
    return {"gcut3r_format": FORMAT_VERSION, "config": meta["config"], "guidance": meta.get("guidance"), "model": sd}


def check_format(ckpt: Mapping[str, Any], source: str | os.PathLike | None = None) -> None:
    """Refuse a gcut3r checkpoint of a format version this gcut3r does not read."""
    version = ckpt.get("gcut3r_format")
    if version is not None and (type(version) is not int or version != FORMAT_VERSION):
        raise CheckpointError(
            f"{_name(source)}gcut3r_format {version!r} is not a checkpoint format this gcut3r reads "
            f"(version {FORMAT_VERSION}); write the file again with this version's `gcut3r export`"
        )


def _name(source: str | os.PathLike | None) -> str:
    return f"{str(source)!r}: " if source is not None else ""


def config_from_checkpoint(
    ckpt: Mapping[str, Any], source: str | os.PathLike | None = None, **overrides: Any
) -> CUT3RConfig:
    """The architecture stored in a loaded checkpoint dict (gcut3r, Lightning or official layout).

    Args:
        ckpt: The dict :func:`safe_load` returned.
        source: The file it came from, named in errors.
        **overrides: CUT3RConfig fields to change.

    Raises:
        CheckpointError: one line naming the file and the field: an unknown format version, a
            field of the wrong type or beyond :data:`gcut3r.backbone.config.CONFIG_LIMITS`.
    """
    ckpt = from_lightning(dict(ckpt))
    check_format(ckpt, source)
    if ckpt.get("gcut3r_format") is not None:
        if not isinstance(ckpt.get("config"), Mapping):
            raise CheckpointError(f"{_name(source)}its 'config' is not a mapping of CUT3RConfig fields")
        config = dict(ckpt["config"])
        config.update(overrides)
        return _from_file(source, "config", lambda: CUT3RConfig.from_dict(config))
    args = ckpt.get("args")
    model_string = _args_field(args, "model")
    if not isinstance(model_string, str):
        raise CheckpointError(
            f"{_name(source)}checkpoint has no model description: expected ckpt['config'] (gcut3r) or "
            "ckpt['args'].model (official CUT3R constructor string)"
        )
    dpt = _args_field(args, "dpt_overrides")
    if dpt is not None and not isinstance(dpt, Mapping):
        dpt = _plain(dpt)
    try:
        return config_from_official_args(model_string, dpt_overrides=dpt, **overrides)
    except ValueError as err:  # the string is the checkpoint's: a bad file, not a bug
        raise CheckpointError(f"{_name(source)}the checkpoint's model description cannot be used: {err}") from None


def guidance_from_checkpoint(ckpt: Mapping[str, Any], source: str | os.PathLike | None = None) -> GuidanceConfig | None:
    """The :class:`GuidanceConfig` a gcut3r checkpoint stores (None for plain CUT3R), checked
    like :func:`config_from_checkpoint` (including its ``modality_args``)."""
    ckpt = from_lightning(dict(ckpt))
    stored = ckpt.get("guidance") if ckpt.get("gcut3r_format") is not None else None
    if stored is None:
        return None
    if not isinstance(stored, Mapping):
        raise CheckpointError(f"{_name(source)}its 'guidance' is not a mapping of GuidanceConfig fields")
    return _from_file(source, "guidance", lambda: GuidanceConfig.from_dict(dict(stored)))


def _from_file(source: str | os.PathLike | None, what: str, build: Any) -> Any:
    """``build()``, with a configuration error reported as the file's (one line)."""
    try:
        return build()
    except ConfigError as err:
        raise CheckpointError(f"{_name(source)}the checkpoint's {what} is refused: {err}") from None


def official_state_dict(state_dict: Mapping[str, Tensor]) -> dict[str, Tensor]:
    """Apply the official loader's key conventions: strip a ``module.`` prefix present on every
    key (DDP), and fill missing ``dec_blocks_state.*`` from ``dec_blocks.*`` (CroCo/DUSt3R-style
    initialisation of the state decoder)."""
    sd = dict(state_dict)
    if sd and all(k.startswith("module.") for k in sd):
        sd = {k[len("module.") :]: v for k, v in sd.items()}
    if not any(k.startswith("dec_blocks_state.") for k in sd):
        for k, v in list(sd.items()):
            if k.startswith("dec_blocks."):
                sd["dec_blocks_state." + k[len("dec_blocks.") :]] = v
    return sd


#: Storage dtypes a floating-point parameter may have in a file (cast to the model's on load).
FLOAT_STORAGE = (torch.float32, torch.float16, torch.bfloat16, torch.float64)
#: The most parameters a checkpoint's config may ask for (4e9: 16 GB in float32, five times the
#: released 512 model), checked on the meta device before any memory is allocated.
MAX_PARAMETERS = 4_000_000_000


def state_dict_report(
    model: torch.nn.Module, state_dict: Mapping[str, Tensor], skip_prefix: str | None = None
) -> dict[str, list[str]]:
    """Every key of ``state_dict`` that ``model`` lacks, misses or has with another shape or an
    incompatible dtype (a float parameter stored as integers or booleans). ``model`` may live on
    the meta device: only names, shapes and dtypes are compared."""
    own = model.state_dict()
    if skip_prefix is not None:
        own = {k: v for k, v in own.items() if not k.startswith(skip_prefix)}
    missing = [k for k in own if k not in state_dict]
    unexpected = [k for k in state_dict if k not in own]
    mismatched = []
    for k, v in state_dict.items():
        if k not in own:
            continue
        if not isinstance(v, Tensor):
            mismatched.append(f"{k}: checkpoint {type(v).__name__} vs model tensor")
        elif tuple(v.shape) != tuple(own[k].shape):
            mismatched.append(f"{k}: checkpoint {tuple(v.shape)} vs model {tuple(own[k].shape)}")
        elif v.dtype != own[k].dtype and not (own[k].is_floating_point() and v.dtype in FLOAT_STORAGE):
            mismatched.append(f"{k}: checkpoint dtype {v.dtype} vs model {own[k].dtype}")
    return {"missing": missing, "unexpected": unexpected, "mismatched": mismatched}


def _raise_mismatch(report: dict[str, list[str]], source: str | os.PathLike | None = None) -> None:
    hint = ""
    if any(k.startswith(GUIDANCE_PREFIX) for k in report["unexpected"]):
        hint = "\n  (the checkpoint has G-CUT3R guidance parameters: load it with gcut3r.load_model(path))"
    what = f"checkpoint {str(source)!r}" if source is not None else "checkpoint"
    raise CheckpointError(f"{what} does not match the model:\n" + _format_report(report) + hint)


def load_state_dict_checked(
    model: torch.nn.Module, state_dict: Mapping[str, Tensor], strict: bool = True, skip_prefix: str | None = None
) -> dict[str, list[str]]:
    """Load weights and report every mismatch.

    Args:
        model: Destination.
        state_dict: Weights to load.
        strict: Raise on any mismatch.
        skip_prefix: Model keys with this prefix are not expected in ``state_dict`` (left as they are).

    Returns:
        ``{"missing": [...], "unexpected": [...], "mismatched": [...]}`` (all empty when strict
        loading succeeds); tensors of another shape or dtype are not loaded.

    Raises:
        CheckpointError: in strict mode, if any key is missing, unexpected or of another shape or
            dtype; the message lists them.
    """
    report = state_dict_report(model, state_dict, skip_prefix)
    if strict and any(report.values()):
        _raise_mismatch(report)
    bad = {m.split(":")[0] for m in report["mismatched"]}
    loadable = {k: v for k, v in state_dict.items() if k not in bad and k not in report["unexpected"]}
    model.load_state_dict(loadable, strict=False)
    return report


def _block_lists(config: CUT3RConfig, guidance: GuidanceConfig | None) -> dict[str, int]:
    """State-dict prefixes of the repeated blocks and how many the configs imply."""
    lists = {
        "enc_blocks": config.enc_depth,
        "enc_blocks_ray_map": config.ray_enc_depth,
        "dec_blocks": config.dec_depth,
        "dec_blocks_state": config.dec_depth,
    }
    if guidance is not None and guidance.fusion != "pow3r":
        if guidance.shared_encoder:
            lists[GUIDANCE_PREFIX + "shared_blocks"] = guidance.encoder_depth
        for name in guidance.modalities:
            args = guidance.modality_args.get(name, {})
            depth = 0 if guidance.shared_encoder else guidance.encoder_depth
            lists[f"{GUIDANCE_PREFIX}modalities.{name}.blocks"] = args.get("encoder_depth", depth)
    return lists


def check_size(config: CUT3RConfig, state_dict: Mapping[str, Any], strict: bool, source: str | os.PathLike) -> None:
    """Refuse, from the config alone, a model beyond :data:`MAX_PARAMETERS` or (strict) one that
    needs more values than the file's tensors hold."""
    floor = config.parameter_floor()
    if floor > MAX_PARAMETERS:
        raise CheckpointError(
            f"{str(source)!r}: its config asks for more than {floor:,} parameters; gcut3r builds at most {MAX_PARAMETERS:,}"
        )
    held = sum(v.numel() for v in state_dict.values() if isinstance(v, Tensor))
    if strict and held < floor:
        raise CheckpointError(
            f"{str(source)!r}: its config needs at least {floor:,} weights but its tensors hold {held:,}; the config "
            "and the weights do not belong together"
        )


def check_block_counts(
    config: CUT3RConfig, guidance: GuidanceConfig | None, keys: set[str], source: str | os.PathLike
) -> None:
    """Refuse a file whose tensors do not hold the blocks its config implies, before the model
    is built (a 1 kB file claiming 60 blocks costs nothing to refuse)."""
    for prefix, count in _block_lists(config, guidance).items():
        found = {k[len(prefix) + 1 :].split(".")[0] for k in keys if k.startswith(prefix + ".")}
        if found != {str(i) for i in range(count)}:
            raise CheckpointError(
                f"{str(source)!r}: its config implies {count} blocks {prefix}.0..{count - 1}, but its tensors hold "
                f"{len(found)} ({', '.join(sorted(found, key=lambda x: (len(x), x))[:5]) or 'none'}); the config and "
                "the weights do not belong together"
            )


def _format_report(report: dict[str, list[str]], limit: int = 20) -> str:
    lines = []
    for name, keys in report.items():
        if keys:
            shown = ", ".join(keys[:limit]) + (f", ... ({len(keys) - limit} more)" if len(keys) > limit else "")
            lines.append(f"  {len(keys)} {name}: {shown}")
    return "\n".join(lines)


def load_model(
    path: str | os.PathLike,
    map_location: str | torch.device = "cpu",
    strict: bool = True,
    guidance: GuidanceConfig | Mapping[str, Any] | str | None = "auto",
    drop_guidance: bool = False,
    **overrides: Any,
) -> CUT3R:
    """Load CUT3R or G-CUT3R in eval mode from an official or a gcut3r checkpoint.

    Args:
        path: ``.pth`` / Lightning ``.ckpt`` / ``.safetensors`` file, or ``hf://ORG/REPO[@REV]/FILE``
            on the Hugging Face Hub (through its cache; ``HF_HUB_OFFLINE=1`` is honoured).
        map_location: Device for the weights.
        strict: Require every key to match (the default); with False, load what matches and keep
            the rest randomly initialised (the mismatches are in ``model.load_report``).
        guidance: ``"auto"`` (default): the model the checkpoint holds (CUT3R for official files,
            G-CUT3R for guided ones). ``None``: plain CUT3R. A :class:`GuidanceConfig` (or its dict):
            G-CUT3R with that guidance — from a plain checkpoint the guidance starts fresh (zero
            fusion layers, so outputs equal CUT3R's), from a guided one it must match.
        drop_guidance: With ``guidance=None``, load a G-CUT3R checkpoint's CUT3R part and drop its
            guidance parameters (otherwise that is refused).
        **overrides: CUT3RConfig numerics fields, e.g. ``encoder_qk_fp16=False``.

    Example:
        >>> model = gcut3r.load_model("checkpoints/cut3r_512_dpt_4_64.pth")  # doctest: +SKIP
        >>> paper = GuidanceConfig(modalities=("intrinsics", "pose", "depth"))
        >>> guided = gcut3r.load_model("checkpoints/cut3r_512_dpt_4_64.pth", guidance=paper)  # doctest: +SKIP
    """
    ckpt = from_lightning(safe_load(path, map_location=map_location))
    if "model" not in ckpt or not isinstance(ckpt["model"], Mapping):
        raise CheckpointError(f"{str(path)!r} has no 'model' state dict (keys: {sorted(map(str, ckpt))[:10]})")
    config = config_from_checkpoint(ckpt, path, **overrides)
    odd = [k for k, v in ckpt["model"].items() if not (isinstance(k, str) and isinstance(v, Tensor))]
    if odd:
        raise CheckpointError(f"{str(path)!r}: its state dict entry {odd[0]!r} is not a named tensor")
    own_format = ckpt.get("gcut3r_format") is not None
    state_dict = dict(ckpt["model"]) if own_format else official_state_dict(ckpt["model"])
    guided_keys = [k for k in state_dict if k.startswith(GUIDANCE_PREFIX)]
    stored = guidance_from_checkpoint(ckpt, path) if isinstance(guidance, str) else None
    target = _target_guidance(guidance, stored)
    if target is None and guided_keys:
        if not drop_guidance:
            raise CheckpointError(
                f"{str(path)!r} is a G-CUT3R checkpoint ({len(guided_keys)} guidance tensors) but a plain CUT3R "
                "was asked for; load it with guidance='auto' (the default), or pass drop_guidance=True to keep "
                "only its CUT3R part"
            )
        state_dict = {k: v for k, v in state_dict.items() if not k.startswith(GUIDANCE_PREFIX)}
    fresh_guidance = target is not None and not guided_keys  # a CUT3R checkpoint into G-CUT3R
    skip = GUIDANCE_PREFIX if fresh_guidance else None
    check_size(config, state_dict, strict, path)
    if strict:
        check_block_counts(config, None if fresh_guidance else target, set(state_dict), path)
    model = _build_on_meta(config, target, path)
    report = state_dict_report(model, state_dict, skip_prefix=skip)
    if strict and any(report.values()):
        _raise_mismatch(report, path)
    model = model.to_empty(device=map_location)
    load_state_dict_checked(model, state_dict, strict=strict, skip_prefix=skip)
    if fresh_guidance:  # check and load the CUT3R part, start the guidance fresh
        with torch.no_grad():
            model.guidance.reset_parameters()
    if not strict and (report["missing"] or report["mismatched"]):
        _reinit_missing(model, report)
    model.load_report = report  # type: ignore[attr-defined]
    return model.eval()


def _target_guidance(
    guidance: GuidanceConfig | Mapping[str, Any] | str | None, stored: GuidanceConfig | None
) -> GuidanceConfig | None:
    """The guidance :func:`load_model` builds: the stored one for ``"auto"``, else the asked one."""
    if isinstance(guidance, str):
        if guidance != "auto":
            raise ConfigError(f"guidance must be 'auto', None or a GuidanceConfig, got {guidance!r}")
        return stored
    if guidance is None or isinstance(guidance, GuidanceConfig):
        return guidance
    return GuidanceConfig.from_dict(dict(guidance))


def _build_on_meta(config: CUT3RConfig, guidance: GuidanceConfig | None, source: str | os.PathLike) -> CUT3R:
    """The model of a checkpoint's configs on the meta device (no memory), refused beyond
    :data:`MAX_PARAMETERS` or when the configs do not fit together (one line naming the file)."""
    with torch.device("meta"):
        model = _from_file(
            source, "configuration", lambda: CUT3R(config) if guidance is None else GCUT3R(config, guidance)
        )
    n = sum(p.numel() for p in model.parameters())
    if n > MAX_PARAMETERS:
        raise CheckpointError(
            f"{str(source)!r}: its config asks for {n:,} parameters, more than gcut3r builds ({MAX_PARAMETERS:,})"
        )
    return model


def _reinit_missing(model: CUT3R, report: dict[str, list[str]]) -> None:
    """Give keys absent from a non-strict checkpoint a real random initialisation (they were
    allocated uninitialised by ``to_empty``)."""
    fresh_model = CUT3R(model.config) if not isinstance(model, GCUT3R) else GCUT3R(model.config, model.guidance_config)
    fresh = fresh_model.to(model.device).state_dict()
    names = set(report["missing"]) | {m.split(":")[0] for m in report["mismatched"]}
    with torch.no_grad():
        own = model.state_dict()
        for k in names:
            own[k].copy_(fresh[k])


def save_model(
    model: CUT3R,
    path: str | os.PathLike,
    extra: Mapping[str, Any] | None = None,
    dtype: torch.dtype | None = None,
) -> None:
    """Write a gcut3r checkpoint: config (and guidance config for G-CUT3R), state dict and
    optional plain-data metadata.

    Args:
        model: CUT3R or G-CUT3R.
        path: Output ``.pth`` (a torch pickle of tensors and plain data) or ``.safetensors``
            (tensors, the configs as JSON metadata: :mod:`gcut3r.weights_file`); written to a
            temporary name, then moved into place.
        extra: Plain-data metadata stored under ``"extra"``.
        dtype: Store floating-point tensors in this dtype (e.g. ``torch.float16``: half the file);
            :func:`load_model` casts them back to the model's float32 parameters. None: as they are.
    """
    state = model.state_dict()
    if dtype is not None:
        state = {k: v.to(dtype) if v.is_floating_point() else v for k, v in state.items()}
    payload: dict[str, Any] = {
        "gcut3r_format": FORMAT_VERSION,
        "config": model.config.to_dict(),
        "model": state,
    }
    if isinstance(model, GCUT3R):
        payload["guidance"] = model.guidance_config.to_dict()
    if extra:
        payload["extra"] = dict(extra)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    from gcut3r.weights_file import is_safetensors, write_safetensors

    if is_safetensors(path):
        write_safetensors(payload, Path(path))
        return
    tmp = Path(str(path) + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)
