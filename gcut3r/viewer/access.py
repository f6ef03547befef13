"""Who may talk to a running viewer: its own page, holding this run's token.

viser serves the viewer's page and its WebSocket (which streams the whole scene: points, cameras
with their images) from one port. Any page open in the user's browser can open a WebSocket to
``127.0.0.1``, and any local process can connect, so every request on that port (page or socket)
must pass :meth:`ViewerAccess.refusal`:

- ``Origin``, when present (browsers always send it on WebSocket upgrades), must be the viewer's
  own page: for a loopback server a loopback name (``localhost``, ``127.x.x.x``, ``[::1]``) with
  the port the browser used (the ``Host`` header, so an SSH tunnel's local port works); for a
  server on another interface exactly the ``Host`` header's ``host:port``.
- a loopback server refuses a ``Host`` that is not a loopback name (a DNS-rebinding page names
  its own domain there).
- every request carries this run's token (:func:`secrets.token_urlsafe`): ``?token=`` in the
  printed URL, which the page's response turns into an ``HttpOnly; SameSite=Strict`` cookie that
  the browser then sends with the page's WebSocket upgrade (viser's client drops the query string
  from the socket's URL); scripts may send either.

Refusals are HTTP 403 before anything else is sent. The check is inserted as the
``process_request`` hook of the ``websockets`` server that viser starts
(:func:`start_guarded_server`); a viser whose server does not go through that hook is refused
loudly (:class:`~gcut3r.errors.ConfigError`), never served unguarded.
"""

from __future__ import annotations

import hmac
import http
import ipaddress
import logging
import secrets
import threading
import weakref
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlsplit

from gcut3r.errors import ConfigError

#: The query parameter of the printed URL that holds the token.
TOKEN_PARAM = "token"
#: Bound hosts that mean "every interface".
WILDCARD_HOSTS = frozenset({"", "0.0.0.0", "::"})

_LOG = logging.getLogger(__name__)
# the hook swaps a module attribute of ``websockets`` while one viser server starts: one at a time
_HOOK_LOCK = threading.Lock()
_ACCESS: weakref.WeakKeyDictionary[Any, ViewerAccess] = weakref.WeakKeyDictionary()


def is_loopback_name(name: str | None) -> bool:
    """Whether ``name`` (a host name or IP, without brackets) is ``localhost`` or a loopback IP."""
    if not name:
        return False
    if name.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def _authority(text: str, default_port: int = 80) -> tuple[str, int] | None:
    """``"host:port"`` (or ``"[::1]:port"``, ``"host"``) -> (lower-case host, port); None when
    it does not parse."""
    try:
        parts = urlsplit("//" + text)
        host, port = parts.hostname, parts.port
    except ValueError:
        return None
    if not host or parts.username is not None or parts.path or parts.query:
        return None
    return host.lower(), default_port if port is None else port


def _cookies(values: list[str]) -> dict[str, str]:
    """The name=value pairs of ``Cookie`` headers (the first of each name)."""
    out: dict[str, str] = {}
    for value in values:
        for pair in value.split(";"):
            name, sep, val = pair.strip().partition("=")
            if sep:
                out.setdefault(name, val)
    return out


