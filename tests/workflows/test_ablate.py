"""``gcut3r ablate``: the statistics against a hand computation, the spec's one-line errors, the
output overlay, the launchers, and toy ablations end to end (real ``gcut3r fit`` / ``validate``
subprocesses on tiny shards): table, resume, refusal of a foreign spec."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
import sys
import types
from pathlib import Path

import pytest
from scipy import stats as scipy_stats

from workflows.ablate.cells import CellOutcome, CellTask
from workflows.ablate.measures import LightningMeasure, metrics_by_combination
from workflows.ablate.plan import Cell
from workflows.ablate.report import combination_order, markdown, write_csv
from workflows.ablate.stats import aggregate, mean_interval, paired_difference, verdict
from workflows.cli import main

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "recipes" / "demo.yaml"
CONV = ROOT / "recipes" / "ablations" / "demo_fusion_conv.yaml"


# ----------------------------------------------------------------------------- statistics


def _hand_interval(xs: list[float]) -> tuple[float, float]:
    n = len(xs)
    mean = sum(xs) / n
    s = math.sqrt(sum((x - mean) ** 2 for x in xs) / (n - 1))
    return mean, scipy_stats.t.ppf(0.975, n - 1) * s / math.sqrt(n)


def test_interval_and_paired_difference_equal_a_hand_computation():
    ref = {0: 1.0, 1: 1.2, 2: 0.9}
    cell = {0: 0.8, 1: 1.0, 2: 0.75}
    mean, half = _hand_interval(list(cell.values()))
    iv = mean_interval(list(cell.values()))
    assert iv.n == 3 and iv.mean == pytest.approx(mean, abs=1e-12) and iv.half == pytest.approx(half, abs=1e-12)
    assert (iv.low, iv.high) == pytest.approx((mean - half, mean + half), abs=1e-12)

    d = [cell[s] - ref[s] for s in (0, 1, 2)]  # -0.2, -0.2, -0.15
    d_mean, d_half = _hand_interval(d)
    p = paired_difference(cell, ref, "lower")
    assert p.seeds == (0, 1, 2)
    assert p.difference.mean == pytest.approx(d_mean, abs=1e-12)
    assert p.difference.half == pytest.approx(d_half, abs=1e-12)
    assert p.relative == pytest.approx(100 * d_mean / (sum(ref.values()) / 3), abs=1e-9)
    assert d_mean + d_half < 0 and p.verdict == "better"  # the interval excludes 0, lower is better
    assert paired_difference(cell, ref, "higher").verdict == "worse"

    # paired beats unpaired: the seeds vary a lot, the per-seed differences little
    unpaired_ref = mean_interval(list(ref.values()))
    assert unpaired_ref.low < iv.high  # the two intervals overlap, the paired one excludes 0

    mixed = paired_difference({0: 1.1, 1: 1.1, 2: 0.95}, ref, "lower")  # +0.1, -0.1, +0.05
    assert mixed.difference.contains(0.0) and mixed.verdict == "inconclusive"
    only = paired_difference({0: 0.5, 7: 2.0}, ref, "lower")  # one paired seed
    assert only.seeds == (0,) and not only.difference.defined and only.verdict == "inconclusive"
    single = mean_interval([0.7])
    assert single.n == 1 and single.mean == 0.7 and math.isnan(single.half) and not single.defined
    same = mean_interval([0.2, 0.2])  # zero spread: a degenerate interval at the mean
    assert (
        same.half == 0.0
        and verdict(same, "lower") == "worse"
        and verdict(mean_interval([0.0, 0.0]), "lower") == "inconclusive"
    )


def _results(cell: str, values: dict, seed: int, l2: float, views: list[float]) -> dict:
    metrics = {"L2": l2, **{f"L2/{i + 1}": v for i, v in enumerate(views)}}
    return {"cell": cell, "values": values, "seed": seed, "metrics": {"none": metrics, "KPD": dict(metrics)}}


def test_aggregate_tables_and_csv_from_fabricated_results(tmp_path):
    results = [
        _results("fusion=zeroconv", {"fusion": "zeroconv"}, 0, 1.0, [0.9, 1.1]),
        _results("fusion=zeroconv", {"fusion": "zeroconv"}, 1, 1.2, [1.1, 1.3]),
        _results("fusion=conv", {"fusion": "conv"}, 0, 0.8, [0.7, 0.9]),
        _results("fusion=conv", {"fusion": "conv"}, 1, 1.0, [0.9, 1.1]),
        _results("fusion=pow3r", {"fusion": "pow3r"}, 0, 0.9, [0.9, 0.9]),  # one seed only
    ]
    rows = aggregate(results, "fusion=zeroconv", lambda m: "lower")
    conv = next(r for r in rows if (r.cell, r.combo, r.metric) == ("fusion=conv", "none", "L2"))
    assert conv.per_seed == {0: 0.8, 1: 1.0}
    assert conv.paired is not None and conv.paired.difference.mean == pytest.approx(-0.2)
    assert conv.paired.difference.half == pytest.approx(0.0, abs=1e-12) and conv.paired.verdict == "better"
    ref = next(r for r in rows if (r.cell, r.combo, r.metric) == ("fusion=zeroconv", "none", "L2"))
    assert ref.is_reference and ref.paired is None
    text = markdown(rows, ["L2"], None, "t")
    assert "## L2 (lower is better)" in text
    assert "| none | fusion=zeroconv (reference) | 1.1000 ± " in text
    assert (
        "| none | fusion=pow3r | 0.9000 (n = 1: no interval) | 1 | -0.1000 (n = 1: no interval) | -10.0 % | inconclusive |"
        in text
    )
    write_csv(tmp_path / "a.csv", rows, ["fusion"])
    table = list(csv.DictReader((tmp_path / "a.csv").open()))
    row = next(r for r in table if r["cell"] == "fusion=conv" and r["combination"] == "KPD" and r["metric"] == "L2/1")
    assert row["fusion"] == "conv" and row["verdict"] == "better" and float(row["diff_mean"]) == pytest.approx(-0.2)
    assert combination_order(["KPD", "overall", "PD", "K", "none", "D", "KD", "P", "KP"]) == [
        "none", "K", "P", "D", "KP", "KD", "PD", "KPD", "overall"
    ]  # fmt: skip


def test_validate_metrics_split_by_combination():
    logged = {
        "val/none/L2": 1.0,
        "val/none/L2/1": 0.9,
        "val/none/loss": 3.0,
        "val/KPD/L2": 0.5,
        "val/KPD/loss": 2.0,
        "val/KPD/trans_err": 0.1,
        "val/heldout/KPD/L2": 0.5,
        "val/L2": 0.75,
        "train/loss": 9.0,
    }
    table = metrics_by_combination(logged, "val")
    assert table["none"] == {"L2": 1.0, "L2/1": 0.9, "loss": 3.0}
    assert table["KPD"] == {"L2": 0.5, "loss": 2.0, "trans_err": 0.1, "heldout/L2": 0.5}
    assert table["overall"] == {"L2": 0.75}


# ----------------------------------------------------------------------------- one-line errors


def _spec(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "spec.yaml"
    path.write_text(text)
    return path


GOOD = f"base: [{DEMO}]\naxes: {{fusion: {{zeroconv: base, conv: [{CONV}]}}}}\n"


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (GOOD + "seed: [0]\n", "unknown key 'seed'"),
        (GOOD.replace(str(CONV), "nope/missing.yaml"), "axes.fusion.conv: nope/missing.yaml does not exist"),
        (GOOD + "seeds: [0, a]\n", "seeds: expected a list of integers"),
        (GOOD + "seeds: [1, 1]\n", "seeds: [1, 1] repeats a seed"),
        (GOOD + "reference: {fusion: bogus}\n", "reference: axis 'fusion' has no value 'bogus'"),
        (GOOD + "reference: {lr: low}\n", "reference: no axis 'lr'"),
        (GOOD + "measure: bogus\n", "measure 'bogus': choose validate, test, demo or eval:<suite>"),
        (GOOD + "measure: eval:nope\n", "measure eval:nope: no such suite"),
        (GOOD + "measure: eval:relpose\n", "measure eval:relpose: measure_args need --data=ROOT"),
        (GOOD + "fit_args: [--trainer.default_root_dir=x]\n", "fit_args: --trainer.default_root_dir is set per cell"),
        (GOOD + "fit_args: [max_steps=3]\n", "fit_args: 'max_steps=3' is not an option"),
        (GOOD + "seed_args: [--seed_everything=0]\n", "seed_args: no argument holds {seed}"),
        (GOOD + "directions: {L2: up}\n", "directions.L2: 'up'; write lower or higher"),
        (GOOD.replace("zeroconv: base", "zero conv: base"), "'zero conv' is not a usable name"),
        ("axes: {fusion: {a: base}}\n", "base: no recipe file"),
        (GOOD + "axes: [fusion]\n", "axes: expected a mapping"),
        ("- a\n- b\n", "expected a mapping with the keys"),
        ("base: [\n", "not valid YAML"),
    ],
)
def test_bad_specs_are_one_line_errors_naming_the_key(tmp_path, capsys, text, expected):
    spec = _spec(tmp_path, text)
    assert main(["ablate", "--spec", str(spec), "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("gcut3r ablate: error: ") and "\n" not in err, err
    assert expected in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--axis", "fusion=conv"], "value 'conv' has no overlay; write conv:file.yaml or conv:base"),
        (["--axis", "fusion"], "--axis 'fusion': write NAME=VALUE:overlay.yaml"),
        (["--axis", "fusion=a:base,b:base", "--seeds", "0,x"], "--seeds '0,x': 'x' is not an integer"),
        (["--axis", "fusion=a:base", "--reference", "fusion"], "--reference 'fusion': write AXIS=VALUE"),
        (["--axis", "fusion=a:base", "--jobs", "0"], "--jobs 0: give 1 or more"),
        (["--axis", "fusion=a:base", "--launcher", "submitit", "--slurm-time", "soon"], "--slurm-time 'soon'"),
        ([], "give --spec FILE, or --config BASE.yaml and at least one --axis"),
    ],
)
def test_bad_command_lines_are_one_line_errors(tmp_path, capsys, args, expected):
    base = ["--config", str(DEMO)] if args else []
    assert main(["ablate", *base, *args, "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and expected in err, err


def test_a_changed_spec_is_refused_only_where_cells_hold_work(tmp_path):
    from gcut3r.errors import ConfigError
    from workflows.ablate.spec import AblationSpec, parse_axis
    from workflows.ablate.state import claim

    spec = AblationSpec("x", [DEMO], [parse_axis(f"fusion=a:base,b:{CONV}")]).check()
    claim(tmp_path, spec, {"v": 1}, overwrite=False)
    claim(tmp_path, spec, {"v": 2}, overwrite=False)  # nothing trained yet: the new settings are taken
    ckpt = tmp_path / "cells" / "fusion=a" / "seed0" / "checkpoints" / "last.ckpt"
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(b"")
    with pytest.raises(ConfigError, match=r"holds the ablation 'x' with other settings \(v differs"):
        claim(tmp_path, spec, {"v": 3}, overwrite=False)
    claim(tmp_path, spec, {"v": 3}, overwrite=True)
    assert json.loads((tmp_path / "ablation.json").read_text())["identity"] == {"v": 3}


def test_help_texts_format():
    for argv in (["--help"], ["ablate", "--help"]):
        with pytest.raises(SystemExit) as exit_:
            main(argv)
        assert exit_.value.code == 0


def test_within_cell_differences_against_the_no_prior_row():
    """combination - none of the same cell, paired by seed, with the hand-computed t interval."""
    metrics = {0: {"none": {"L2": 1.0}, "D": {"L2": 0.7}}, 1: {"none": {"L2": 1.2}, "D": {"L2": 1.0}}}
    metrics[2] = {"none": {"L2": 1.1}, "D": {"L2": 0.75}}
    results = [
        {"cell": "fusion=zeroconv", "values": {"fusion": "zeroconv"}, "seed": s, "metrics": m}
        for s, m in metrics.items()
    ]
    rows = aggregate(results, "fusion=zeroconv", lambda m: "lower")
    text = markdown(rows, ["L2"], None, "t")
    mean, half = _hand_interval([0.7 - 1.0, 1.0 - 1.2, 0.75 - 1.1])
    assert "## L2: each combination against the same cell's no-prior row" in text
    line = next(ln for ln in text.splitlines() if ln.startswith("| fusion=zeroconv | D |"))
    assert f"{mean:+.3f} [{mean - half:+.3f}, {mean + half:+.3f}]" in line and line.endswith("| better |")
    assert f"{100 * mean / 1.1:+.1f} %" in line


@pytest.mark.parametrize("name", ["demo_fusion", "demo_table3", "demo_placement"])
def test_the_demo_specs_are_valid(tmp_path, capsys, name):
    spec = ROOT / "recipes" / "ablate" / f"{name}.yaml"
    assert main(["ablate", "--spec", str(spec), "--out", str(tmp_path / "out"), "--dry-run"]) == 0
    printed = capsys.readouterr().out
    axis, values = {
        "demo_fusion": ("fusion", ("zeroconv", "conv")),
        "demo_table3": ("fusion", ("zeroconv", "conv", "pow3r", "baseline")),
        "demo_placement": ("placement", ("all_taps", "first_tap", "first_two", "pose_token", "state", "encoder")),
    }[name]
    cells = [ln.split(":")[0] for ln in printed.splitlines() if ln.startswith(f"# {axis}=")]
    assert cells == [f"# {axis}={v},seed={s}" for v in values for s in (0, 1, 2)]
    assert sum(" -m workflows.ablate.demo_measure " in ln for ln in printed.splitlines()) == 3 * len(values)


def test_a_bad_overlay_key_fails_before_anything_runs(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("model:\n  init_args:\n    guidance:\n      fusion: bogus\n")
    args = ["ablate", "--config", str(DEMO), "--axis", f"fusion=zeroconv:base,bogus:{bad}", "--dry-run"]
    assert main([*args, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "cell fusion=bogus: model.guidance.fusion" in err and "bogus" in err, err


def test_submitit_missing_is_one_line_naming_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "submitit", None)  # importing it raises ImportError
    args = ["ablate", "--config", str(DEMO), "--axis", f"fusion=zeroconv:base,conv:{CONV}", "--launcher", "submitit"]
    assert main([*args, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "pip install 'gcut3r[cluster]'" in err, err
    assert not (tmp_path / "out").exists()


def test_submitit_launcher_submits_one_array_with_the_slurm_options(tmp_path, monkeypatch):
    from workflows.ablate.launch import SlurmOptions, parse_time, run_submitit

    calls: dict = {}

    class Job:
        def __init__(self, task, i):
            self.task, self.job_id = task, f"42_{i}"

        def result(self):
            if self.job_id.endswith("1"):
                raise RuntimeError("job 42_1 timed out\nlong trace")
            return CellOutcome(self.task.cell.label, "done")

    class Executor:
        def __init__(self, folder):
            calls["folder"] = folder

        def update_parameters(self, **kw):
            calls["params"] = kw

        def map_array(self, fn, tasks):
            calls["fn"], calls["tasks"] = fn, tasks
            return [Job(t, i) for i, t in enumerate(tasks)]

    monkeypatch.setitem(sys.modules, "submitit", types.SimpleNamespace(AutoExecutor=Executor))
    cell = Cell((("fusion", "conv"),), 0, tmp_path / "cell", ())
    task = CellTask(cell, (), "f", "m", LightningMeasure(name="validate"), env={"WANDB_RUN_GROUP": "g"})
    tasks = [task, task]
    options = SlurmOptions(partition="gpu", gpus_per_node=4, time_min=parse_time("1:30:00"), folder=tmp_path)
    outcomes = run_submitit(tasks, 3, options)
    assert calls["params"] == {
        "slurm_array_parallelism": 3,
        "name": "gcut3r-ablate",
        "slurm_partition": "gpu",
        "gpus_per_node": 4,
        "timeout_min": 90,
    }
    assert calls["fn"].__name__ == "run_cell" and calls["folder"] == str(tmp_path)
    assert calls["tasks"][0].env == {"WANDB_RUN_GROUP": "g", "SLURM_JOB_NAME": "interactive"}
    assert [o.status for o in outcomes] == ["done", "failed"]
    assert outcomes[1].message == "SLURM job 42_1: job 42_1 timed out"
    assert parse_time("2-00:00:00") == 2880 and parse_time("45") == 45


# ----------------------------------------------------------------------------- output overlay


def test_the_overlay_puts_every_output_in_the_cell(tmp_path):
    from workflows.ablate.compose import output_overlay

    config = {
        "trainer": {
            "logger": [
                {"class_path": "gcut3r.train.loggers.CSVLogger", "init_args": {"save_dir": "runs/x", "name": "csv"}},
                {"class_path": "gcut3r.train.loggers.WandbLogger", "init_args": {"save_dir": None, "name": "demo"}},
            ],
            "callbacks": [
                {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint", "init_args": {"dirpath": "runs/x/c"}},
                {"class_path": "lightning.pytorch.callbacks.ModelCheckpoint", "init_args": {"save_last": True}},
            ],
            "enable_checkpointing": False,
        }
    }
    root = tmp_path / "cell"
    trainer = output_overlay(config, root, "fusion=conv,seed=0")["trainer"]
    assert trainer["default_root_dir"] == str(root) and trainer["enable_checkpointing"] is True
    assert [lg["init_args"]["save_dir"] for lg in trainer["logger"]] == [str(root)] * 2
    assert trainer["logger"][1]["init_args"]["name"] == "fusion=conv,seed=0"
    metrics, first, second, final = trainer["callbacks"]
    assert metrics == {
        "class_path": "gcut3r.train.results.MetricsFile",
        "init_args": {"dirpath": str(root / "metrics")},
    }
    assert first["init_args"] == {
        "dirpath": str(root / "checkpoints"),
        "save_last": True,
        "enable_version_counter": False,
    }
    assert second["init_args"] == {"dirpath": str(root / "checkpoints" / "1"), "save_last": True}
    assert final["init_args"]["dirpath"] == str(root / "checkpoints") and final["init_args"]["save_top_k"] == 0
    assert config["trainer"]["callbacks"][0]["init_args"] == {"dirpath": "runs/x/c"}  # the input is not changed


def test_last_checkpoint_and_metrics_hold_the_final_step(tmp_path):
    """Through the real parser and trainer (in-process, the tiny test recipe without logger or
    checkpoint): validation at step 2 of 3 saves last.ckpt, the final checkpoint rewrites it at
    step 3; MetricsFile writes fit.json, then validate.json."""
    import torch
    import yaml

    from gcut3r.train.cli import run
    from workflows.ablate.compose import check_overlay, compose, output_overlay

    tiny = ["--config", str(ROOT / "tests" / "conf" / "tiny_fit.yaml")]
    root = tmp_path / "cell"
    root.mkdir()
    (root / "ablate.yaml").write_text(yaml.safe_dump(output_overlay(compose(tiny, "t"), root, "c")))
    args = [*tiny, "--config", str(root / "ablate.yaml"), "--trainer.max_steps=3"]
    args += ["--trainer.limit_val_batches=1", "--trainer.val_check_interval=2"]
    check_overlay(compose(args, "t"), root)
    run(["fit", *args])
    fit = json.loads((root / "metrics" / "fit.json").read_text())
    assert fit["global_step"] == 3 and "val/KPD/L2" in fit["metrics"] and "train/loss" in fit["metrics"]
    assert torch.load(root / "checkpoints" / "last.ckpt", weights_only=True)["global_step"] == 3
    assert sorted(p.name for p in (root / "checkpoints").iterdir()) == ["last.ckpt"]
    run(["validate", *args, f"--ckpt_path={root / 'checkpoints' / 'last.ckpt'}"])
    validated = json.loads((root / "metrics" / "validate.json").read_text())
    assert validated["stage"] == "validate" and validated["ckpt_path"] == str(root / "checkpoints" / "last.ckpt")
    assert {"val/none/L2", "val/KPD/L2/1", "val/KPD/loss", "val/L2"} <= set(validated["metrics"])


# ----------------------------------------------------------------------------- toy ablations end to end


@pytest.fixture(scope="module")
def toy(tmp_path_factory) -> dict:
    """Tiny shards and a toy overlay of recipes/demo.yaml: 2 training steps without validation,
    48x32 images, two prior combinations, no loader workers."""
    from datamodules.synthetic.shards import write_synthetic_shards

    root = tmp_path_factory.mktemp("toy")
    for split, clips in (("train", 4), ("test", 2)):
        kw = {"frames": 4, "height": 32, "width": 48, "seed": 0}
        write_synthetic_shards(root / "shards" / split, clips, split=split, progress=False, **kw)
    overlay = root / "toy.yaml"
    overlay.write_text(
        f"""model:
  init_args:
    init_checkpoint: null
    freeze: none
    val_prior_sets: [none, KPD]
    log_images_every_n_steps: 0
