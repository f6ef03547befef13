"""`gcut3r fit | validate | test | export` end to end on the tiny configuration (CPU, seeded)."""

from __future__ import annotations

import math

import pytest
import torch
from fit_helpers import fit, weights

import gcut3r
from gcut3r.guidance import GCUT3R
from gcut3r.train.checkpoint_io import AtomicCheckpointIO
from modalities import PAPER


def test_fit_is_deterministic_and_resumes_exactly(tmp_path):
    a = fit(tmp_path / "a", checkpoint_every=3)
    b = fit(tmp_path / "b")
    wa, wb = weights(a), weights(b)
    assert a.trainer.global_step == 6
    assert all(torch.equal(wa[k], wb[k]) for k in wa)  # same seed: bit-for-bit the same run
    assert isinstance(a.trainer.strategy.checkpoint_io, AtomicCheckpointIO)
    resumed = fit(tmp_path / "c", f"--ckpt_path={tmp_path / 'a' / 'ckpt' / 'step=3.ckpt'}")
    assert resumed.trainer.global_step == 6
    wc = weights(resumed)
    assert all(torch.equal(wa[k], wc[k]) for k in wa)  # resumed mid-run: same weights as uninterrupted
    assert resumed.model.prior_mix == a.model.prior_mix


def test_training_reduces_the_loss_and_logs_the_prior_mix(tmp_path):
    cli = fit(
        tmp_path,
        "--trainer.max_steps=12",
        "--trainer.logger=lightning.pytorch.loggers.CSVLogger",
        f"--trainer.logger.save_dir={tmp_path}",
    )
    metrics = cli.trainer.logged_metrics
    assert math.isfinite(float(metrics["train/loss"]))
    mix = {k: float(v) for k, v in metrics.items() if k.startswith("train/prior_mix/")}
    assert mix and abs(sum(mix.values()) - 1) < 1e-5
    csv = (tmp_path / "lightning_logs" / "version_0" / "metrics.csv").read_text().splitlines()
    losses = [
        float(row.split(",")[csv[0].split(",").index("train/loss")])
        for row in csv[1:]
        if row.split(",")[csv[0].split(",").index("train/loss")]
    ]
    assert sum(losses[-3:]) / 3 < sum(losses[:3]) / 3


def test_validate_logs_metrics_per_prior_combination(tmp_path):
    """Validation scores every combination with exact priors. Before training the zero-initialised
    taps make every row equal to the no-prior row exactly; after a few steps the priors count."""
    names = ("L2/1", "L2/3", "conf_err", "trans_err", "rot_err_deg", "loss")
    cli = fit(tmp_path, "--trainer.limit_val_batches=1", subcommand="validate")
    m = cli.trainer.callback_metrics
    for name in names:
        assert math.isfinite(float(m[f"val/none/{name}"])), name
        assert float(m[f"val/KPD/{name}"]) == float(m[f"val/none/{name}"]), name  # zero-init: exactly equal
    assert float(m["val/L2"]) == float(m["val/none/L2"])
    # per dataset (one here): the same means, and the metric-unit L2 = normalised L2 x the GT scale
    assert float(m["val/synthetic/none/L2/1"]) == pytest.approx(float(m["val/none/L2/1"]), rel=1e-6)
    assert float(m["val/synthetic/KPD/L2m/3"]) == pytest.approx(float(m["val/KPD/L2m/3"]), rel=1e-6)
    trained = fit(tmp_path / "t", "--trainer.max_steps=4", "--model.init_args.optim.lr=0.01", checkpoint_every=4)
    ckpt = tmp_path / "t" / "ckpt" / "last.ckpt"
    after = fit(tmp_path / "v", "--trainer.limit_val_batches=1", f"--ckpt_path={ckpt}", subcommand="validate")
    m = after.trainer.callback_metrics
    assert trained.trainer.global_step == 4
    assert float(m["val/KPD/L2/1"]) != float(m["val/none/L2/1"])  # the priors now change the prediction