@dataclass(frozen=True)
class ViewerAccess:
    """The access rule of one viewer server.

    Args:
        host: The interface the server is bound to (``127.0.0.1``, ``0.0.0.0``, ...).
        token: This run's secret (:func:`secrets.token_urlsafe`).
    """

    host: str
    token: str

    @property
    def loopback(self) -> bool:
        """Whether the server listens on loopback only."""
        return is_loopback_name(self.host.strip("[]"))

    def cookie_name(self, port: int) -> str:
        """The cookie that holds the token (named by port: browsers share cookies across ports)."""
        return f"gcut3r-viewer-{port}"

    def url(self, port: int) -> str:
        """The URL to open: the page, with the token."""
        host = "127.0.0.1" if self.host in WILDCARD_HOSTS else self.host
        if ":" in host and not host.startswith("["):
            host = f"[{host}]"
        return f"http://{host}:{port}/?{TOKEN_PARAM}={self.token}"

    def origin_refusal(self, origin: str | None, host_header: str | None) -> str | None:
        """Why ``Origin`` / ``Host`` are not this viewer's own page, or None when they are."""
        host = _authority(host_header or "")
        if host is None:
            return f"Host header {host_header!r} does not parse"
        if self.loopback and not is_loopback_name(host[0]):
            return f"Host {host_header!r} is not a loopback name of this viewer"
        if origin is None:  # not a browser: the token decides
            return None
        parts = urlsplit(origin)
        default = 443 if parts.scheme == "https" else 80
        seen = _authority(parts.netloc, default) if parts.scheme in ("http", "https") else None
        if seen is None or parts.path not in ("", "/"):
            return f"foreign Origin {origin!r}"
        same = is_loopback_name(seen[0]) and seen[1] == host[1] if self.loopback else seen == host
        return None if same else f"foreign Origin {origin!r}"

    def presented_token(self, path: str, cookies: list[str], port: int) -> tuple[str | None, bool]:
        """(the token a request carries, whether it came in the query string)."""
        query = parse_qs(urlsplit(path).query).get(TOKEN_PARAM)
        if query:
            return query[0], True
        return _cookies(cookies).get(self.cookie_name(port)), False

    def token_ok(self, presented: str | None) -> bool:
        """Whether ``presented`` is this run's token (constant-time comparison)."""
        return presented is not None and hmac.compare_digest(presented.encode(), self.token.encode())

    def refusal(self, path: str, headers: Any, port: int) -> str | None:
        """Why a request (its path with query, its headers) is refused, or None."""
        origins, hosts = headers.get_all("Origin"), headers.get_all("Host")
        if len(origins) > 1 or len(hosts) > 1:
            return "more than one Origin or Host header"
        why = self.origin_refusal(origins[0] if origins else None, hosts[0] if hosts else None)
        if why is not None:
            return why
        presented, _ = self.presented_token(path, headers.get_all("Cookie"), port)
        if not self.token_ok(presented):
            return "missing or wrong token: open the URL the viewer printed (it ends in ?token=...)"
        return None

    def guard(self, inner: Callable[..., Any] | None) -> Callable[[Any, Any], Awaitable[Any]]:
        """A ``websockets`` ``process_request`` hook: 403 for a refused request, else ``inner``'s
        answer (viser's page or None: go on with the upgrade); a page fetched with the token in
        its query string also sets the token cookie."""

        async def process_request(connection: Any, request: Any) -> Any:
            port = int(connection.local_address[1])
            why = self.refusal(request.path, request.headers, port)
            if why is not None:
                _LOG.info("viewer refused %s: %s", request.path.partition("?")[0], why)
                return connection.respond(http.HTTPStatus.FORBIDDEN, f"gcut3r viewer: {why}\n")
            response = inner(connection, request) if inner is not None else None
            if isinstance(response, Awaitable):
                response = await response
            if response is not None and self.presented_token(request.path, [], port)[1]:
                cookie = f"{self.cookie_name(port)}={self.token}; Path=/; HttpOnly; SameSite=Strict"
                response.headers["Set-Cookie"] = cookie
            return response

        return process_request


def start_guarded_server(viser: Any, host: str, port: int) -> Any:
    """A quiet ``viser.ViserServer`` on ``host:port`` whose every request passes a fresh
    :class:`ViewerAccess` (:func:`viewer_url` gives the URL to open).

    viser has no hook of its own: while the server starts, ``websockets.asyncio.server.serve``
    is wrapped so that viser's call gets the guard around its ``process_request``. A viser that
    starts its server another way is stopped and refused.
    """
    import rich
    import websockets.asyncio.server as ws_server

    access = ViewerAccess(host, secrets.token_urlsafe(32))
    original = ws_server.serve
    guarded: list[bool] = []

    def serve(handler: Any, *args: Any, **kwargs: Any) -> Any:
        if getattr(handler, "__module__", "") == "viser.infra._infra":
            kwargs["process_request"] = access.guard(kwargs.get("process_request"))
            guarded.append(True)
        return original(handler, *args, **kwargs)

    console = rich.get_console()
    with _HOOK_LOCK:
        ws_server.serve = serve
        # viser's banner names the page without the token (a URL that is refused): not shown
        quiet, console.quiet = console.quiet, True
        try:
            server = viser.ViserServer(host=host, port=port, verbose=False)
        finally:
            ws_server.serve = original
            console.quiet = quiet
    if not guarded:
        server.stop()
        raise ConfigError(
            f"viser {viser.__version__} starts its server in a way gcut3r's viewer cannot guard "
            "(origin and token checks); install the tested viser: pip install 'gcut3r[viewer]'"
        )
    _ACCESS[server] = access
    return server


def viewer_access(server: Any) -> ViewerAccess:
    """The access rule of a server from :func:`start_guarded_server`."""
    try:
        return _ACCESS[server]
    except (KeyError, TypeError):
        raise TypeError("not a viewer server started by gcut3r.viewer (start_server)") from None


def viewer_url(server: Any) -> str:
    """The URL to open for ``server``: its page with this run's token."""
    return viewer_access(server).url(int(server.get_port()))
