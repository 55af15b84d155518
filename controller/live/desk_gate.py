"""Who may open the live desk: the check made on every page load and websocket of its web server.

A desk moves motors, so the rules are strict and apply to every request the server answers:

- Host header: on a loopback bind it must name a loopback host (``127.0.0.1``, ``localhost``,
  ``[::1]``). That stops DNS rebinding: a web page at evil.example that re-points its name at
  127.0.0.1 still sends ``Host: evil.example``.
- Websocket handshakes with an ``Origin`` must come from the desk's own page (same host and port).
  Browsers let any page open a websocket to any address; only the Origin check stops a page the
  puppeteer happens to visit from driving the puppet through their browser.
- With a token (required when binding off loopback), a request must carry it as ``?token=`` or as
  the ``puppetrig_token`` cookie that the first tokened page load sets (the desk's websocket and
  assets then carry the cookie, whatever URL the page's script uses). Compared in constant time.

The desk's web server is viser's (HTTP and websocket on one port, served by the ``websockets``
library). viser has no hook for this, so `gated_serve` wraps the ``websockets`` ``serve`` call that
viser makes while it starts, composing the gate with viser's own request handler. It is installed
only for that call (under a lock) and `ViserServer` construction fails if viser stopped using it,
so a viser upgrade cannot silently serve an unguarded desk.
"""

from __future__ import annotations

import contextlib
import hmac
import http
import http.cookies
import io
import logging
import threading
from urllib.parse import parse_qs, urlsplit

log = logging.getLogger(__name__)

COOKIE = "puppetrig_token"
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")
_patch_lock = threading.Lock()


class Gate:
    """The desk's admission rule. ``check(request)`` -> None (let through) or the refusal's (status, reason)."""

    def __init__(self, host: str, token: str | None):
        self.host = host
        self.token = token or None
        self.loopback = host in LOOPBACK_NAMES
        self.refused = 0

    def _token_in(self, request) -> tuple[bool, bool]:
        """(the request carries the token, it came in the URL rather than the cookie)."""
        query = parse_qs(urlsplit(request.path).query)
        for value in query.get("token", []):
            if hmac.compare_digest(value.encode(), self.token.encode()):
                return True, True
        cookies = http.cookies.SimpleCookie()
        with contextlib.suppress(http.cookies.CookieError):
            cookies.load(request.headers.get("Cookie", ""))
        morsel = cookies.get(COOKIE)
        return (morsel is not None and hmac.compare_digest(morsel.value.encode(), self.token.encode())), False

    def check(self, request) -> tuple[int, str] | None:
        host = request.headers.get("Host", "")
        name = _host_name(host)
        if self.loopback and name not in LOOPBACK_NAMES:
            return self._refuse(http.HTTPStatus.FORBIDDEN, f"Host {host!r} is not this machine")
        origin = request.headers.get("Origin")
        if request.headers.get("Upgrade", "").lower() == "websocket" and origin is not None:
            if urlsplit(origin).netloc.lower() != host.lower():
                return self._refuse(http.HTTPStatus.FORBIDDEN, f"websocket from another site ({origin})")
        if self.token is not None and not self._token_in(request)[0]:
            return self._refuse(http.HTTPStatus.UNAUTHORIZED, "no token (open the URL printed at start)")
        return None

    def _refuse(self, status, reason: str):
        self.refused += 1
        if self.refused <= 5:
            log.warning("desk: refused a request: %s", reason)
        return int(status), reason

    def set_cookie(self, request) -> str | None:
        """The Set-Cookie value for a page load that brought the token in its URL, else None."""
        if self.token is None or not self._token_in(request)[1]:
            return None
        return f"{COOKIE}={self.token}; Path=/; HttpOnly; SameSite=Strict"


def _host_name(host: str) -> str:
    """'127.0.0.1:8080' -> '127.0.0.1'; '[::1]:8080' -> '::1'; lower case."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[1:host.find("]")] if "]" in host else host
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


def _compose(gate: Gate, viser_handler):
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    def process_request(connection, request):
        refusal = gate.check(request)
        if refusal is not None:
            status, reason = refusal
            body = f"puppetrig desk: {reason}\n".encode()
            return Response(status, http.HTTPStatus(status).phrase,
                            Headers({"Content-Type": "text/plain; charset=utf-8",
                                     "Content-Length": str(len(body))}), body)
        response = viser_handler(connection, request) if viser_handler is not None else None
        cookie = gate.set_cookie(request)
        if cookie is not None and response is not None:
            response.headers["Set-Cookie"] = cookie
        if response is not None:  # the page must not be cached with a token in its URL
            response.headers["Cache-Control"] = "no-store"
        return response

    return process_request


@contextlib.contextmanager
def gated_serve(gate: Gate):
    """While active, the ``websockets`` server viser starts answers through `gate`. Yields a dict
    whose ``"installed"`` is True once viser's serve call went through the gate."""
    import websockets.asyncio.server as ws_server

    seen = {"installed": False}
    with _patch_lock:
        original = ws_server.serve

        def serve(*args, process_request=None, **kwargs):
            seen["installed"] = True
            return original(*args, process_request=_compose(gate, process_request), **kwargs)

        ws_server.serve = serve
        try:
            yield seen
        finally:
            ws_server.serve = original


def start_viser(host: str, port: int, token: str | None):
    """A started `viser.ViserServer` on host:port behind a `Gate`; RuntimeError if the gate could not be installed."""
    import viser

    gate = Gate(host, token)
    # viser prints its own banner with a URL lacking the token; the desk prints the right one.
    with gated_serve(gate) as seen, contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host=host, port=port, verbose=False)
    if not seen["installed"]:
        server.stop()
        raise RuntimeError("viser did not start its server through websockets.asyncio.server.serve; "
                           "the desk's token and origin checks could not be installed, so it is not served")
    if server.get_port() != port and port != 0:
        log.warning("desk: port %d was taken; serving on %d", port, server.get_port())
    server.gate = gate
    return server
