"""The console script's verbs, run in-process."""

from __future__ import annotations

from gcut3r.cli import main


def test_smoke_runs_and_reports_agreement(capsys):
    assert main(["smoke", "--views", "3", "--height", "32", "--width", "48", "--threads", "1"]) == 0
    out = capsys.readouterr().out
    assert "smoke run finished" in out
    assert "streaming (model.step) equals recurrent mode" in out
    agreement = float(out.split("max |diff| ")[1].split()[0])
    assert agreement < 1e-5


def test_bad_arguments_give_a_clear_error(capsys):
    assert main(["smoke", "--height", "30"]) == 2
    assert "not a multiple of the patch size 16" in capsys.readouterr().err
