"""``docs/reproducing.md`` runs as written: every command line of the page parses (training lines
through LightningCLI with ``--print_config``, the others through the console script's parsers), the
Table-3 data overlay's datamodule streams only Waymo and ScanNet++ with four consecutive held-out
views when fed shards the page's own convert lines wrote, and the baseline overlay builds a model
without guidance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import webdataset as wds
import yaml

REPO = Path(__file__).parents[1]
PAGE = REPO / "docs" / "reproducing.md"
TABLES = ("tab:metrics_3d", "tab:metrics_videodepth", "tab:metrics_relpose", "tab:ablation_pow3r", "table:datasets")


def page_commands() -> list[list[str]]:
    """The command lines of the page's ```bash blocks (:func:`tests.test_docs_commands.bash_lines`)."""
    from tests.test_docs_commands import bash_lines

    return bash_lines(PAGE)


COMMANDS = page_commands()
LIGHTNING = [c for c in COMMANDS if c[1] in ("fit", "validate", "test")]


def test_the_page_covers_every_table_and_verb():
    text = PAGE.read_text(encoding="utf-8")
    assert all(label in text for label in TABLES)
    assert all(c[0] == "gcut3r" for c in COMMANDS), [c for c in COMMANDS if c[0] != "gcut3r"]
    verbs = {c[1] for c in COMMANDS}
    assert {"fit", "test", "eval", "export", "shards", "inspect"} <= verbs
    suites = {c[2] for c in COMMANDS if c[1] == "eval"}
    assert suites == {"mv_recon", "video_depth", "relpose"}
    assert len(LIGHTNING) >= 12


def _root_dir(cmd: list[str]) -> str | None:
    """The ``--trainer.default_root_dir`` given on the line, if any."""
    for i, token in enumerate(cmd):
        if token == "--trainer.default_root_dir":
            return cmd[i + 1]
        if token.startswith("--trainer.default_root_dir="):
            return token.split("=", 1)[1]
    return None


@pytest.mark.parametrize("cmd", LIGHTNING, ids=[" ".join(c[1:])[-90:] for c in LIGHTNING])
def test_training_lines_compose(cmd, capsys, monkeypatch):
    from gcut3r.train.cli import run

    monkeypatch.chdir(REPO)
    with pytest.raises(SystemExit) as exit_info:
        run([*cmd[1:], "--print_config"])
    assert exit_info.value.code in (None, 0), cmd
    config = yaml.safe_load(capsys.readouterr().out)
    assert config["model"]["class_path"] == "gcut3r.train.module.GCUT3RModule"
    root = config["trainer"]["default_root_dir"]
    if _root_dir(cmd) is not None:
        assert root == _root_dir(cmd)
    if "--ckpt_path" in cmd:  # a test line reads the checkpoint of the run it names
        ckpt = cmd[cmd.index("--ckpt_path") + 1]
        assert ckpt == f"{root}/checkpoints/last.ckpt", (ckpt, root)
    files = [Path(cmd[i + 1]).stem for i, t in enumerate(cmd) if t == "--config"]
    guidance = config["model"]["init_args"]["guidance"]
    if "baseline_no_guidance" in files:
        assert guidance is None and config["model"]["init_args"]["val_prior_sets"] == ["none"]
    else:
        assert guidance["modalities"] == ["intrinsics", "pose", "depth"]
        assert guidance["fusion"] == {"fusion_conv": "conv", "fusion_pow3r": "pow3r"}.get(files[-1], "zeroconv")
    data = config["data"]["init_args"]
    if "table3_data" in files:
        assert [d["name"] for d in data["datasets"]] == ["waymo", "scannetpp"]
        assert all(d["consecutive"] for d in data["val_datasets"] + data["test_datasets"])
    else:
        assert len(data["datasets"]) == 12
    if "size_224_linear" in files:
        assert config["model"]["init_args"]["init_checkpoint"].endswith("cut3r_224_linear_4.pth")
        assert data["resolutions"] == [[224, 224]]


def test_train_lines_write_to_distinct_roots(capsys, monkeypatch):
    """Two fit lines of the page never share an output folder (checkpoints would mix)."""
    from gcut3r.train.cli import run

    monkeypatch.chdir(REPO)
    roots = []
    for cmd in (c for c in LIGHTNING if c[1] == "fit"):
        with pytest.raises(SystemExit):
            run([*cmd[1:], "--print_config"])
        roots.append(yaml.safe_load(capsys.readouterr().out)["trainer"]["default_root_dir"])
    assert len(roots) == len(set(roots)), roots


@pytest.mark.parametrize(
    "cmd", [c for c in COMMANDS if c[1] not in ("fit", "validate", "test")], ids=lambda c: " ".join(c[1:4])
)
def test_other_lines_parse(cmd):
    from gcut3r.cli import build_parser
    from workflows.cli import add_app_verbs

    if cmd[1] == "shards":
        from datamodules.cli import build_parser as shards_parser

        args = shards_parser().parse_args(cmd[2:])
        assert args.verb in ("convert", "info")
        return
    args = build_parser(app_verbs=add_app_verbs).parse_args(cmd[1:])
    if cmd[1] == "eval":
        from gcut3r.eval.protocols import get_protocol

        assert args.protocol == "paper"
        assert get_protocol(args.suite, args.protocol).name == "paper"