data:
  init_args:
    datasets: [{{name: synthetic, urls: {root / "shards" / "train"}}}]
    val_datasets: [{{name: heldout, urls: {root / "shards" / "test"}}}]
    test_datasets: [{{name: heldout, urls: {root / "shards" / "test"}}}]
    resolutions: [[48, 32]]
    aug_crop: 0
    batch_size: 2
    num_workers: 0
    shuffle_buffer: 4
trainer:
  max_steps: 2
  limit_val_batches: 0
  num_sanity_val_steps: 0
  enable_progress_bar: false
  enable_model_summary: false
"""
    )
    lr = root / "lr_low.yaml"
    lr.write_text("model:\n  init_args:\n    optim: {lr: 1.0e-4}\n")
    return {"root": root, "overlay": overlay, "lr": lr}


def _toy_args(
    toy: dict, out: Path, *extra: str, measure: tuple[str, ...] = ("--trainer.limit_val_batches=1",)
) -> list[str]:
    return [
        "ablate",
        "--config",
        str(DEMO),
        "--config",
        str(toy["overlay"]),
        "--axis",
        f"fusion=zeroconv:base,conv:{CONV}",
        "--seeds",
        "0,1",
        "--name",
        "toy",
        "--out",
        str(out),
        *(f"--measure-arg={a}" for a in measure),
        *extra,
    ]


@pytest.fixture(scope="module")
def toy_run(toy, tmp_path_factory) -> dict:
    """One axis x 2 seeds, 2 cells at a time, through the real `gcut3r fit` / `validate`."""
    out = tmp_path_factory.mktemp("ablation") / "toy"
    assert main(_toy_args(toy, out, "--jobs", "2")) == 0
    return {"out": out, "results": {p: p.read_text() for p in sorted(out.glob("cells/*/*/results.json"))}}


def test_toy_ablation_runs_to_a_table(toy_run):
    out = toy_run["out"]
    assert len(toy_run["results"]) == 4
    for cell in ("fusion=zeroconv", "fusion=conv"):
        for seed in (0, 1):
            root = out / "cells" / cell / f"seed{seed}"
            assert (root / "checkpoints" / "last.ckpt").is_file()
            assert json.loads((root / "metrics" / "fit.json").read_text())["global_step"] == 2
            assert (root / "csv").is_dir()  # the recipe's logger, moved into the cell
            result = json.loads((root / "results.json").read_text())
            assert set(result["metrics"]) == {"none", "KPD", "overall"}
            assert {"L2", "L2/1", "L2/4", "trans_err", "rot_err_deg", "loss"} <= set(result["metrics"]["KPD"])
    text = (out / "ablation.md").read_text()
    assert "## L2 (lower is better)" in text and "## trans_err (lower is better)" in text
    assert "| none | fusion=zeroconv (reference) |" in text
    conv = [ln for ln in text.splitlines() if ln.startswith("| KPD | fusion=conv |")]
    assert len(conv) == 3 and all(ln.split("|")[4].strip() == "2" for ln in conv)
    assert all(ln.rstrip(" |").split("|")[-1].strip() in ("better", "worse", "inconclusive") for ln in conv)
    table = list(csv.DictReader((out / "ablation.csv").open()))
    assert {r["cell"] for r in table} == {"fusion=zeroconv", "fusion=conv"}
    row = next(r for r in table if r["cell"] == "fusion=conv" and r["combination"] == "none" and r["metric"] == "L2")
    assert row["n"] == "2" and row["paired_n"] == "2" and row["fusion"] == "conv"
    record = json.loads((out / "ablation.json").read_text())
    assert record["status"] == "complete" and record["spec"]["name"] == "toy" and len(record["cells"]) == 4
    assert (out / "ablation_views.png").stat().st_size > 0 and (out / "ablation_bars.png").stat().st_size > 0


def test_toy_ablation_resumes_and_refuses_another_spec(toy, toy_run, monkeypatch, capsys):
    out = toy_run["out"]
    real_run = subprocess.run
    launched: list[tuple[list[str], dict]] = []

    def recording(cmd, *args, **kwargs):
        launched.append((list(cmd), dict(kwargs.get("env") or {})))
        return real_run(cmd, *args, **kwargs)

    monkeypatch.setattr(subprocess, "run", recording)

    # finished: nothing is launched
    assert main(_toy_args(toy, out)) == 0
    assert launched == []
    assert "4 cells in" in capsys.readouterr().out

    # killed during fit (results and fit.json gone, last.ckpt kept) -> resumed with --ckpt_path;
    # killed during the measure (results gone) -> measured again, no fit
    killed_fit = out / "cells" / "fusion=conv" / "seed1"
    killed_measure = out / "cells" / "fusion=zeroconv" / "seed0"
    (killed_fit / "results.json").unlink()
    (killed_fit / "metrics" / "fit.json").unlink()
    (killed_measure / "results.json").unlink()
    assert main(_toy_args(toy, out, "--jobs", "2")) == 0
    verbs = sorted((cmd[3], cmd[-1].split("/")[-3] if cmd[3] == "fit" else "") for cmd, _ in launched)
    assert verbs == [("fit", "seed1"), ("validate", ""), ("validate", "")], launched
    fit_cmd, env = next((c, e) for c, e in launched if c[3] == "fit")
    assert fit_cmd[-1] == f"--ckpt_path={killed_fit / 'checkpoints' / 'last.ckpt'}"
    assert env["WANDB_RUN_GROUP"] == "toy" and env["WANDB_JOB_TYPE"] == "fusion=conv"
    for path in (killed_fit / "results.json", killed_measure / "results.json"):
        before = json.loads(toy_run["results"][path])["metrics"]
        after = json.loads(path.read_text())["metrics"]
        assert after["KPD"]["L2"] == pytest.approx(before["KPD"]["L2"], rel=1e-6)  # resumed, not retrained

    # another spec into the same folder is refused (one line); the cells stay
    capsys.readouterr()
    other = [a.replace(f"conv:{CONV}", f"conv:{toy['lr']}") for a in _toy_args(toy, out)]
    assert main(other) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "holds the ablation 'toy' with other settings (axes.fusion.conv differs" in err, err
    assert (killed_fit / "results.json").is_file()


def test_reuse_copies_the_same_runs_of_another_ablation(toy, toy_run, tmp_path, monkeypatch, capsys):
    """`--reuse`: a cell with the same recipes, arguments, seed and measure as a finished cell of
    another ablation (here placement=all = the toy's fusion=zeroconv) is copied, not trained."""
    source = toy_run["out"]
    out = tmp_path / "placement"
    args = [a if not a.startswith("fusion=") else "placement=all:base" for a in _toy_args(toy, out)]
    args[args.index("toy")] = "placement"
    assert main([*args, "--reuse", str(source), "--dry-run"]) == 0
    printed = capsys.readouterr().out
    assert printed.count(f"to reuse from {source / 'cells' / 'fusion=zeroconv'}") == 2 and not out.exists()
    launched: list[list[str]] = []
    monkeypatch.setattr(subprocess, "run", lambda cmd, *a, **k: launched.append(cmd))
    assert main([*args, "--reuse", str(source)]) == 0
    assert launched == []  # nothing trained or measured
    for seed in (0, 1):
        mine = json.loads((out / "cells" / "placement=all" / f"seed{seed}" / "results.json").read_text())
        theirs = json.loads(toy_run["results"][source / "cells" / "fusion=zeroconv" / f"seed{seed}" / "results.json"])
        assert mine["metrics"] == theirs["metrics"] and mine["fingerprint"] == theirs["fingerprint"]
        assert mine["cell"] == "placement=all" and mine["values"] == {"placement": "all"}
        assert mine["reused_from"] == str(source / "cells" / "fusion=zeroconv" / f"seed{seed}")
    assert "| none | placement=all (reference) |" in (out / "ablation.md").read_text()
    # a folder that is not an ablation's is one line naming the option
    assert main([*args, "--reuse", str(tmp_path / "nothing")]) == 2
    assert "--reuse" in capsys.readouterr().err


def test_foreign_folders_are_not_used_and_dry_run_writes_nothing(toy, tmp_path, capsys):
    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("mine")
    assert main(_toy_args(toy, user)) == 2
    assert "no ablation made it" in capsys.readouterr().err
    assert sorted(p.name for p in user.iterdir()) == ["notes.txt"]

    # two axes: the dry run prints every cell's fit and measure command lines and writes nothing
    out = tmp_path / "dry"
    args = [*_toy_args(toy, out), "--axis", f"lr=base,low:{toy['lr']}", "--dry-run"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    cells = [ln for ln in printed.splitlines() if ln.startswith("# fusion=")]
    assert len(cells) == 8 and cells[-1].startswith("# fusion=conv,lr=low,seed=1: to run")
    fits = [ln for ln in printed.splitlines() if " -m workflows.cli fit " in ln]
    assert len(fits) == 8 and all("--seed_everything=" in ln for ln in fits)
    assert sum(f"--config {toy['lr']}" in ln for ln in fits) == 4
    assert len([ln for ln in printed.splitlines() if " -m workflows.cli validate " in ln]) == 8
    assert not out.exists()


@pytest.mark.slow
def test_two_axes_with_the_demo_measure(toy, tmp_path):
    """2 axes x 2 values x 2 seeds, measured like `gcut3r demo` (8 cells, ~2-4 min on 2 cores)."""
    out = tmp_path / "grid"
    args = [*_toy_args(toy, out, "--jobs", "2", "--measure", "demo", measure=()), "--axis", f"lr=base,low:{toy['lr']}"]
    assert main(args) == 0
    rows = list(csv.DictReader((out / "ablation.csv").open()))
    assert {r["cell"] for r in rows} == {f"fusion={f},lr={v}" for f in ("zeroconv", "conv") for v in ("base", "low")}
    assert {r["metric"] for r in rows} >= {"L2", "L2/1", "L2/4", "ATE", "L2_scale_free", "rot_err_deg"}
    assert {r["combination"] for r in rows} == {"none", "KPD"}
    text = (out / "ablation.md").read_text()
    assert "## ATE (lower is better)" in text and "| none | fusion=zeroconv,lr=base (reference) |" in text
    assert (out / "ablation_views.png").is_file()
    shutil.rmtree(out / "cells")  # large


@pytest.mark.slow
def test_the_eval_measure_on_fake_benchmarks(toy, tmp_path):
    """`eval:video_depth`: export + `gcut3r eval` per cell on a fake Bonn tree, one seed (2 cells)."""
    from tests.eval.fake_benchmarks import make_bonn

    data = tmp_path / "benchmarks"
    make_bonn(data)
    out = tmp_path / "eval"
    measure = (
        f"--data={data}",
        "--datasets=bonn",
        "--max-frames=2",
        "--size=224",
        "--device=cpu",
        "--alignments=metric",
    )
    args = _toy_args(toy, out, "--measure", "eval:video_depth", "--seeds", "0", "--jobs", "2", measure=measure)
    assert main(args) == 0
    rows = list(csv.DictReader((out / "ablation.csv").open()))
    assert {r["combination"] for r in rows} == {"none", "K", "P", "D", "KP", "KD", "PD", "KPD"}
    better = {r["metric"]: r["better"] for r in rows}
    assert better["bonn AbsRel (metric)"] == "lower" and better["bonn δ<1.25 (metric)"] == "higher"
    assert all(r["n"] == "1" and r["verdict"] in ("inconclusive", "reference") for r in rows)
    text = (out / "ablation.md").read_text()
    assert "## bonn AbsRel (metric) (lower is better)" in text and "(n = 1: no interval)" in text