def test_export_writes_an_inference_checkpoint(tmp_path, capsys):
    from workflows.cli import main

    cli = fit(tmp_path, "--trainer.max_steps=2", checkpoint_every=2)
    last = tmp_path / "ckpt" / "last.ckpt"
    assert main(["export", str(last), str(tmp_path / "model.pth")]) == 0
    model = gcut3r.load_model(tmp_path / "model.pth")
    assert isinstance(model, GCUT3R) and not model.training
    ours = cli.model.model.state_dict()
    assert all(torch.equal(v, ours[k]) for k, v in model.state_dict().items())
    assert "optimizer_states" not in torch.load(tmp_path / "model.pth", weights_only=True)
    direct = gcut3r.load_model(last)  # training checkpoints load directly too
    assert all(torch.equal(v, ours[k]) for k, v in direct.state_dict().items())
    # and Lightning's own loader rebuilds the module from the stored hyper-parameters
    from gcut3r.train.module import GCUT3RModule

    module = GCUT3RModule.load_from_checkpoint(last, map_location="cpu")
    assert module.model.guidance_config == cli.model.model.guidance_config
    assert all(torch.equal(v, ours[k]) for k, v in module.model.state_dict().items())
    # --dtype float16: half-precision storage, loaded back into float32 as the rounded weights
    assert main(["export", str(last), str(tmp_path / "half.pth"), "--dtype", "float16"]) == 0
    stored = torch.load(tmp_path / "half.pth", weights_only=True)["model"]
    assert {v.dtype for v in stored.values() if v.is_floating_point()} == {torch.float16}
    half = gcut3r.load_model(tmp_path / "half.pth")
    for k, v in half.state_dict().items():
        assert v.dtype == ours[k].dtype and torch.equal(
            v, ours[k].half().to(ours[k].dtype) if v.is_floating_point() else ours[k]
        )


def test_non_finite_loss_skips_the_step(tmp_path, monkeypatch):
    from gcut3r.train import loss as loss_module

    original = loss_module.CUT3RLoss._forward
    calls = {"n": 0}

    def sometimes_nan(self, *args):
        total, details = original(self, *args)
        calls["n"] += 1
        return (total * float("nan"), details) if calls["n"] == 2 else (total, details)

    monkeypatch.setattr(loss_module.CUT3RLoss, "_forward", sometimes_nan)
    cli = fit(tmp_path, "--trainer.max_steps=3")
    assert cli.model.skipped_steps == 1
    assert all(torch.isfinite(p).all() for p in cli.model.parameters())
    assert cli.trainer.global_step == 3  # the skipped batch did not count as an optimiser step


def test_every_recipe_parses(tmp_path, capsys):
    """The demo, the paper recipe and the demo overlays parse (the paper's overlays are checked
    key by key in tests/guidance/test_guidance_recipes.py)."""
    from pathlib import Path

    from gcut3r.train.cli import run

    root = Path(__file__).parents[2] / "recipes"
    paper = root / "gcut3r_512_all_priors.yaml"
    demo = root / "demo.yaml"
    configs = [[demo], [paper], [demo, root / "demo_base.yaml"]]
    configs += [[demo, p] for p in sorted((root / "ablations").glob("demo_*.yaml"))]
    assert len(configs) >= 5
    for files in configs:
        args = ["fit"] + [x for f in files for x in ("--config", str(f))] + ["--print_config"]
        with pytest.raises(SystemExit) as exit_info:
            run(args)
        assert exit_info.value.code in (None, 0), files
        printed = capsys.readouterr().out
        assert "class_path: gcut3r.train.module.GCUT3RModule" in printed, files
        if files[-1].stem == "demo_fusion_conv":
            assert "fusion: conv" in printed


def test_start_up_errors_name_the_key(tmp_path):
    # LightningCLI may wrap the error raised while instantiating the model; the message stays
    with pytest.raises((FileNotFoundError, ValueError), match=r"model\.init_args\.init_checkpoint: no file"):
        fit(tmp_path, "--model.init_args.init_checkpoint=/nonexistent/cut3r.pth")
    with pytest.raises(ValueError, match=r"unknown modality 'sonar'; available: .*depth"):
        fit(tmp_path, "--model.init_args.guidance.modalities=[sonar]", "--model.init_args.val_prior_sets=null")
    with pytest.raises(SystemExit):  # jsonargparse lists the accepted freeze policies
        fit(tmp_path, "--model.init_args.freeze=decoders")


