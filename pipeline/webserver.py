"""The local web server of the live view: loopback only, a random token, Server-Sent Events.

The standard library is enough: :class:`http.server.ThreadingHTTPServer` serves the page
(one self-contained HTML file, no external script, font or style: a clinic PC may be
offline) and one Server-Sent Events stream per browser. Each stream has its own
thread, which builds its messages from :class:`elltio.pipeline.webview.WebView`,
wakes on every snapshot and at least ``push_hz`` times a second (NO DATA is a matter
of time passing, not of a new snapshot), and blocks on a slow browser alone; a
browser that stops reading is dropped after ``HANDLER_TIMEOUT_S``.

Who may read it: the server binds 127.0.0.1 (never another interface), and every
request needs the URL's random token (``secrets.token_urlsafe``, compared in
constant time) so that other users of the same PC cannot read the patient's data;
the Host header must name the loopback address (a web page elsewhere cannot reach it
through DNS rebinding). The page is sent with a Content-Security-Policy that allows
nothing from elsewhere.
"""

from __future__ import annotations

import hmac
import json
import os
import secrets
import socket
import sys
import threading
import time
import webbrowser
from contextlib import contextmanager
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any, Callable, Iterator
from urllib.parse import parse_qs, urlsplit

from elltio.capture.config import load_config
from elltio.pipeline.cliutil import json_safe
from elltio.pipeline.webview import TeeView, WebView, make_view, session_title

HANDLER_TIMEOUT_S = 10.0
MAX_STREAMS = 8
STREAM_SNDBUF = 64 * 1024
PAGE_FILE = "webpage.html"


def _page_template() -> str:
    return resources.files("elltio.pipeline").joinpath(PAGE_FILE).read_text(encoding="utf-8")


def _sse(event: str, data: Any) -> bytes:
    body = json.dumps(json_safe(data), separators=(",", ":"), allow_nan=False)
    return f"event: {event}\ndata: {body}\n\n".encode("utf-8")


class _Handler(BaseHTTPRequestHandler):
    server: "_Server"
    timeout = HANDLER_TIMEOUT_S
    server_version = "elltio-view"
    sys_version = ""

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        """Silent: a log line would carry the token."""

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        """The page, its event stream, or the state as JSON; anything else is refused."""
        url = urlsplit(self.path)
        if not self._allowed(url.query):
            self._plain(HTTPStatus.FORBIDDEN, "forbidden: this view needs the URL it was opened with\n")
            return
        if url.path == "/":
            self._page()
        elif url.path == "/events":
            self._events()
        elif url.path == "/state":
            msg, _ = self.server.view.message()
            self._send(HTTPStatus.OK, "application/json", json.dumps(json_safe(msg)).encode())
        else:
            self._plain(HTTPStatus.NOT_FOUND, "not found\n")

    def _allowed(self, query: str) -> bool:
        host = (self.headers.get("Host") or "").lower()
        port = self.server.server_address[1]
        if host not in (f"127.0.0.1:{port}", f"localhost:{port}"):
            return False
        token = parse_qs(query).get("token", [""])[0]
        return hmac.compare_digest(token.encode(), self.server.token.encode())

    def _headers(self, status: HTTPStatus, ctype: str, length: int | None = None, csp: str | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Cache-Control", "no-store")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("X-Content-Type-Options", "nosniff")
        if csp:
            self.send_header("Content-Security-Policy", csp)
        if length is not None:
            self.send_header("Content-Length", str(length))
        self.end_headers()

    def _send(self, status: HTTPStatus, ctype: str, body: bytes, csp: str | None = None) -> None:
        self._headers(status, ctype, len(body), csp)
        self.wfile.write(body)

    def _plain(self, status: HTTPStatus, text: str) -> None:
        self._send(status, "text/plain; charset=utf-8", text.encode())

    def _page(self) -> None:
        nonce = secrets.token_urlsafe(16)
        body = self.server.page.replace("{{NONCE}}", nonce).encode("utf-8")
        csp = (f"default-src 'none'; script-src 'nonce-{nonce}'; style-src 'nonce-{nonce}'; "
               "connect-src 'self'; img-src 'self' data:; base-uri 'none'; form-action 'none'")
        self._send(HTTPStatus.OK, "text/html; charset=utf-8", body, csp)

    def _events(self) -> None:
        if not self.server.streams.acquire(blocking=False):
            self._plain(HTTPStatus.SERVICE_UNAVAILABLE, "too many open views\n")
            return
        try:
            # a fixed, small send buffer (no autotuning to megabytes): a browser that stops
            # reading holds little memory and blocks only its own stream, early
            self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, STREAM_SNDBUF)
            self._headers(HTTPStatus.OK, "text/event-stream")
            self._stream()
        except OSError:  # the browser went away or stopped reading (timeout): only this stream ends
            pass
        finally:
            self.server.streams.release()

    def _stream(self) -> None:
        view, stop = self.server.view, self.server.stopping
        cursor: int | None = None
        stage_seen = -1
        version = view.version
        period = 1.0 / self.server.push_hz
        key = threading.get_ident()
        self.server.written[key] = 0
        while not stop.is_set():
            first = cursor is None
            msg, cursor = view.message(cursor)
            out = (b"retry: 1000\n\n" + _sse("config", view.config) if first else b"") + _sse("state", msg)
            if view.stage_version != stage_seen:
                stage_seen = view.stage_version
                out += _sse("stage", view.stages())
            self.wfile.write(out)
            self.wfile.flush()
            self.server.written[key] = self.server.written.get(key, 0) + 1
            version = view.wait(version, period)


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = False

    def __init__(self, view: WebView, token: str, push_hz: float) -> None:
        self.view, self.token, self.push_hz = view, token, push_hz
        self.page = _page_template()
        self.stopping = threading.Event()
        self.streams = threading.BoundedSemaphore(MAX_STREAMS)
        self.written: dict[int, int] = {}  # event-stream thread -> messages written to its browser
        super().__init__(("127.0.0.1", 0), _Handler)


