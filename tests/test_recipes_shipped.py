"""Recipes are found from any folder: a path that exists wins, else the shipped recipes
(``gcut3r/recipes.py``); ``--config demo`` works for the LightningCLI verbs, the demo and ablate."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcut3r.recipes import resolve_config_args, resolve_recipe, shipped_recipes
from workflows.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_the_shipped_recipes_are_the_checkouts():
    assert shipped_recipes() == ROOT / "recipes"


def test_names_resolve_to_shipped_recipes_and_existing_files_win(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    demo = str(ROOT / "recipes" / "demo.yaml")
    assert resolve_recipe("demo") == resolve_recipe("demo.yaml") == resolve_recipe("recipes/demo.yaml") == demo
    conv = ROOT / "recipes" / "ablations" / "demo_fusion_conv.yaml"
    assert (
        resolve_recipe("recipes/ablations/demo_fusion_conv.yaml")
        == resolve_recipe("ablations/demo_fusion_conv")
        == str(conv)
    )
    assert resolve_recipe("nope.yaml") == "nope.yaml"  # the reader reports it
    (tmp_path / "recipes").mkdir()
    (tmp_path / "recipes" / "demo.yaml").write_text("seed_everything: 1\n")
    assert resolve_recipe("recipes/demo.yaml") == "recipes/demo.yaml"  # the user's file wins
    assert resolve_config_args(["fit", "--config", "demo", "--config=paper/table3_data", "-c", "x", "--y=z"]) == [
        "fit",
        "--config",
        demo,
        "--config=" + str(ROOT / "recipes" / "paper" / "table3_data.yaml"),
        "-c",
        "x",
        "--y=z",
    ]


def test_fit_config_by_name_from_another_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as done:
        main(["fit", "--config", "demo", "--print_config"])
    assert done.value.code in (0, None)
    printed = capsys.readouterr().out
    assert "init_checkpoint: workflows/demo/assets/cut3r_tiny_base.pth" in printed
    assert "urls: runs/demo/shards/train" in printed


def test_ablate_spec_by_its_recipes_path_from_another_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["ablate", "--spec", "recipes/ablate/demo_table3.yaml", "--dry-run"]) == 0
    printed = capsys.readouterr().out
    assert f"--config {ROOT / 'recipes' / 'ablations' / 'demo_fusion_conv.yaml'}" in printed
    assert not (tmp_path / "runs").exists()