def test_checkpoint_of_another_architecture_is_refused(tmp_path):
    from gcut3r.checkpoint import CheckpointError

    other = gcut3r.create_model("cut3r_tiny_linear")
    gcut3r.save_model(other, tmp_path / "linear.pth")
    cli = fit(tmp_path / "run", "--trainer.max_steps=1", checkpoint_every=1)
    bad = torch.load(tmp_path / "run" / "ckpt" / "last.ckpt", weights_only=True)
    bad["gcut3r"]["config"]["head_type"] = "linear"
    torch.save(bad, tmp_path / "bad.ckpt")
    with pytest.raises(CheckpointError, match="missing: downstream_head"):
        gcut3r.load_model(tmp_path / "bad.ckpt")
    assert cli.trainer.global_step == 1


def test_sample_images_and_offline_wandb(tmp_path, monkeypatch):
    """Without a W&B key gcut3r's WandbLogger goes offline by itself."""
    from gcut3r.train.loggers import wandb_key_configured

    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    monkeypatch.setenv("NETRC", str(tmp_path / "no_netrc"))
    assert not wandb_key_configured()
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "wandb_home"))
    monkeypatch.setenv("WANDB_CACHE_DIR", str(tmp_path / "wandb_home"))
    monkeypatch.setenv("WANDB_CONFIG_DIR", str(tmp_path / "wandb_home"))
    cli = fit(
        tmp_path,
        "--trainer.max_steps=2",
        "--model.init_args.log_images_every_n_steps=1",
        "--trainer.logger=gcut3r.train.loggers.WandbLogger",
        f"--trainer.logger.save_dir={tmp_path}",
        "--trainer.logger.project=gcut3r-test",
        "--trainer.logger.init_args.mode=offline",
    )
    pngs = sorted((tmp_path).rglob("step_*.png"))
    assert pngs, "sample panels are written next to the logs"
    import wandb

    wandb.finish()
    assert list((tmp_path / "wandb").glob("offline-run-*")), "offline wandb run directory"
    assert cli.trainer.global_step == 2


def test_init_from_a_cut3r_checkpoint_starts_at_cut3r(tiny_dir):
    from gcut3r.train.module import GCUT3RModule

    guidance = gcut3r.GuidanceConfig(PAPER, num_heads=2, encoder_depth=3, taps=(0, 1, 2, 3))
    module = GCUT3RModule(init_checkpoint=str(tiny_dir / "model.pth"), guidance=guidance, freeze="backbone")
    official = torch.load(tiny_dir / "model.pth", weights_only=True)["model"]
    own = module.model.state_dict()
    assert all(torch.equal(own[k], v) for k, v in official.items())
    assert all(torch.count_nonzero(zc.weight) == 0 for zc in module.model.guidance.zero_convs)
    assert module.parameter_counts["trainable"] == sum(p.numel() for p in module.model.guidance.parameters())


def test_outputs_left_open_go_under_default_root_dir(tmp_path):
    """A recipe that names no logger folder or checkpoint folder writes both under
    trainer.default_root_dir, so an overlay moves a run by setting that key alone."""
    fit(
        tmp_path / "run",
        "--trainer.max_steps=2",
        "--trainer.logger=gcut3r.train.loggers.CSVLogger",
        "--trainer.callbacks+=lightning.pytorch.callbacks.ModelCheckpoint",
        "--trainer.callbacks.save_last=true",
    )
    assert (tmp_path / "run" / "csv" / "version_0" / "metrics.csv").is_file()
    assert (tmp_path / "run" / "checkpoints" / "last.ckpt").is_file()
    kept = tmp_path / "mine"
    fit(
        tmp_path / "run2",
        "--trainer.max_steps=1",
        "--trainer.logger=gcut3r.train.loggers.CSVLogger",
        f"--trainer.logger.init_args.save_dir={kept}",
    )
    assert (kept / "csv" / "version_0" / "metrics.csv").is_file()  # a stated folder is kept
