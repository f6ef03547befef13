"""The viewer's socket streams the whole scene, so it talks only to its own page holding this run's
token: a foreign ``Origin`` (any page open in the user's browser), a DNS-rebinding ``Host``, a
missing or wrong token are refused with HTTP 403 before a byte of the scene is sent; the page
fetched with the printed URL sets the token cookie that its socket then carries. Same server for
``gcut3r view`` and ``reconstruct --view``. Loopback only."""

from __future__ import annotations

import socket
import time
import types
import urllib.error
import urllib.request
from urllib.parse import urlsplit

import msgspec
import numpy as np
import pytest
import viser
import zstandard
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from gcut3r.errors import ConfigError
from gcut3r.io.scene_folder import find_scenes
from gcut3r.viewer.access import ViewerAccess, viewer_access, viewer_url
from gcut3r.viewer.app import free_port, serve, start_server
from gcut3r.viewer.nodes import Points
from gcut3r.viewer.viser_backend import ViserBackend
from tests.viewer.conftest import write_folder

PROTOCOL = f"viser-v{viser.__version__}"


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    """``gcut3r view``'s server on a tiny scene: (server, printed URL, port)."""
    root = tmp_path_factory.mktemp("socket") / "recon"
    write_folder(root, views=3)
    port = free_port()
    server, _ = serve(find_scenes(root), port=port)
    try:
        yield server, viewer_url(server), port
    finally:
        server.stop()


def _ws(url: str) -> str:
    """The socket URL for a page URL (keeps the query: scripts may send the token there)."""
    return url.replace("http://", "ws://", 1)


def _scene(ws, until: str, seconds: float = 20.0) -> tuple[set[str], int]:
    """(names of the scene nodes received, bytes received) until a node named ``until`` arrived."""
    names: set[str] = set()
    total = 0
    deadline = time.monotonic() + seconds
    while until not in names and time.monotonic() < deadline:
        try:
            raw = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
        except TimeoutError:
            break
        total += len(raw)
        size, packed = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
        inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + packed], max_output_size=size)
        for message in msgspec.msgpack.decode(inner)["messages"]:
            if isinstance(message.get("name"), str):
                names.add(message["name"])
    return names, total


def _refused(uri: str, **kwargs) -> tuple[int, str, float]:
    """Open a socket that must be refused: (HTTP status, body, seconds)."""
    t0 = time.perf_counter()
    with pytest.raises(InvalidStatus) as e, connect(uri, subprotocols=[PROTOCOL], open_timeout=20, **kwargs) as ws:
        ws.recv(timeout=5)  # the scene, which must not come
    r = e.value.response
    return r.status_code, r.body.decode(errors="replace"), time.perf_counter() - t0


def _raw_upgrade(port: int, headers: dict[str, str], path: str = "/") -> bytes:
    """Every byte the server sends back to a hand-written WebSocket upgrade (for forged headers
    a client library would not send)."""
    lines = [f"GET {path} HTTP/1.1", "Upgrade: websocket", "Connection: Upgrade"]
    lines += ["Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==", "Sec-WebSocket-Version: 13"]
    lines += [f"Sec-WebSocket-Protocol: {PROTOCOL}", *(f"{k}: {v}" for k, v in headers.items())]
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        out = b""
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            try:
                chunk = s.recv(65536)
            except TimeoutError:
                break
            if not chunk:
                break
            out += chunk
    return out


FOREIGN = [
    "http://evil.example",
    "https://evil.example",
    "null",  # sandboxed iframes, file:// pages
    "http://127.0.0.1.evil.example:{port}",
    "http://localhost:{other}",  # another local web server's page
    "http://127.0.0.1:{other}",
    "http://evil.example:{port}",
]


@pytest.mark.parametrize("origin", FOREIGN)
def test_a_foreign_origin_is_refused_even_with_the_token(viewer, origin):
    _, url, port = viewer
    origin = origin.format(port=port, other=port + 1)
    status, body, seconds = _refused(_ws(url), origin=origin)
    assert status == 403 and "foreign Origin" in body
    assert seconds < 5