class ViewServer:
    """Serve a :class:`WebView` on 127.0.0.1, on a free port, behind a random token.

    Parameters
    ----------
    view
        What the page shows.
    push_hz
        Least rate of the event stream's messages (each snapshot also sends one at once).
    """

    def __init__(self, view: WebView, push_hz: float = 20.0) -> None:
        self.view = view
        self.token = secrets.token_urlsafe(24)
        self._server = _Server(view, self.token, push_hz)
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.1},
                                        name="elltio-view-server", daemon=True)

    @property
    def url(self) -> str:
        """The page's address, token included."""
        return f"http://127.0.0.1:{self._server.server_address[1]}/?token={self.token}"

    def messages_written(self) -> list[int]:
        """Messages written so far to each event stream opened (a stalled browser's count stops)."""
        return list(self._server.written.values())

    def start(self) -> "ViewServer":
        """Start serving in a background thread."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and end every open event stream."""
        self._server.stopping.set()
        self._server.shutdown()
        self._server.server_close()

    def __enter__(self) -> "ViewServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def can_open_browser() -> bool:
    """Whether there is a default browser worth opening: a desktop session, or ``BROWSER`` set."""
    if os.environ.get("BROWSER"):
        return True
    if sys.platform.startswith("linux") or "bsd" in sys.platform:
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def open_browser(url: str) -> bool:
    """Open ``url`` in the default browser when there is one (in the background); whether it tried."""
    if not can_open_browser():
        return False
    threading.Thread(target=webbrowser.open, args=(url,), kwargs={"new": 2}, daemon=True).start()
    return True


@contextmanager
def live_page(view: WebView | None, say: Callable[[str], None] = print, linger_s: float = 0.5) -> Iterator[WebView | None]:
    """Serve ``view`` while the block runs (print its URL, open the browser); nothing when None.

    On the way out the server lingers ``linger_s`` so that the page gets the last state.
    """
    if view is None:
        yield None
        return
    server = ViewServer(view).start()
    say(f"live view: {server.url}")
    open_browser(server.url)
    try:
        yield view
        time.sleep(linger_s)
    finally:
        server.stop()


@contextmanager
def capture_page(enabled: bool, config_file: Any, patient_id: str | None, exercise: str | None,
                 say: Callable[[str], None] = print) -> Iterator[TeeView | None]:
    """The live view a capture command passes to the capture: the terminal line and, when
    ``enabled``, the web page (served while the block runs); None when not enabled."""
    if not enabled:
        yield None
        return
    web = make_view(load_config(config_file), title=session_title(patient_id, exercise))
    with live_page(web, say):
        yield TeeView(web)
