"""The protocols end to end: oracle predictions, known perturbations, and the CLI on a tiny model."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

import gcut3r
from gcut3r.eval import EvalPlan, OraclePredictor, evaluate, summarise
from gcut3r.eval.suites import SUITES
from gcut3r.guidance import GCUT3R, GuidanceConfig
from modalities import PAPER
from tests.eval.fake_benchmarks import make_bonn
from workflows.cli import main


def _scores(suite_name, predictor, root, datasets=None, alignments=None, **plan):
    suite = SUITES[suite_name](alignments=alignments) if alignments else SUITES[suite_name]()
    records, notes = evaluate(
        suite, predictor, str(root), EvalPlan(combos=["none"], **plan), datasets, log=lambda s: None
    )
    return summarise(suite, records)[("none", "clean")], notes


def _similarity(deg: float = 30.0) -> np.ndarray:
    a = np.radians(deg)
    S = np.eye(4)
    S[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    S[:3, 3] = [0.3, -0.2, 0.5]
    return S


def test_relpose_oracle_and_similarity(fake_data):
    for pred in (OraclePredictor(), OraclePredictor(scale=2.5, similarity=_similarity())):
        scores, _ = _scores("relpose", pred, fake_data, size=224)
        assert set(scores) == {"sintel", "tum", "scannet"}
        for ds, m in scores.items():
            for k, v in m.items():
                # angles come from arccos((tr R - 1) / 2), whose floor near 0 is sqrt(eps) rad,
                # about 1e-6 degrees (seen: 1.2e-6 on an AVX2 CPU); distances have no such floor
                tol = 1e-5 if "rot" in k else 1e-6
                assert v == pytest.approx(0, abs=tol), (ds, k)


def test_mv_recon_oracle_and_scale(fake_data):
    for pred in (OraclePredictor(scale=3.0),):  # GT, 3x too large: the median scale alignment undoes it
        scores, _ = _scores("mv_recon", pred, fake_data, size=224)
        for m in scores.values():
            assert m["acc"] == pytest.approx(0, abs=1e-6) and m["comp"] == pytest.approx(0, abs=1e-6)
            assert m["nc"] == pytest.approx(1, abs=1e-6)
    # noisy depth gives errors of the right size (1 % depth noise at ~2-5 m: millimetres)
    scores, _ = _scores("mv_recon", OraclePredictor(depth_noise=0.01), fake_data, ["nrgbd"], size=224)
    assert 1e-3 < scores["nrgbd"]["acc"] < 0.05


def test_video_depth_oracle_and_metric_scale(tmp_path):
    """GT as prediction at the GT resolution (512 x 384 fake Bonn, no resampling): zero error up to
    float32 rounding of the float64 GT; a 2x prediction: Abs Rel 1 without alignment, 0 with scale
    alignment."""
    make_bonn(tmp_path, views=3, size=(512, 384))
    scores, _ = _scores("video_depth", OraclePredictor(), tmp_path, size=512, datasets=["bonn"])
    m = scores["bonn"]
    for a in ("metric", "scale"):  # float32(g) vs float64 g: |error| <= 2^-24 relative (seen 2.1e-8)
        assert m[f"{a}/abs_rel"] == pytest.approx(0, abs=6e-8) and m[f"{a}/delta_1.25"] == 1
    # scale & shift, as the official code: the float32 rounding leaves a nonzero L1 gradient at
    # s = 1, t = 0, and Adam's first steps move s and t by about lr = 1e-4 each (seen: 1.2e-5)
    assert 0 < m["s&s/abs_rel"] < 1e-4 and m["s&s/delta_1.25"] == 1
    m = _scores("video_depth", OraclePredictor(scale=2.0), tmp_path, ["bonn"], ("metric", "scale"), size=512)[0]["bonn"]
    assert m["metric/abs_rel"] == pytest.approx(1.0, abs=1e-5) and m["metric/delta_1.25"] == 0
    assert m["scale/abs_rel"] == pytest.approx(0, abs=1e-5)


@pytest.fixture(scope="module")
def tiny_guided(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    model = GCUT3R(
        gcut3r.get_preset("cut3r_tiny_dpt"), GuidanceConfig(PAPER, num_heads=2, encoder_depth=3, taps=(0, 1, 2, 3))
    )
    with torch.no_grad():
        for name, p in model.guidance.named_parameters():
            if name.startswith("zero_convs"):
                p.normal_(0, 0.05)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pth"
    gcut3r.save_model(model, path)
    return path


def _eval(*args) -> int:
    return main(["eval", *map(str, args)])


def test_cli_relpose_table_and_plots(fake_data, tiny_guided, tmp_path):
    out = tmp_path / "rp"
    assert (
        _eval(
            "relpose",
            "--data",
            fake_data,
            "--ckpt",
            tiny_guided,
            "--priors",
            "none,P,KP",
            "--size",
            "224",
            "--out",
            out,
            "--device",
            "cpu",
        )
        == 0
    )
    rows = list(csv.DictReader((out / "relpose.csv").read_text().splitlines()))
    assert [r["priors"] for r in rows] == ["none", "P", "KP"]
    assert all(float(r["tum ATE"]) > 0 for r in rows)
    assert rows[0]["tum ATE"] != rows[1]["tum ATE"]  # the pose prior reaches the model
    md = (out / "relpose.md").read_text()
    assert "| priors | noise | sintel ATE ↓" in md and "**" in md
    for f in ("relpose_ate.png", "relpose_rpe_trans.png", "relpose_rpe_rot.png", "relpose.json"):
        assert (out / f).is_file()
    payload = json.loads((out / "relpose.json").read_text())
    assert len(payload["records"]) == 3 * 3  # 3 combinations x 3 benchmarks (one sequence each)


def test_cli_video_depth_noise_sweep(fake_data, tiny_guided, tmp_path):
    out = tmp_path / "vd"
    assert (
        _eval(
            "video_depth",
            "--data",
            fake_data,
            "--ckpt",
            tiny_guided,
            "--priors",
            "none,D",
            "--size",
            "224",
            "--datasets",
            "bonn",
            "--max-frames",
            "2",
            "--prior-noise",
            "depth=0,0.2",
            "--alignments",  # scale & shift (1000 Adam steps per run on the CPU) is checked elsewhere
            "metric,scale",
            "--out",
            out,
        )
        == 0
    )
    rows = list(csv.DictReader((out / "video_depth.csv").read_text().splitlines()))
    assert [(r["priors"], r["noise"]) for r in rows] == [("none", "clean"), ("D", "clean"), ("D", "depth.rel=0.2")]
    assert rows[1]["bonn AbsRel (metric)"] != rows[2]["bonn AbsRel (metric)"]
    assert (out / "video_depth_robustness_depth_rel_metric_abs_rel.png").is_file()


def test_cli_mv_recon_and_errors(fake_data, tiny_guided, tmp_path, capsys):
    out = tmp_path / "mv"
    assert (
        _eval(
            "mv_recon",
            "--data",
            fake_data,
            "--ckpt",
            tiny_guided,
            "--priors",
            "none,KPD",
            "--size",
            "224",
            "--datasets",
            "nrgbd",
            "--out",
            out,
        )
        == 0
    )
    rows = list(csv.DictReader((out / "mv_recon.csv").read_text().splitlines()))
    assert [r["priors"] for r in rows] == ["none", "KPD"] and float(rows[0]["nrgbd Acc"]) > 0
    capsys.readouterr()
    plain = tmp_path / "plain.pth"
    gcut3r.save_model(gcut3r.create_model("cut3r_tiny_dpt"), plain)
    assert _eval("relpose", "--data", fake_data, "--ckpt", plain, "--priors", "none,P", "--out", tmp_path / "x") == 2
    assert "plain CUT3R without guidance" in capsys.readouterr().err
    assert _eval("relpose", "--data", fake_data, "--out", tmp_path / "x") == 2
    assert "official CUT3R checkpoints" in capsys.readouterr().err
    assert _eval("relpose", "--data", fake_data, "--ckpt", tiny_guided, "--prior-noise", "blur=1") == 2
    assert "unknown noise 'blur'" in capsys.readouterr().err


def test_cli_protocol_preset_is_applied_and_recorded(fake_data, tiny_guided, tmp_path):
    out = tmp_path / "vdp"
    args = ["video_depth", "--data", fake_data, "--ckpt", tiny_guided, "--protocol", "paper", "--out", out]
    assert _eval(*args, "--size", "224", "--max-frames", "4", "--device", "cpu") == 0
    payload = json.loads((out / "video_depth.json").read_text())
    meta = payload["meta"]
    assert meta["protocol"] == "paper" and meta["alignments"] == ["metric"] and meta["resize"] == "stretch"
    assert meta["size"] == 224 and meta["overridden"] == ["--max-frames", "--size"]
    assert meta["datasets"]["bonn"]["first"] == 4 and "ASSUMPTION" in meta["datasets"]["bonn"]["note"]
    assert [(r["dataset"], r["frame_ids"]) for r in payload["records"]] == [
        ("bonn", [0, 1, 2, 3]),
        ("scannet", [0, 1, 2, 3]),
    ]
    header = (out / "video_depth.csv").read_text().splitlines()[0]
    assert (
        header
        == "priors,noise,bonn AbsRel (metric),bonn δ<1.25 (metric),scannet AbsRel (metric),scannet δ<1.25 (metric)"
    )


def test_cli_save_scenes_for_the_viewer(fake_data, tiny_guided, tmp_path, capsys):
    """``--save-scenes 1``: the first sequence of each benchmark per combination and its ground
    truth as reconstruction folders; the pose-prior scene's prior trajectory is the GT's."""
    from gcut3r.io.scene_folder import find_scenes

    out = tmp_path / "sc"
    args = ["relpose", "--data", fake_data, "--ckpt", tiny_guided, "--priors", "none,P", "--size", "224"]
    assert _eval(*args, "--datasets", "tum", "--out", out, "--device", "cpu", "--save-scenes", "1") == 0
    assert f"gcut3r view {out}" in capsys.readouterr().out
    scenes = find_scenes(out)
    labels = list(scenes)
    assert len(labels) == 3 and labels[0].endswith("-none") and labels[1].endswith("-gt") and labels[2].endswith("-P")
    gt, with_p, none = scenes[labels[1]], scenes[labels[2]], scenes[labels[0]]
    assert none.prior_c2w() is None
    np.testing.assert_allclose(with_p.prior_c2w(), gt.c2w(), atol=1e-5)  # exact GT poses as the prior
    assert gt.meta["conf_threshold"] == 0.0 and len(gt) == len(with_p)
    # the prediction differs from the ground truth, and the points read back in the world
    assert not np.allclose(with_p.c2w(), gt.c2w(), atol=1e-3)
    p = with_p.points(1, "cross")
    assert p.xyz.shape[:2] == p.conf.shape and np.isfinite(p.xyz).any()
    assert _eval(*args, "--out", tmp_path / "neg", "--save-scenes", "-1") == 2
    assert "--save-scenes must be >= 0" in capsys.readouterr().err


def test_scene_saver_keeps_the_first_sequences_and_skips_noisy_runs(tmp_path):
    """The first N sequences of each benchmark per clean combination, the ground truth once per
    sequence; later sequences and noise-sweep runs are not written."""
    from gcut3r.eval.inputs import SequenceInputs
    from gcut3r.eval.noise import PriorNoise
    from gcut3r.eval.scenes import SceneSaver
    from gcut3r.geometry.image_transform import ImageTransform
    from gcut3r.io.scene_folder import find_scenes

    h, w, v = 6, 8, 2
    K = np.array([[10.0, 0, 3.5], [0, 10.0, 2.5], [0, 0, 1]])
    inputs = SequenceInputs(
        views=[{} for _ in range(v)],
        images=np.zeros((v, h, w, 3), np.uint8),
        K=np.stack([K] * v),
        c2w=[np.eye(4), np.eye(4)],
        depth=np.full((v, h, w), 2.0),
        transform=ImageTransform((w, h), (w, h), (0, 0), (w, h)),
        used=(),
    )
    out = {"pts3d_in_self_view": np.ones((h, w, 3), np.float32), "pts3d_in_other_view": np.ones((h, w, 3))}
    outputs = [{**out, "c2w": np.eye(4), "conf": np.full((h, w), 2.0, np.float32)}] * v
    saver = SceneSaver(tmp_path, 1, {})
    for seq in ("a-1", "b"):
        for combo, noise in (("none", PriorNoise()), ("none", PriorNoise(levels=(("pose", "rot_deg", 1.0),)))):
            saver("tum", combo, noise, seq, inputs, outputs)
    saver("bonn", "none", PriorNoise(), "c", inputs, outputs)
    assert saver.labels == ["tum-a_1-none", "tum-a_1-gt", "bonn-c-none", "bonn-c-gt"]
    assert list(find_scenes(tmp_path)) == saver.labels
    gt = find_scenes(tmp_path)["tum-a_1-gt"].points(0)
    np.testing.assert_allclose(gt.xyz[..., 2], 2.0)  # the GT depth, in the first camera


def test_reset_every_in_the_model_predictor_chains_independent_segments(fake_data, tiny_guided):
    """``ModelPredictor(reset_every=2)`` on 6 frames: segments [0 1], [1 2 3], [3 4 5] run on
    their own (self-view points bit-equal to a run on the segment alone), chained through the
    shared frames; the shared frame keeps its first pose."""
    from gcut3r.errors import ConfigError
    from gcut3r.eval.benchmarks import read_benchmark
    from gcut3r.eval.inputs import prepare_inputs
    from gcut3r.eval.predictors import ModelPredictor
    from gcut3r.inference.segments import segment_world

    seq = read_benchmark("tum", str(fake_data), None, None)[0]
    model = gcut3r.load_model(tiny_guided)
    inputs = prepare_inputs(seq, 224, "crop", (), None, 0, None, "cpu", {})
    assert len(inputs.views) == 6
    chained = ModelPredictor(model, reset_every=2)(inputs)
    plain = ModelPredictor(model)
    from dataclasses import replace as dc_replace

    for seg in ([0, 1], [1, 2, 3], [3, 4, 5]):
        alone = plain(dc_replace(inputs, views=[inputs.views[i] for i in seg]))
        world = segment_world(chained[seg[0]]["c2w"], alone[0]["c2w"]) if seg[0] else np.eye(4)
        for k, i in enumerate(seg):
            if seg[0] and k == 0:
                continue  # the shared frame's outputs are the previous segment's
            assert np.array_equal(chained[i]["pts3d_in_self_view"], alone[k]["pts3d_in_self_view"])
            np.testing.assert_allclose(chained[i]["c2w"], world @ alone[k]["c2w"], atol=1e-9)
    with pytest.raises(ConfigError, match="reset-every"):
        ModelPredictor(model, reset_every=1)


def test_reset_overlap_in_the_model_predictor(fake_data, tiny_guided):
    """``ModelPredictor(reset_every=3, reset_overlap=2)`` on 6 frames: segments [0 1 2] and
    [1 2 | 3 4 5]; the second is its own run moved by the Sim(3) of the two re-read frames."""
    from dataclasses import replace as dc_replace

    from gcut3r.eval.benchmarks import read_benchmark
    from gcut3r.eval.inputs import prepare_inputs
    from gcut3r.eval.predictors import ModelPredictor
    from gcut3r.inference.segments import apply_chain, chain_segment

    seq = read_benchmark("tum", str(fake_data), None, None)[0]
    model = gcut3r.load_model(tiny_guided)
    inputs = prepare_inputs(seq, 224, "crop", (), None, 0, None, "cpu", {})
    chained = ModelPredictor(model, reset_every=3, reset_overlap=2)(inputs)
    assert len(chained) == 6
    plain = ModelPredictor(model)
    first = plain(dc_replace(inputs, views=inputs.views[:3]))
    for i in range(3):
        assert np.array_equal(chained[i]["pts3d_in_self_view"], first[i]["pts3d_in_self_view"])
    alone = plain(dc_replace(inputs, views=inputs.views[1:]))
    T, s = chain_segment(
        [chained[i]["c2w"] for i in (1, 2)],
        [alone[k]["c2w"] for k in (0, 1)],
        [chained[i]["pts3d_in_self_view"][..., 2] for i in (1, 2)],
        [alone[k]["pts3d_in_self_view"][..., 2] for k in (0, 1)],
    )
    for i in (3, 4, 5):
        got, ref = chained[i], alone[i - 1]
        np.testing.assert_allclose(got["pts3d_in_self_view"], ref["pts3d_in_self_view"] * s, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(got["c2w"], apply_chain(ref["c2w"], T, s), atol=1e-9)


def test_cli_state_update_and_reset_every_are_recorded(fake_data, tiny_guided, tmp_path, monkeypatch):
    from gcut3r.backbone.model import CUT3R

    compiled = []  # --compile asks the model for its compiled blocks (not compiled here: slow on the CPU)
    monkeypatch.setattr(CUT3R, "compile_blocks", lambda self, *a, **k: compiled.append(type(self).__name__) or self)
    out = tmp_path / "ttt"
    args = ["relpose", "--data", fake_data, "--ckpt", tiny_guided, "--priors", "none", "--size", "224"]
    args += ["--datasets", "tum", "--out", out, "--device", "cpu", "--state-update", "ttt3r", "--reset-every", "3"]
    assert _eval(*args, "--compile") == 0
    meta = json.loads((out / "relpose.json").read_text())["meta"]
    assert meta["state_update"] == "ttt3r" and meta["reset_every"] == 3 and meta["reset_overlap"] == 1
    assert meta["compile"] is True and compiled == ["GCUT3R"]
