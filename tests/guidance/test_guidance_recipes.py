"""The paper recipe is the paper (pose X^P = t with 3 channels, the explicit values), and every
overlay changes exactly the keys it names: parsed by the real LightningCLI parser, compared leaf by
leaf with the paper recipe."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml
from jsonargparse import ArgumentParser

import gcut3r
from gcut3r.guidance import GCUT3R, GuidanceConfig
from gcut3r.train.cli import run
from modalities import paper_guidance

RECIPES = Path(__file__).parents[2] / "recipes"
PAPER = RECIPES / "gcut3r_512_all_priors.yaml"
OVERLAYS = sorted(
    [
        *(p for p in (RECIPES / "ablations").glob("*.yaml") if not p.stem.startswith("demo_")),
        *(RECIPES / "overlays").glob("*.yaml"),
        *(RECIPES / "paper").glob("*.yaml"),
    ]
)


_RESOLVED: dict[tuple[Path, ...], dict] = {}


def resolved(capsys, *files: Path) -> dict:
    """The full configuration LightningCLI builds from ``files`` (``--print_config``; cached)."""
    if files not in _RESOLVED:
        with pytest.raises(SystemExit) as exit_info:
            run(["fit", *(x for f in files for x in ("--config", str(f))), "--print_config"])
        assert exit_info.value.code in (None, 0), files
        _RESOLVED[files] = yaml.safe_load(capsys.readouterr().out)
    return _RESOLVED[files]


def leaves(tree, prefix: str = "") -> dict[str, object]:
    """{dotted path: value} of a nested dict (lists and scalars are leaves)."""
    if isinstance(tree, dict) and tree:
        out = {}
        for k, v in tree.items():
            out.update(leaves(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: tree}


def test_paper_guidance_is_the_paper():
    parser = ArgumentParser()
    parser.add_argument("--guidance", type=GuidanceConfig)
    path = RECIPES / "guidance" / "paper.yaml"
    guidance = parser.instantiate(parser.parse_args(["--guidance", str(path)])).guidance
    assert guidance == GuidanceConfig.from_dict(yaml.safe_load(path.read_text())) == paper_guidance()
    assert guidance.modalities == ("intrinsics", "pose", "depth")
    assert (guidance.encoder_depth, guidance.taps, guidance.fusion) == (4, (0, 1, 2, 3, 4), "zeroconv")
    assert not guidance.shared_encoder
    with torch.device("meta"):
        model = GCUT3R(gcut3r.get_preset("cut3r_512_dpt"), guidance)
    stems = {n: m.stem.in_channels for n, m in model.guidance.modalities.items()}
    assert stems == {"intrinsics": 3, "pose": 3, "depth": 2}  # X^K rays, X^P = t, X^D = [D; M]
    widths = {m.stem.out_channels for m in model.guidance.modalities.values()}
    assert widths == {768} and all(len(m.blocks) == 4 for m in model.guidance.modalities.values())
    assert all(m.blocks[0].attn.num_heads == 12 for m in model.guidance.modalities.values())
    assert len(model.guidance.zero_convs) == 5


def test_paper_recipe_explicit_values(capsys):
    cfg = resolved(capsys, PAPER)
    init = cfg["model"]["init_args"]
    assert init["init_checkpoint"].endswith("cut3r_512_dpt_4_64.pth")
    assert init["loss"]["rgb_weight"] == 0.0  # the paper's objective: L_point + L_pose
    assert init["optim"]["lr"] == 1e-5
    assert init["guidance"]["modality_args"]["pose"] == {"rotation": "none"}
    data = cfg["data"]["init_args"]
    assert data["num_views"] == 4
    assert len(data["datasets"]) == 12 and {d["samples_per_epoch"] for d in data["datasets"]} == {10_000}
    assert cfg["trainer"]["devices"] == 4


@pytest.mark.parametrize("overlay", OVERLAYS, ids=[f"{p.parent.name}/{p.stem}" for p in OVERLAYS])
def test_overlay_changes_only_what_it_names(overlay, capsys):
    base = leaves(resolved(capsys, PAPER))
    composed = leaves(resolved(capsys, PAPER, overlay))
    named = set(leaves(yaml.safe_load(overlay.read_text())))

    def is_named(path: str) -> bool:
        return any(path == n or path.startswith(n + ".") or n.startswith(path + ".") for n in named)

    changed = {p for p in base.keys() | composed.keys() if base.get(p, "<absent>") != composed.get(p, "<absent>")}
    assert changed, f"{overlay.name} changes nothing"
    assert changed - {"trainer.default_root_dir"}, f"{overlay.name} only moves the run"
    unexpected = sorted(p for p in changed if not is_named(p))
    assert not unexpected, f"{overlay.name} changes keys it does not name: {unexpected}"


def test_overlays_write_to_their_own_folders():
    roots = {}
    for path in OVERLAYS:
        root = (yaml.safe_load(path.read_text()).get("trainer") or {}).get("default_root_dir")
        assert root, f"{path} must set trainer.default_root_dir (else it writes into the paper run's folder)"
        assert root not in roots, f"{path} and {roots[root]} share {root}"
        roots[root] = path
    assert "runs/gcut3r_512" not in roots


def test_each_axis_has_an_overlay():
    names = {p.stem for p in OVERLAYS}
    assert {"fusion_conv", "fusion_pow3r", "taps_first", "taps_all12", "shared_encoder", "only_depth"} <= names
    assert {"pose_canonical_rays", "official_rgb_loss", "stem_pre_conv", "shared_zero_conv", "exact_priors"} <= names
    assert {"baseline_no_guidance", "size_224_linear"} <= names
    assert set(PLACEMENT_OVERLAYS) <= names


#: The fusion-placement overlays (gcut3r/guidance/placement.py) and the fields each one sets.
PLACEMENT_OVERLAYS = {
    "streams_pose_token": {"streams": ["image", "pose_token"]},
    "streams_state": {"streams": ["image", "state"]},
    "encoder_fusion": {"encoder_fusion": True},
    "encoder_fusion_only": {"encoder_fusion": True, "taps": []},
    "tap_levels_last": {"tap_levels": [4, 4, 4, 4, 4]},
}


def _guided_on_meta(capsys, preset: str, *files: Path) -> GCUT3R:
    guidance = GuidanceConfig.from_dict(resolved(capsys, *files)["model"]["init_args"]["guidance"])
    with torch.device("meta"):
        return GCUT3R(gcut3r.get_preset(preset), guidance)


@pytest.mark.parametrize("zero_conv", ["per_tap", "shared"])
@pytest.mark.parametrize("stem", sorted(PLACEMENT_OVERLAYS))
def test_placement_overlays_build_and_compose_with_the_zero_conv_axis(stem, zero_conv, capsys):
    files = [PAPER, RECIPES / "ablations" / f"{stem}.yaml"]
    if zero_conv == "shared":
        files.append(RECIPES / "overlays" / "shared_zero_conv.yaml")
    model = _guided_on_meta(capsys, "cut3r_512_dpt", *files)
    cfg = model.guidance_config
    assert {k: cfg.to_dict()[k] for k in PLACEMENT_OVERLAYS[stem]} == {
        k: tuple(v) if isinstance(v, list) else v for k, v in PLACEMENT_OVERLAYS[stem].items()
    }
    assert cfg.zero_conv == zero_conv
    per_stream = (len(cfg.taps) if zero_conv == "per_tap" else 1) if cfg.taps else 0
    assert len(model.guidance.zero_convs) == per_stream
    for stream in ("pose_token", "state"):
        convs = getattr(model.guidance, f"{stream}_convs", [])
        assert len(convs) == (per_stream if stream in cfg.streams else 0)
    assert hasattr(model.guidance, "encoder_conv") == cfg.encoder_fusion


DEMO_PLACEMENTS = {
    "demo_streams_pose_token": {"streams": ("image", "pose_token")},
    "demo_streams_state": {"streams": ("image", "state")},
    "demo_encoder_fusion": {"encoder_fusion": True},
    "demo_tap_levels_last": {"tap_levels": (3, 3, 3, 3)},
    "demo_taps_first": {"taps": (0,)},
    "demo_taps_first_two": {"taps": (0, 1)},
}


@pytest.mark.parametrize("stem", sorted(DEMO_PLACEMENTS))
def test_demo_placement_overlays_build_on_the_demo(stem, capsys):
    demo = RECIPES / "demo.yaml"
    base = GuidanceConfig.from_dict(resolved(capsys, demo)["model"]["init_args"]["guidance"])
    cfg = _guided_on_meta(capsys, "cut3r_tiny_dpt", demo, RECIPES / "ablations" / f"{stem}.yaml").guidance_config
    changed = {k: v for k, v in cfg.to_dict().items() if base.to_dict()[k] != v}
    assert changed == DEMO_PLACEMENTS[stem]