# ---------------------------------------------------------------------- Table 3's data, end to end
def _convert_lines(dataset: str) -> list[list[str]]:
    return [c for c in COMMANDS if c[1:3] == ["shards", "convert"] and c[c.index("--dataset") + 1] == dataset]


def test_table3_data_streams_waymo_and_scannetpp_with_consecutive_held_out_views(tmp_path, capsys, monkeypatch):
    import sys

    sys.path.insert(0, str(REPO / "tests" / "data"))
    from fake_trees import scannetpp, waymo

    from datamodules.mix import DatasetSpec, MixDataModule
    from datamodules.shards.format import decode_clip
    from gcut3r.train.cli import run
    from workflows.cli import main

    # the processed roots the page names, with the official split lists
    segments = tuple(f"segment-{k}000_{k}00_000_{k}20_000_with_camera_labels.tfrecord" for k in (1, 2, 3))
    waymo(tmp_path / "data" / "processed_waymo", segments=segments)
    (tmp_path / "data" / "processed_waymo" / "splits").mkdir()
    (tmp_path / "data" / "processed_waymo" / "splits" / "validation.txt").write_text(f"{segments[2]}\n")
    scenes = ("0a5c013435", "1b2c3d4e5f", "7e8f9a0b1c")
    root = tmp_path / "data" / "processed_scannetpp"
    root.mkdir(parents=True)
    scannetpp(root, scenes=scenes, splits={"train": list(scenes[:2]), "val": [scenes[2]]})
    held_out = {segments[2].removesuffix("_with_camera_labels.tfrecord"), scenes[2]}

    # the page's convert lines for the two datasets (one worker on this machine)
    monkeypatch.chdir(tmp_path)
    lines = _convert_lines("waymo") + _convert_lines("scannetpp")
    assert len(lines) == 4
    for cmd in lines:
        cmd = [("1" if cmd[i - 1] == "--workers" else t) for i, t in enumerate(cmd)]
        assert main(cmd[1:]) == 0, cmd
    capsys.readouterr()

    # the data section LightningCLI resolves for the Table-3 fit line
    (fit,) = [c for c in LIGHTNING if c[1] == "fit" and c[-1] == "recipes/paper/table3_data.yaml"]
    monkeypatch.chdir(REPO)
    with pytest.raises(SystemExit):
        run([*fit[1:], "--print_config"])
    data = yaml.safe_load(capsys.readouterr().out)["data"]["init_args"]
    monkeypatch.chdir(tmp_path)
    specs = {k: [DatasetSpec(**d) for d in data[k]] for k in ("datasets", "val_datasets", "test_datasets")}
    dm = MixDataModule(
        specs["datasets"],
        val_datasets=specs["val_datasets"],
        test_datasets=specs["test_datasets"],
        num_views=data["num_views"],
        resolutions=[(32, 16)],  # the fake frames are 24 x 32
        val_resolution=(32, 16),
        batch_size=2,
        num_workers=0,
        shuffle_buffer=4,
        aug_crop=0,
    )
    dm.setup("fit")
    seen = set()
    for _, batch in zip(range(20), dm.train_dataloader(), strict=False):
        seen |= set(batch.views[0]["dataset"])
        assert all(v["img"].shape[-2:] == (16, 32) for v in batch.views)
    assert seen == {"waymo", "scannetpp"}

    clips = {}
    for directory in ("shards_val/waymo", "shards_val/scannetpp"):
        for tar in sorted((tmp_path / directory).glob("*.tar")):
            for sample in wds.WebDataset(str(tar), shardshuffle=False, empty_check=False):
                clip = decode_clip(sample)
                clips[clip.clip] = clip
    assert {c.scene.split("/")[0] for c in clips.values()} == held_out  # only the held-out scenes
    for loader in (dm.val_dataloader(), dm.test_dataloader()):
        checked = 0
        for batch in loader:
            for b, label in enumerate(batch.views[0]["label"]):
                ids = clips[label].frame_ids
                positions = [ids.index(v["instance"][b]) for v in batch.views]
                assert positions == list(range(positions[0], positions[0] + 4)), (label, positions)
                checked += 1
        assert checked == len(clips) >= 3  # every held-out clip once: Waymo's camera and ScanNet++'s two sequences


def test_the_baseline_overlay_builds_plain_cut3r(tmp_path, capsys, monkeypatch):
    """The baseline's model section, on the tiny preset without the official checkpoint: no guidance."""
    from gcut3r.train.cli import run
    from gcut3r.train.module import GCUT3RModule

    (fit,) = [c for c in LIGHTNING if c[1] == "fit" and c[-1] == "runs/baseline_512"]
    monkeypatch.chdir(REPO)
    with pytest.raises(SystemExit):
        run([*fit[1:], "--print_config"])
    model = yaml.safe_load(capsys.readouterr().out)["model"]["init_args"]
    assert model["guidance"] is None
    model.update(preset="cut3r_tiny_dpt", init_checkpoint=None, gradient_checkpointing=False)
    module = GCUT3RModule(**model)
    assert not any("guidance" in name for name, _ in module.model.named_parameters())
    assert module.model.__class__.__name__ == "CUT3R"
    views = [{"img": torch.zeros(1, 3, 32, 32), "true_shape": torch.tensor([[32, 32]])} for _ in range(2)]
    module.model.eval()
    with torch.no_grad():
        out = module.model.forward_sequence(views)
    assert len(out) == 2 and np.isfinite(out[0]["pts3d_in_self_view"].numpy()).all()