def test_a_dns_rebinding_host_is_refused_and_sends_no_scene(viewer):
    """A page of evil.example whose name now resolves to 127.0.0.1: Origin and Host agree, both
    name evil.example; with the token even, nothing but the 403 comes back."""
    server, _, port = viewer
    token = viewer_access(server).token
    for origin in (f"http://evil.example:{port}", None):
        headers = {"Host": f"evil.example:{port}", **({"Origin": origin} if origin else {})}
        reply = _raw_upgrade(port, headers, f"/?token={token}")
        assert reply.startswith(b"HTTP/1.1 403"), reply[:200]
        assert len(reply) < 1000 and b"loopback" in reply
    # the same hand-written upgrade with this viewer's own Host and Origin is served the scene
    reply = _raw_upgrade(port, {"Host": f"127.0.0.1:{port}", "Origin": f"http://127.0.0.1:{port}"}, f"/?token={token}")
    assert reply.startswith(b"HTTP/1.1 101") and len(reply) > 100_000


@pytest.mark.parametrize("how", ["none", "wrong query", "wrong cookie", "other run"])
def test_b_own_origin_without_the_right_token_is_refused(viewer, how):
    server, _, port = viewer
    base = f"ws://127.0.0.1:{port}/"
    own = f"http://127.0.0.1:{port}"
    cookie = viewer_access(server).cookie_name(port)
    if how == "none":
        status, body, _ = _refused(base, origin=own)
    elif how == "wrong query":
        status, body, _ = _refused(base + "?token=" + "x" * 43, origin=own)
    elif how == "wrong cookie":
        status, body, _ = _refused(base, origin=own, additional_headers={"Cookie": f"{cookie}=guess"})
    else:  # the token of another viewer (another run): per-run, not shared
        other = start_server("127.0.0.1", free_port())
        try:
            token = viewer_access(other).token
        finally:
            other.stop()
        assert token != viewer_access(server).token
        status, body, _ = _refused(f"{base}?token={token}", origin=own)
    assert status == 403 and "token" in body
    status, _, _ = _refused(base)  # no Origin (a script) and no token
    assert status == 403


@pytest.mark.parametrize("origin", ["http://127.0.0.1:{port}", "http://localhost:{port}", "http://[::1]:{port}", None])
def test_c_own_origin_and_token_receive_the_scene(viewer, origin):
    _, url, port = viewer
    kwargs = {"origin": origin.format(port=port)} if origin else {}
    with connect(_ws(url), subprotocols=[PROTOCOL], open_timeout=20, **kwargs) as ws:
        names, total = _scene(ws, "/points")
    assert {"/points", "/cameras/0", "/trajectory/predicted"} <= names
    assert total > 100_000


def test_the_page_needs_the_token_and_hands_the_socket_a_cookie(viewer):
    """The browser's way: the printed URL's page sets an HttpOnly, SameSite=Strict cookie; the
    page's socket (viser drops the query from its URL) carries only that cookie."""
    server, url, port = viewer
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=10)
    assert e.value.code == 403 and "?token=" in e.value.read().decode()
    with urllib.request.urlopen(url, timeout=10) as r:
        assert r.status == 200 and b"<html" in r.read().lower()
        set_cookie = r.headers["Set-Cookie"]
    name, value = set_cookie.split(";")[0].split("=", 1)
    assert name == viewer_access(server).cookie_name(port) and value == viewer_access(server).token
    assert {"HttpOnly", "SameSite=Strict", "Path=/"} <= {a.strip() for a in set_cookie.split(";")}
    headers = {"Cookie": f"other=1; {name}={value}"}
    with connect(f"ws://127.0.0.1:{port}", subprotocols=[PROTOCOL], origin=f"http://127.0.0.1:{port}",
                 additional_headers=headers, open_timeout=20) as ws:  # fmt: skip
        names, _ = _scene(ws, "/points")
    assert "/points" in names


def test_the_printed_url_names_the_port_and_a_fresh_token(viewer):
    server, url, port = viewer
    parts = urlsplit(url)
    assert (parts.scheme, parts.hostname, parts.port, parts.path) == ("http", "127.0.0.1", port, "/")
    token = parts.query.removeprefix("token=")
    assert token == viewer_access(server).token and len(token) >= 40  # 32 random bytes


def test_the_live_view_server_is_guarded_the_same_way():
    """``reconstruct --view`` starts its server with ``start_server`` and draws as frames come."""
    port = free_port()
    server = start_server("127.0.0.1", port)
    try:
        rng = np.random.default_rng(0)
        xyz = rng.normal(size=(2000, 3)).astype(np.float32)
        ViserBackend(server).add("/live/points/0", Points(xyz, np.full((2000, 3), 200, np.uint8), 0.01))
        url = viewer_url(server)
        status, _, _ = _refused(_ws(url), origin="http://evil.example")
        assert status == 403
        status, _, _ = _refused(f"ws://127.0.0.1:{port}/", origin=f"http://127.0.0.1:{port}")
        assert status == 403
        with connect(_ws(url), subprotocols=[PROTOCOL], origin=f"http://127.0.0.1:{port}", open_timeout=20) as ws:
            names, _ = _scene(ws, "/live/points/0")
        assert "/live/points/0" in names
    finally:
        server.stop()


