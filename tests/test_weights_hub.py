"""Weights in the formats people publish: safetensors (no pickle) with bit-equal outputs to the
.pth path, ``hf://`` names through a Hugging Face cache in offline mode, and a Hub-ready folder."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import gcut3r
from gcut3r.checkpoint import checkpoint_available
from gcut3r.errors import ConfigError
from gcut3r.hub import HubPath
from gcut3r.weights_file import WeightsFileError
from tests.test_checkpoint import _outputs, _same
from workflows.cli import main

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def guided():
    from modalities import PAPER

    torch.manual_seed(0)
    model = gcut3r.GCUT3R(
        gcut3r.get_preset("cut3r_tiny_dpt"),
        gcut3r.GuidanceConfig(PAPER, num_heads=2, encoder_depth=2, taps=(0, 1, 2, 3)),
    )
    with torch.no_grad():
        for name, p in model.guidance.named_parameters():
            if name.startswith("zero_convs"):
                p.normal_(0, 0.02)
    return model.eval()


def test_safetensors_round_trip_is_bit_equal_to_pth(tmp_path, tiny_model, guided, load_case, monkeypatch):
    for label, model in (("cut3r", tiny_model), ("gcut3r", guided)):
        gcut3r.save_model(model, tmp_path / f"{label}.pth", extra={"note": label})
        gcut3r.save_model(model, tmp_path / f"{label}.safetensors", extra={"note": label})
        # the safetensors path unpickles nothing: torch.load is never called
        with monkeypatch.context() as m:
            m.setattr(torch, "load", lambda *a, **k: pytest.fail("torch.load used for safetensors"))
            st = gcut3r.load_model(tmp_path / f"{label}.safetensors")
            raw = gcut3r.safe_load(tmp_path / f"{label}.safetensors")
        pth = gcut3r.load_model(tmp_path / f"{label}.pth")
        assert type(st) is type(pth) is type(model) and st.config == pth.config
        assert raw["extra"] == {"note": label} and raw["gcut3r_version"] == gcut3r.__version__
        sd_a, sd_b = st.state_dict(), pth.state_dict()
        assert sd_a.keys() == sd_b.keys() and all(torch.equal(sd_a[k], sd_b[k]) for k in sd_a)
        _same(_outputs(st, load_case), _outputs(pth, load_case))
    assert gcut3r.load_model(tmp_path / "gcut3r.safetensors").guidance_config == guided.guidance_config


def test_bad_safetensors_files_are_one_line_errors(tmp_path):
    from safetensors.torch import save_file

    save_file({"w": torch.zeros(2)}, str(tmp_path / "plain.safetensors"))
    with pytest.raises(WeightsFileError, match="without gcut3r metadata"):
        gcut3r.load_model(tmp_path / "plain.safetensors")
    (tmp_path / "cut.safetensors").write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json")
    with pytest.raises(WeightsFileError, match="not a readable safetensors file"):
        gcut3r.load_model(tmp_path / "cut.safetensors")


def test_hub_names_parse():
    assert HubPath.parse("hf://me/repo/model.safetensors") == HubPath("me/repo", "model.safetensors")
    assert HubPath.parse("hf://me/repo@v2/sub/m.pth") == HubPath("me/repo", "sub/m.pth", "v2")
    assert HubPath.parse("hf://me/repo@refs/pr/7/m.pth") == HubPath("me/repo", "m.pth", "refs/pr/7")
    assert HubPath.parse("hf://me/repo@refs/convert/st/a/m.pth") == HubPath("me/repo", "a/m.pth", "refs/convert/st")
    assert HubPath.parse("hf://me/repo@feature%2Fx/m.pth") == HubPath("me/repo", "m.pth", "feature/x")
    assert HubPath.parse("hf://me/refs/pr/m.pth") == HubPath("me/refs", "pr/m.pth")  # no @: plain path
    with pytest.raises(ConfigError, match="@refs/pr/NAME/FILE"):
        HubPath.parse("hf://me/repo@refs/pr/7")
    for bad in ("hf://me/model.safetensors", "hf://me/repo@/m.pth", "hf://me//m.pth"):
        with pytest.raises(ConfigError, match="hf://ORG/REPO"):
            HubPath.parse(bad)
    assert checkpoint_available("hf://me/repo/m.pth") and not checkpoint_available("missing.pth")


def _fake_cache(cache: Path, weights: Path, revisions: tuple[str, ...] = ("main",)) -> None:
    """The layout huggingface_hub keeps: models--ORG--REPO/{refs/REV, snapshots/COMMIT/FILE}
    (a revision with "/" is a nested file under refs/)."""
    commit = "0123456789abcdef0123456789abcdef01234567"
    repo = cache / "models--me--gcut3r-tiny"
    (repo / "snapshots" / commit).mkdir(parents=True)
    (repo / "snapshots" / commit / "model.safetensors").write_bytes(weights.read_bytes())
    for revision in revisions:
        (repo / "refs" / revision).parent.mkdir(parents=True, exist_ok=True)
        (repo / "refs" / revision).write_text(commit)


def _in_offline_process(code: str, cache: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HUB_CACHE": str(cache), "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


def test_hf_names_resolve_from_the_cache_offline(tmp_path, guided):
    gcut3r.save_model(guided, tmp_path / "w.safetensors")
    _fake_cache(tmp_path / "cache", tmp_path / "w.safetensors", revisions=("v1", "refs/pr/7"))
    ref = {k: v for k, v in guided.state_dict().items()}
    torch.save(ref, tmp_path / "ref.pt")
    code = (
        "import torch, gcut3r\n"
        f"ref = torch.load({str(tmp_path / 'ref.pt')!r}, weights_only=True)\n"
        "for rev in ('v1', 'refs/pr/7'):\n"
        "    m = gcut3r.load_model(f'hf://me/gcut3r-tiny@{rev}/model.safetensors')\n"
        "    assert all(torch.equal(m.state_dict()[k], v) for k, v in ref.items())\n"
        "print('ok', type(m).__name__)\n"
    )
    done = _in_offline_process(code, tmp_path / "cache")
    assert done.returncode == 0 and "ok GCUT3R" in done.stdout, done.stderr[-3000:]
    # a file the cache does not hold, offline: the loader's one-line error says what to do
    code = (
        "from workflows.cli import main\nraise SystemExit(main(['inspect', 'hf://me/gcut3r-tiny/other.safetensors']))"
    )
    done = _in_offline_process(code, tmp_path / "cache")
    assert done.returncode == 2, done.stderr[-3000:]
    assert "not in the Hugging Face cache" in done.stderr and "HF_HUB_OFFLINE=1" in done.stderr
    assert "Traceback" not in done.stderr


def test_export_to_safetensors_and_a_hub_folder(tmp_path, guided, load_case, capsys):
    gcut3r.save_model(guided, tmp_path / "g.pth")
    assert main(["export", str(tmp_path / "g.pth"), str(tmp_path / "g.safetensors")]) == 0
    _same(_outputs(gcut3r.load_model(tmp_path / "g.safetensors"), load_case), _outputs(guided, load_case))
    assert main(["export", str(tmp_path / "g.pth"), "--hub-dir", str(tmp_path / "hub")]) == 0
    assert "huggingface-cli upload ORG/REPO" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "hub").iterdir()) == ["README.md", "config.json", "model.safetensors"]
    config = json.loads((tmp_path / "hub" / "config.json").read_text())
    assert config["architecture"] == "GCUT3R" and config["guidance"]["modalities"] == list(
        guided.guidance_config.modalities
    )
    card = (tmp_path / "hub" / "README.md").read_text()
    assert card.startswith("---\nlicense: cc-by-nc-sa-4.0\nlibrary_name: gcut3r\n")
    _same(_outputs(gcut3r.load_model(tmp_path / "hub" / "model.safetensors"), load_case), _outputs(guided, load_case))
    # never over a file or a non-empty folder unasked; exactly one of OUT and --hub-dir
    assert main(["export", str(tmp_path / "g.pth"), "--hub-dir", str(tmp_path / "hub")]) == 2
    assert "not empty" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "g.pth")]) == 2
    assert "one of the two" in capsys.readouterr().err
