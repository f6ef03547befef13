"""Weights files are untrusted input: a crafted config is refused from the file's metadata and
tensor shapes before anything large is built, wrong types name the file and the field, Hub names
stay inside the cache, the model card header cannot be forged, exports get ordinary file modes."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
import torch

import gcut3r
from gcut3r.backbone.config import CUT3RConfig
from gcut3r.errors import ConfigError, UserError
from gcut3r.hub import HubPath
from workflows.cli import main

TINY = gcut3r.get_preset("cut3r_tiny_dpt").to_dict()
GUIDED = {"modalities": ["intrinsics", "pose", "depth"], "num_heads": 2, "encoder_depth": 2, "taps": [0, 1, 2, 3]}


def _crafted(path: Path, config: dict | None = None, guidance: dict | None = None, **meta: str) -> Path:
    """A ~1 kB safetensors file: one dummy tensor and the given metadata."""
    from safetensors.torch import save_file

    fields = {"gcut3r_format": "1", "config": json.dumps(TINY if config is None else config)}
    if guidance is not None:
        fields["guidance"] = json.dumps(guidance)
    fields.update(meta)
    save_file({"w": torch.zeros(1)}, str(path), metadata=fields)
    return path


def _refusal(path: Path, **kw) -> tuple[str, float]:
    start = time.perf_counter()
    with pytest.raises(UserError) as info:
        gcut3r.load_model(path, **kw)
    return str(info.value), time.perf_counter() - start


@pytest.mark.parametrize("depth", [20_000, 200_000])
def test_a_deep_config_in_a_tiny_file_is_refused_at_once(tmp_path, depth):
    path = _crafted(tmp_path / "deep.safetensors", {**TINY, "enc_depth": depth})
    assert path.stat().st_size < 2000
    msg, seconds = _refusal(path)
    assert seconds < 0.5, seconds  # was 142 s and 1.5 GB for 20000
    assert "deep.safetensors" in msg and "enc_depth" in msg and str(depth) in msg and "\n" not in msg
    # the same config in a .pth and through `info --ckpt` / `export`
    torch.save({"gcut3r_format": 1, "config": {**TINY, "enc_depth": depth}, "model": {}}, tmp_path / "deep.pth")
    assert "enc_depth" in _refusal(tmp_path / "deep.pth")[0]
    assert main(["info", "--ckpt", str(path)]) == 2
    assert main(["export", str(path), str(tmp_path / "out.pth")]) == 2
    assert not (tmp_path / "out.pth").exists()


def test_a_config_within_the_limits_is_refused_from_the_file_before_building(tmp_path, tiny_model, monkeypatch):
    monkeypatch.setattr(torch.nn.Module, "to_empty", lambda *a, **k: pytest.fail("memory was allocated"))
    # depths that pass the range checks, but the file holds far fewer values than they need
    path = _crafted(tmp_path / "small.safetensors", {**TINY, "enc_depth": 48, "dec_depth": 48})
    msg, seconds = _refusal(path)
    assert seconds < 0.5, seconds
    assert "small.safetensors" in msg and "needs at least" in msg and "hold 1;" in msg
    # enough values, but not the blocks the config implies: refused from the names, no build
    monkeypatch.setattr(gcut3r.CUT3R, "__init__", lambda *a, **k: pytest.fail("the model was built"))
    gcut3r.save_model(tiny_model, tmp_path / "ok.pth")
    ckpt = torch.load(tmp_path / "ok.pth", weights_only=True)
    torch.save({**ckpt, "config": {**TINY, "enc_depth": 3}}, tmp_path / "blocks.pth")
    msg, seconds = _refusal(tmp_path / "blocks.pth")
    assert "blocks.pth" in msg and "3 blocks enc_blocks.0..2" in msg and "hold 2 (0, 1)" in msg and seconds < 0.5


def test_shapes_are_compared_before_the_weights_are_allocated(tmp_path, tiny_model, monkeypatch):
    # the right names, but a config 4x as wide as the tensors: refused on the meta device
    gcut3r.save_model(tiny_model, tmp_path / "ok.safetensors")
    from safetensors import safe_open
    from safetensors.torch import save_file

    with safe_open(str(tmp_path / "ok.safetensors"), "pt") as f:
        tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    wide = {**TINY, "dec_embed_dim": 64, "dec_num_heads": 4, "state_dec_num_heads": 4}
    save_file(tensors, str(tmp_path / "wide.safetensors"), metadata={"gcut3r_format": "1", "config": json.dumps(wide)})
    with monkeypatch.context() as m:
        m.setattr(torch.nn.Module, "to_empty", lambda *a, **k: pytest.fail("memory was allocated"))
        msg, _ = _refusal(tmp_path / "wide.safetensors")
    assert "wide.safetensors" in msg and "mismatched" in msg and ".bias: checkpoint (16,) vs model (64,)" in msg
    # the genuine file, and the official-format fixture, still load
    assert gcut3r.load_model(tmp_path / "ok.safetensors").config == tiny_model.config


def test_official_format_checkpoints_pass_the_pre_check(tiny_dir, tiny_model):
    model = gcut3r.load_model(tiny_dir / "model_official_format.pth")
    sd, ref = model.state_dict(), tiny_model.state_dict()
    assert sd.keys() == ref.keys() and all(torch.equal(sd[k], ref[k]) for k in sd)


BAD_FIELDS = [
    ({"enc_depth": "2"}, "enc_depth", "'2'"),
    ({"enc_depth": 2.5}, "enc_depth", "2.5"),
    ({"enc_depth": True}, "enc_depth", "True"),
    ({"enc_embed_dim": -64}, "enc_embed_dim", "-64"),
    ({"state_size": 1e9}, "state_size", "1000000000.0"),
    ({"state_size": 10**9}, "state_size", "1000000000"),
    ({"img_size": ["a", 64]}, "img_size", "'a'"),
    ({"mlp_ratio": "4"}, "mlp_ratio", "'4'"),
    ({"norm_im2_in_dec": "yes"}, "norm_im2_in_dec", "'yes'"),
    ({"head_type": 3}, "head_type", "3"),
    ({"depth_mode": ["exp", "x", 1]}, "depth_mode", "'x'"),
]


@pytest.mark.parametrize(("change", "field", "shown"), BAD_FIELDS)
def test_wrong_types_and_ranges_in_a_files_config_name_the_file_and_the_field(tmp_path, change, field, shown):
    path = _crafted(tmp_path / "typed.safetensors", {**TINY, **change})
    msg, seconds = _refusal(path)
    assert "typed.safetensors" in msg and field in msg and shown in msg and "expected" in msg, msg
    assert "\n" not in msg and seconds < 0.5


BAD_GUIDANCE = [
    ({"modality_args": {"depth": {"bogus": 1}}}, "modality_args.depth.bogus"),
    ({"modality_args": {"depth": {"max_depth": "far"}}}, "modality_args.depth.max_depth"),
    ({"modality_args": {"depth": {"encoder_depth": 10**6}}}, "modality_args.depth.encoder_depth"),
    ({"modality_args": {"depth": 3}}, "modality_args.depth"),
    ({"encoder_depth": "2"}, "encoder_depth"),
    ({"encoder_depth": 10**6}, "encoder_depth"),
    ({"embed_dim": 0}, "embed_dim"),
    ({"taps": [0, "1"]}, "taps"),
    ({"modalities": [1]}, "modalities"),
    ({"shared_encoder": 1}, "shared_encoder"),
]


@pytest.mark.parametrize(("change", "field"), BAD_GUIDANCE)
def test_wrong_guidance_fields_name_the_file_and_the_field(tmp_path, change, field):
    path = _crafted(tmp_path / "guided.safetensors", guidance={**GUIDED, **change})
    msg, seconds = _refusal(path)
    assert "guided.safetensors" in msg and field in msg and ("expected" in msg or "accepts" in msg), msg
    assert "\n" not in msg and seconds < 0.5


def test_the_limits_also_hold_for_configs_built_in_python():
    with pytest.raises(ConfigError, match=r"enc_depth.*20000.*expected an integer in 1\.\.64"):
        CUT3RConfig(enc_depth=20_000)
    with pytest.raises(ConfigError, match="unknown CUT3RConfig keys"):
        CUT3RConfig.from_dict({"enc_dept": 2})
    assert CUT3RConfig.from_dict(json.loads(json.dumps(TINY))) == gcut3r.get_preset("cut3r_tiny_dpt")


def test_unknown_format_versions_and_foreign_dtypes_are_refused(tmp_path, tiny_model):
    msg, _ = _refusal(_crafted(tmp_path / "v2.safetensors", gcut3r_format="2"))
    assert "v2.safetensors" in msg and "gcut3r_format 2" in msg and "1" in msg
    msg, _ = _refusal(_crafted(tmp_path / "vx.safetensors", gcut3r_format="one"))
    assert "vx.safetensors" in msg and "gcut3r_format" in msg
    torch.save({"gcut3r_format": 7, "config": TINY, "model": {}}, tmp_path / "v7.pth")
    assert "gcut3r_format 7" in _refusal(tmp_path / "v7.pth")[0]
    for dtype in (torch.int8, torch.bool):
        sd = dict(tiny_model.state_dict())
        sd["decoder_embed.weight"] = sd["decoder_embed.weight"].to(dtype)
        torch.save({"gcut3r_format": 1, "config": TINY, "model": sd}, tmp_path / "dtype.pth")
        msg, _ = _refusal(tmp_path / "dtype.pth")
        assert "decoder_embed.weight" in msg and str(dtype) in msg, msg
    # float16 storage is a supported choice (export --dtype float16)
    gcut3r.save_model(tiny_model, tmp_path / "half.safetensors", dtype=torch.float16)
    assert gcut3r.load_model(tmp_path / "half.safetensors").decoder_embed.weight.dtype == torch.float32


def test_fit_on_an_inference_checkpoint_points_to_init_checkpoint(tmp_path, plain_ckpt, capsys):
    from tests.train.fit_helpers import CONF

    args = ["--config", str(CONF), f"--trainer.default_root_dir={tmp_path}", f"--ckpt_path={plain_ckpt}"]
    assert main(["fit", *args]) == 2
    err = capsys.readouterr().err
    assert "is not a training checkpoint" in err and "model.init_args.init_checkpoint" in err
    assert "KeyError" not in err and "Traceback" not in err


@pytest.mark.parametrize(("preset", "taps"), [("cut3r_tiny_dpt", "[0, 1, 2, 3]"), ("cut3r_512_dpt", "[0, 1, 2, 3, 4]")])
def test_info_default_taps_follow_the_preset(capsys, preset, taps):
    assert main(["info", "--preset", preset]) == 0
    assert f"taps {taps}" in capsys.readouterr().out
    assert main(["info", "--preset", "cut3r_tiny_dpt", "--fusion", "pow3r", "--priors", "depth"]) == 0
    assert "taps [0, 1, 2]" in capsys.readouterr().out


@pytest.mark.parametrize(
    "name",
    [
        "hf://me/../m.pth",
        "hf://me/repo/../../m.pth",
        "hf://me/repo/sub/./m.pth",
        "hf://me/repo@..%2F..%2Fx/m.pth",
        "hf://me/repo@../m.pth",
        "hf://me/repo@refs/pr/../m.pth",
        "hf://../repo/m.pth",
        "hf://me/re%20po/m.pth",
        "hf://me/re po/m.pth",
        "hf://me/-repo/m.pth",
        "hf://me/repo./m.pth",
        "hf://me/re--po/m.pth",
        "hf://me/repo@v1%0A/m.pth",
    ],
)
def test_hub_names_stay_inside_the_cache(name):
    with pytest.raises(ConfigError) as info:
        HubPath.parse(name)
    assert "\n" not in str(info.value) and name in str(info.value)


def test_hub_names_that_are_fine_still_parse():
    assert HubPath.parse("hf://Me-2/gcut3r_tiny.v1@v1.0/sub/m.safetensors") == HubPath(
        "Me-2/gcut3r_tiny.v1", "sub/m.safetensors", "v1.0"
    )
    assert HubPath.parse("hf://me/repo@feature%2Fx/m.pth").revision == "feature/x"


def test_a_license_with_newlines_cannot_forge_the_model_card(tmp_path, plain_ckpt, capsys):
    hub = tmp_path / "hub"
    assert main(["export", str(plain_ckpt), "--hub-dir", str(hub), "--license", "mit\ntags:\n- evil"]) == 2
    err = capsys.readouterr().err
    assert "--license" in err and "one line" in err and not hub.exists()
    assert main(["export", str(plain_ckpt), "--hub-dir", str(hub), "--license", "apache-2.0"]) == 0
    assert (hub / "README.md").read_text().startswith("---\nlicense: apache-2.0\nlibrary_name: gcut3r\n")


def test_exports_get_the_mode_of_an_ordinary_new_file(tmp_path, tiny_model):
    old = os.umask(0o027)
    try:
        for name in ("m.pth", "m.safetensors"):
            gcut3r.save_model(tiny_model, tmp_path / name)
        (tmp_path / "plain").write_text("x")
    finally:
        os.umask(old)
    modes = {p.name: p.stat().st_mode & 0o777 for p in tmp_path.iterdir()}
    assert modes == {"m.pth": 0o640, "m.safetensors": 0o640, "plain": 0o640}


def test_state_dict_entries_must_be_named_tensors(tmp_path):
    for model in ({"w": 3}, {7: torch.zeros(1)}):
        torch.save({"gcut3r_format": 1, "config": TINY, "model": model}, tmp_path / "odd.pth")
        msg, _ = _refusal(tmp_path / "odd.pth")
        assert "odd.pth" in msg and "is not a named tensor" in msg