@pytest.mark.parametrize(
    ("host", "origin", "host_header", "ok"),
    [
        ("127.0.0.1", "http://localhost:9000", "localhost:9000", True),  # ssh -L 9000:localhost:8080
        ("127.0.0.1", "http://127.0.0.1:8080", "localhost:8080", True),  # loopback aliases, same port
        ("127.0.0.1", "http://localhost:3000", "127.0.0.1:8080", False),  # another local page
        ("127.0.0.1", "http://127.0.0.1:8080/x", "127.0.0.1:8080", False),
        ("127.0.0.1", "http://user@127.0.0.1:8080", "127.0.0.1:8080", False),
        ("127.0.0.1", None, "127.0.0.1:8080", True),  # not a browser: the token decides
        ("127.0.0.1", None, "evil.example:8080", False),
        ("0.0.0.0", "http://192.168.1.5:8080", "192.168.1.5:8080", True),  # every interface: same origin
        ("0.0.0.0", "http://evil.example:8080", "192.168.1.5:8080", False),
        ("0.0.0.0", "http://192.168.1.5:8081", "192.168.1.5:8080", False),
        ("192.168.1.5", "http://127.0.0.1:8080", "192.168.1.5:8080", False),
    ],
)
def test_origin_rule(host, origin, host_header, ok):
    assert (ViewerAccess(host, "t").origin_refusal(origin, host_header) is None) == ok


def test_a_viser_that_bypasses_the_hook_is_refused_loudly(monkeypatch):
    """As if viser started its websockets server another way: the viewer stops it and says so
    instead of serving the scene unguarded."""
    import websockets
    import websockets.asyncio.server as ws_server
    from viser.infra import _infra

    proxy = types.SimpleNamespace(
        asyncio=types.SimpleNamespace(server=types.SimpleNamespace(serve=ws_server.serve)),
        exceptions=websockets.exceptions,
        datastructures=websockets.datastructures,
    )
    monkeypatch.setattr(_infra, "websockets", proxy)
    port = free_port()
    with pytest.raises(ConfigError, match="cannot guard"):
        start_server("127.0.0.1", port)
    with pytest.raises(OSError):  # the unguarded server was stopped
        socket.create_connection(("127.0.0.1", port), timeout=2).close()


EVIL_PAGE = """<html><body><pre id="out">pending</pre><script>
const out = document.getElementById("out");
let bytes = 0, opened = false;
const ws = new WebSocket("ws://127.0.0.1:{port}/?token={token}", ["{protocol}"]);
ws.binaryType = "arraybuffer";
ws.onopen = () => {{ opened = true; out.textContent = "open"; }};
ws.onmessage = (e) => {{ bytes += e.data.byteLength; out.textContent = `open bytes=${{bytes}}`; }};
ws.onclose = () => {{ out.textContent = `closed opened=${{opened}} bytes=${{bytes}}`; }};
</script></body></html>"""


def test_a_page_of_another_origin_in_a_real_browser_gets_nothing(viewer, tmp_path):
    """Headless Chromium opens a page served from another loopback port that knows even the
    token; the browser's own Origin header gets its socket refused: no byte of the scene."""
    import http.server
    import subprocess
    import threading

    from tests.viewer.browser import FLAGS, chromium

    exe = chromium()
    server, _, port = viewer
    page = EVIL_PAGE.format(port=port, token=viewer_access(server).token, protocol=PROTOCOL)
    (tmp_path / "evil.html").write_text(page)

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, directory=str(tmp_path), **kwargs)

        def log_message(self, *args):
            pass

    evil = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        cmd = [exe, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=10000", "--dump-dom"]
        done = subprocess.run(
            [*cmd, f"http://127.0.0.1:{evil.server_address[1]}/evil.html"], capture_output=True, text=True, timeout=300
        )
    finally:
        evil.shutdown()
        evil.server_close()
    assert "closed opened=false bytes=0" in done.stdout, done.stdout[-2000:] + done.stderr[-2000:]
