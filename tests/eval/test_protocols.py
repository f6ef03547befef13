"""``--protocol`` presets: each selects the expected benchmarks, sequences, frames, resize, size
and alignments; explicit flags override single fields; an unknown name is a one-line error."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcut3r.errors import ConfigError
from gcut3r.eval import EvalPlan, OraclePredictor, evaluate, summarise
from gcut3r.eval.benchmarks import READERS, FrameSelection, read_benchmark
from gcut3r.eval.metrics.depth import ALIGNMENTS
from gcut3r.eval.protocols import PROTOCOL_NAMES, PROTOCOLS, get_protocol, parse_alignments, resolve
from gcut3r.eval.suites import SUITES
from tests.eval.fake_benchmarks import make_bonn, make_frame_counting_tree
from workflows.cli import main

N = 30  # frames per sequence of the counting tree


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    return make_frame_counting_tree(tmp_path_factory.mktemp("counting"), N)


def _selected(tree: Path, suite: str, protocol: str | None, **flags) -> tuple[dict, object]:
    """{benchmark: {sequence: [frame ids]}} the resolved preset reads, and the resolution."""
    r = resolve(get_protocol(suite, protocol), model_size=224, **flags)
    out = {}
    for d in r.datasets:
        seqs = read_benchmark(d.name, tree, d.sequences, d.frames)
        out[d.name] = {s.name: s.info["frame_ids"] for s in seqs}
    return out, r


def test_the_table_is_complete_and_consistent():
    for suite in SUITES:
        for name in ("default", *PROTOCOL_NAMES):
            p = PROTOCOLS[(suite, name)]
            assert p.suite == suite and p.name == name and p.datasets and p.reference
            assert all(d.name in READERS for d in p.datasets)
            assert p.resize == SUITES[suite].resize  # every preset keeps the suite's official resize
            assert set(p.alignments) <= set(ALIGNMENTS) and bool(p.alignments) == (suite == "video_depth")
    assert PROTOCOLS[("relpose", "paper")].caveat  # the unmatched rows are stated


def test_video_depth_presets(tree):
    first10 = list(range(10))
    got, r = _selected(tree, "video_depth", "paper")
    assert got == {
        "bonn": {"balloon2": first10, "crowd2": first10},
        "scannet": dict.fromkeys(("scene0707_00", "scene0708_00"), first10),
    }
    assert (r.alignments, r.resize, r.size) == (("metric",), "stretch", 224)  # size: the checkpoint's
    everything = list(range(N))
    got, r = _selected(tree, "video_depth", "official")
    assert got == {
        "sintel": {"alley_1": everything, "alley_2": everything},  # every training sequence
        "bonn": {"balloon2": everything, "crowd2": everything},  # the official 5 (those present)
        "kitti": {"drive_a": everything},
    }
    assert (r.alignments, r.resize, r.size) == (("scale", "metric"), "stretch", 512)
    got, r = _selected(tree, "video_depth", None)  # no --protocol: today's behaviour
    assert got == {
        "bonn": {"balloon2": everything, "crowd2": everything},
        "scannet": dict.fromkeys(("scene0707_00", "scene0708_00"), everything),
    }
    assert r.alignments == ALIGNMENTS and r.protocol.name == "default"


@pytest.mark.parametrize("protocol", [None, "paper", "official"])
def test_relpose_and_mv_recon_presets(tree, protocol):
    everything = list(range(N))
    got, r = _selected(tree, "relpose", protocol)
    assert got == {
        "sintel": {"alley_2": everything},  # alley_1 is not one of the 14 official pose sequences
        "tum": {"rgbd_dataset_freiburg3_walking_xyz": everything},
        "scannet": dict.fromkeys(("scene0707_00", "scene0708_00"), everything),
    }
    assert (r.resize, r.size, r.alignments) == ("crop", 512 if protocol == "official" else 224, ())
    got, r = _selected(tree, "mv_recon", protocol)
    assert got == {"7scenes": {"chess/seq-01": [0, 1, 2, 3, 4]}, "nrgbd": {"kitchen": [0, 1, 2]}}
    frames = {
        d.name: [f.timestamp for f in read_benchmark(d.name, tree, d.sequences, d.frames)[0].frames] for d in r.datasets
    }
    assert frames == {"7scenes": [0, 200, 400, 600, 800], "nrgbd": [0, 500, 1000]}  # the raw frame numbers
    assert (r.resize, r.size) == ("dataset", 512 if protocol == "official" else 224)


def test_explicit_flags_override_the_preset(tree):
    got, r = _selected(tree, "video_depth", "paper", max_frames=4, stride=2, sequences=["crowd2"], datasets=["bonn"])
    assert got == {"bonn": {"crowd2": [0, 2, 4, 6]}}
    assert r.overridden == ("--datasets", "--sequences", "--max-frames", "--stride")
    got, r = _selected(
        tree, "video_depth", "official", size=224, alignments=("scale&shift",), datasets=["kitti", "bonn"]
    )
    assert got == {"kitti": {"drive_a": list(range(N))}, "bonn": {"balloon2": list(range(N)), "crowd2": list(range(N))}}
    assert (r.size, r.alignments) == (224, ("scale&shift",))
    got, _ = _selected(tree, "video_depth", "paper", datasets=["kitti"])  # not in the preset: reader defaults
    assert got == {"kitti": {"drive_a": list(range(N))}}
    got, _ = _selected(tree, "video_depth", "paper", sequences="all", datasets=["bonn"])
    assert list(got["bonn"]) == ["balloon2", "crowd2", "extra"]
    got, _ = _selected(tree, "relpose", "official", sequences="all", datasets=["sintel"], max_frames=3)
    assert got == {"sintel": {"alley_1": [0, 1, 2], "alley_2": [0, 1, 2]}}
    meta = r.meta()
    assert meta["protocol"] == "official" and meta["overridden"] == ["--datasets", "--size", "--alignments"]
    assert meta["datasets"]["bonn"]["frames"] == "all frames" and meta["alignments"] == ["scale&shift"]


def test_frame_selection_and_errors():
    assert FrameSelection(stride=3, first=90).indices(300) == list(range(0, 270, 3))
    assert FrameSelection(first=10).indices(4) == [0, 1, 2, 3]
    assert FrameSelection(stride=3, first=90).label() == "every 3rd frame, first 90"
    assert FrameSelection(first=10).label() == "first 10 frames" and FrameSelection().label() == "all frames"
    with pytest.raises(ConfigError, match="--stride"):
        FrameSelection(stride=0)
    with pytest.raises(ConfigError, match="--max-frames"):
        FrameSelection(first=0)
    with pytest.raises(
        ConfigError, match=r"^--protocol 'cvpr' is not a protocol of relpose; choose one of: paper, official$"
    ):
        get_protocol("relpose", "cvpr")
    with pytest.raises(ConfigError, match="--protocol 'default'"):
        get_protocol("relpose", "default")  # the absence of --protocol, not a name to pass
    with pytest.raises(ConfigError, match="video_depth only"):
        resolve(get_protocol("relpose", "paper"), model_size=512, alignments=("scale",))
    with pytest.raises(ConfigError, match="unknown benchmark 'eth3d'"):
        resolve(get_protocol("relpose", None), model_size=512, datasets=["eth3d"])
    assert parse_alignments("metric, s&s,metric") == ("metric", "scale&shift")
    with pytest.raises(ConfigError, match="choose from metric, scale, scale&shift"):
        parse_alignments("median")


def test_unknown_protocol_is_one_line_on_the_cli(tmp_path, capsys):
    assert main(["eval", "video_depth", "--data", str(tmp_path), "--protocol", "cvpr"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--protocol 'cvpr'" in err and "paper, official" in err


def test_the_paper_video_depth_preset_end_to_end(tmp_path):
    """12-frame Bonn at the model size (no resampling), oracle predictions x 2: the paper preset
    scores the first 10 frames, metric only (Abs Rel 1)."""
    make_bonn(tmp_path, views=12, size=(512, 384))
    r = resolve(get_protocol("video_depth", "paper"), model_size=512, datasets=["bonn"])
    suite = SUITES["video_depth"](alignments=r.alignments)
    plan = EvalPlan(combos=["none"], size=r.size, datasets=r.datasets)
    records, _ = evaluate(suite, OraclePredictor(scale=2.0), str(tmp_path), plan, log=lambda s: None)
    (rec,) = records
    assert rec.frame_ids == list(range(10))
    assert rec.metrics["metric/valid_pixels"] == pytest.approx(10 * 512 * 384, rel=0.05)  # 10 frames, not 12
    (scores,) = summarise(suite, records).values()
    assert set(scores["bonn"]) == {"metric/abs_rel", "metric/delta_1.25", "metric/sq_rel", "metric/rmse",
                                   "metric/log_rmse", "metric/delta_1.25^2", "metric/delta_1.25^3"}  # fmt: skip
    assert scores["bonn"]["metric/abs_rel"] == pytest.approx(1.0, abs=1e-5)  # 2x depth, no alignment
