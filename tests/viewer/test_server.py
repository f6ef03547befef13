"""The viewer as a user starts it: a server on a free loopback port serves the page and stops
(bounded in time); ``gcut3r view`` and ``gcut3r reconstruct --view`` run until Ctrl-C; the HTML
export refuses to overwrite; a missing viser is a one-line error."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import pytest

from gcut3r.errors import ConfigError
from gcut3r.io.scene_folder import find_scenes
from gcut3r.viewer.access import viewer_url
from gcut3r.viewer.app import free_port, serve
from tests.inference.conftest import write_capture
from workflows.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _page(url: str) -> str:
    with urllib.request.urlopen(url, timeout=10) as r:
        assert r.status == 200
        return r.read().decode()


def _printed_url(lines: list[str], port: int) -> str:
    """The viewer URL (with its token) that the command printed."""
    urls = re.findall(rf"http://127\.0\.0\.1:{port}/\?token=[\w-]+", "".join(lines))
    assert urls, "".join(lines)
    return urls[-1]


def test_the_server_serves_the_page_and_stops(folder):
    port = free_port()
    t0 = time.perf_counter()
    server, app = serve(find_scenes(folder["root"]), port=port)
    url = viewer_url(server)
    try:
        assert "<html" in _page(url).lower()
        assert server.get_port() == port
        assert set(app.graph.shown) >= {"/points", "/cameras/0", "/trajectory/predicted", "/trajectory/prior"}
    finally:
        server.stop()
    assert time.perf_counter() - t0 < 30
    with pytest.raises(OSError):
        _page(url)


def _start(args: list[str], until: str, timeout: float = 120) -> tuple[subprocess.Popen, list[str]]:
    """Start ``gcut3r ARGS`` and read its output until a line contains ``until``."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "workflows.cli", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []
    found = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if until in line:
                found.set()

    threading.Thread(target=read, daemon=True).start()
    if not found.wait(timeout):
        proc.kill()
        pytest.fail(f"no {until!r} within {timeout} s:\n{''.join(lines)}")
    return proc, lines


def _interrupt(proc: subprocess.Popen) -> int:
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_gcut3r_view_serves_until_ctrl_c(folder):
    port = free_port()
    proc, lines = _start(["view", str(folder["root"]), "--port", str(port)], "viewing")
    try:
        assert f"http://127.0.0.1:{port}/?token=" in lines[-1]
        assert "<html" in _page(_printed_url(lines, port)).lower()
    finally:
        rc = _interrupt(proc)
    assert rc == 0


def test_reconstruct_view_streams_then_serves_the_outputs(tmp_path, guided_ckpt):
    cap = write_capture(tmp_path / "cap", views=4)
    port = free_port()
    args = ["reconstruct", str(cap["root"] / "images"), "--ckpt", str(guided_ckpt), "--out", str(tmp_path / "out")]
    args += ["--size", "224", "--poses", str(cap["root"] / "poses.txt"), "--no-progress"]
    proc, lines = _start([*args, "--view", "--view-port", str(port)], "now viewing")
    try:
        assert any(f"live view at http://127.0.0.1:{port}/?token=" in line for line in lines)
        assert "ms per frame" in lines[-1]
        assert "<html" in _page(_printed_url(lines, port)).lower()
        for name in ("cameras.json", "points.ply", "prior_trajectory.txt", "images/0003.jpg", "pointmaps/0003.npz"):
            assert (tmp_path / "out" / name).is_file(), name
    finally:
        rc = _interrupt(proc)
    assert rc == 0


def test_export_html_writes_a_standalone_page_and_never_overwrites(folder, tmp_path, capsys):
    page = tmp_path / "scene.html"
    assert main(["view", str(folder["root"]), "--export-html", str(page), "--conf-threshold", "1.0"]) == 0
    text = page.read_text()
    assert "__VISER_EMBED_DATA__" in text and len(text) > 100_000
    assert "no server needed" in capsys.readouterr().out
    page.write_text("mine")
    assert main(["view", str(folder["root"]), "--export-html", str(page)]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert page.read_text() == "mine"
    assert main(["view", str(folder["root"]), "--export-html", str(page), "--overwrite"]) == 0
    assert "__VISER_EMBED_DATA__" in page.read_text()


def test_user_errors_are_one_line(folder, tmp_path, capsys, monkeypatch):
    assert main(["view", str(tmp_path)]) == 2
    assert "neither cameras.json nor scenes" in capsys.readouterr().err
    assert main(["view", str(folder["root"]), "--frames", "3"]) == 2
    assert "give A:B" in capsys.readouterr().err
    assert main(["view", str(folder["root"]), "--scene", "gt"]) == 2
    assert "is not in" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "viser", None)  # as if the extra were not installed
    from gcut3r.viewer.viser_backend import require_viser

    with pytest.raises(ConfigError, match=r"pip install 'gcut3r\[viewer\]'"):
        require_viser()
    assert main(["view", str(folder["root"])]) == 2
    assert "gcut3r[viewer]" in capsys.readouterr().err
