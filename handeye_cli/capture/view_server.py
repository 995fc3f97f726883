"""The live view's HTTP server: the page, its state, frames, the MJPEG stream and the page's actions.

Routes and who may act: :mod:`handeye_cli.capture.view`.
"""

from __future__ import annotations

import json
import socket
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import SplitResult, parse_qs, unquote, urlsplit

import numpy as np
from numpy.typing import NDArray

from handeye_cli.capture.view_state import (
    ACTION_KEYS,
    BOUNDARY,
    CLIENT_TIMEOUT_S,
    FRAME_WAIT_S,
    LOCAL_CLIENTS,
    MAX_STREAMS,
    ViewState,
    is_ip_address,
)
from handeye_cli.core.errors import option

Image = NDArray[np.uint8]
#: Largest POST /action body read, bytes (the page sends ``{"action": "take"}``).
MAX_ACTION_BYTES = 4096


def parse_action(body: bytes) -> str | None:
    """The action a POST body asks for, or None unless it is exactly ``{"action": NAME}``, NAME a known action.

    Any other body is None: not UTF-8, not JSON, JSON nested past the parser's recursion
    limit, JSON that is not an object, an object with other keys, an action that is not
    a string (``["take"]``) or not one of :data:`ACTION_KEYS`.
    """
    try:
        data = json.loads(body.decode("utf-8"))
    except (ValueError, RecursionError):  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        return None
    if not isinstance(data, dict) or list(data) != ["action"]:
        return None
    action = data["action"]
    return action if isinstance(action, str) and action in ACTION_KEYS else None


def _split_url(text: str) -> SplitResult | None:
    """``urlsplit(text)``, or None where it refuses the text (``//[``: "Invalid IPv6 URL")."""
    try:
        return urlsplit(text)
    except ValueError:
        return None


class ViewServer(ThreadingHTTPServer):
    daemon_threads = True  # a connection's thread never holds up the exit
    block_on_close = False

    def __init__(self, address: tuple[str, int], family: int, allow_remote: bool) -> None:
        self.address_family = family
        self.allow_remote = allow_remote
        self.state: ViewState | None = None
        self.page = resources.files("handeye_cli.capture").joinpath("view.html").read_bytes()
        super().__init__(address, Handler)

    def server_bind(self) -> None:
        """Bind without HTTPServer's ``getfqdn`` (a reverse name lookup that can hang without a network)."""
        import socketserver

        socketserver.TCPServer.server_bind(self)
        host, port = self.server_address[:2]
        self.server_name, self.server_port = str(host), int(port)

    def handle_error(self, request: Any, client_address: Any) -> None:
        """A client's failure ends its connection quietly (no traceback on the capture's terminal)."""
        import sys

        err = sys.exc_info()[1]
        if isinstance(err, (ConnectionError, TimeoutError)):
            return
        if self.state is not None:
            self.state.put_log(f"live view: request from {client_address[0]} failed ({type(err).__name__}: {err})")


class Handler(BaseHTTPRequestHandler):
    server: ViewServer
    protocol_version = "HTTP/1.1"  # keep-alive for the page's polling
    timeout = CLIENT_TIMEOUT_S  # a stalled client drops out of its own thread
    server_version = "handeye-capture-view"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - BaseHTTPRequestHandler's name
        pass  # the terminal shows the capture's status lines only

    def _client_may_act(self) -> bool:
        return self.server.allow_remote or self.client_address[0] in LOCAL_CLIENTS

    def _host_is_ours(self) -> bool:
        """The Host header names this server: an IP address, ``localhost``, the bound name or this machine's.

        A page of another site whose name was re-pointed at this machine (DNS rebinding)
        sends its own name, and so cannot act.
        """
        host = (self.headers.get("Host") or "").strip().lower()
        name = host[1:host.index("]")] if host.startswith("[") and "]" in host else host.rsplit(":", 1)[0]
        return is_ip_address(name) or name in ("localhost", str(self.server.server_address[0]).lower(),
                                        socket.gethostname().lower())

    def _actions_reason(self) -> str:
        state = self.server.state
        if state is not None and state.static["mode"] != "interactive":
            return "this capture takes its samples itself (automatic): take and undo are off"
        if self._client_may_act():
            return ""
        return ("take/undo only from this machine (127.0.0.1); this page is read-only from "
                f"{self.client_address[0]}: start the capture with {option('view_allow_remote')} to allow it")

    def _send(self, status: HTTPStatus, body: bytes, content_type: str, headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        for key, value in (headers or {}).items():
            self.send_header(key, value)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: HTTPStatus, data: Any) -> None:
        self._send(status, json.dumps(data).encode("utf-8"), "application/json; charset=utf-8")

    def _error(self, status: HTTPStatus, message: str) -> None:
        self._json(status, {"error": message})

    def do_GET(self) -> None:  # noqa: N802 - BaseHTTPRequestHandler's name
        state = self.server.state
        url = _split_url(self.path)
        if url is None:
            self._error(HTTPStatus.BAD_REQUEST, "not a URL path")
        elif url.path in ("/", "/index.html"):
            self._send(HTTPStatus.OK, self.server.page, "text/html; charset=utf-8",
                       {"Content-Security-Policy": "default-src 'self'; img-src 'self' blob:; "
                                                   "style-src 'unsafe-inline'; script-src 'unsafe-inline'"})
        elif state is None:
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, "the capture is starting")
        elif url.path == "/state.json":
            self._json(HTTPStatus.OK, state.snapshot(self._client_may_act(), self._actions_reason()))
        elif url.path == "/frame.jpg":
            self._frame(state, parse_qs(url.query).get("after", ["-1"])[0])
        elif url.path == "/stream.mjpg":
            self._stream(state)
        elif url.path.startswith("/thumb/"):
            thumb = state.thumbs.get(unquote(url.path[len("/thumb/"):]))
            if thumb is None:
                self._error(HTTPStatus.NOT_FOUND, "no such sample")
            else:
                self._send(HTTPStatus.OK, thumb, "image/jpeg")
        else:
            self._error(HTTPStatus.NOT_FOUND, f"no page {url.path}")

    def _frame(self, state: ViewState, after_text: str) -> None:
        try:
            after = int(after_text)
        except ValueError:
            self._error(HTTPStatus.BAD_REQUEST, "after must be a frame number")
            return
        if not state.open_stream():
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"more than {MAX_STREAMS} viewers")
            return
        try:
            frame = state.wait_frame(after, FRAME_WAIT_S)
        finally:
            state.close_stream()
        if frame is None:
            self._send(HTTPStatus.NO_CONTENT, b"", "image/jpeg")
            return
        corners = "" if frame.corners is None else str(frame.corners)
        self._send(HTTPStatus.OK, frame.jpeg, "image/jpeg", {"X-Frame-Number": str(frame.number), "X-Corners": corners,
                                                             "X-Frame-Time": f"{frame.host_time:.3f}"})

    def _stream(self, state: ViewState) -> None:
        """MJPEG (multipart/x-mixed-replace) until the client leaves or the capture ends."""
        if not state.open_stream():
            self._error(HTTPStatus.SERVICE_UNAVAILABLE, f"more than {MAX_STREAMS} viewers")
            return
        self.close_connection = True
        try:
            self.send_response(HTTPStatus.OK)
            self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
            self.send_header("Cache-Control", "no-store")
            self.send_header("Connection", "close")
            self.end_headers()
            last = -1
            while not state.closed:
                state.note_viewer()
                frame = state.wait_frame(last, FRAME_WAIT_S)
                if frame is None:
                    continue
                last = frame.number
                self.wfile.write(f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(frame.jpeg)}\r\n"
                                 f"X-Frame-Number: {frame.number}\r\n\r\n".encode("ascii") + frame.jpeg + b"\r\n")
                self.wfile.flush()
        except (ConnectionError, TimeoutError):
            pass  # the viewer left or stalled: only this thread ends
        finally:
            state.close_stream()

    def do_POST(self) -> None:  # noqa: N802 - BaseHTTPRequestHandler's name
        state = self.server.state
        url = _split_url(self.path)
        if url is None or url.path != "/action":
            self._error(HTTPStatus.NOT_FOUND, f"no action at {self.path}")
            return
        length_text = self.headers.get("Content-Length") or "0"
        # ASCII digits only, and few: str.isdigit() takes "²", which int() refuses, and
        # int() refuses more than 4300 digits
        plain = length_text.isascii() and length_text.isdigit() and len(length_text) <= len(str(MAX_ACTION_BYTES))
        length = int(length_text) if plain else -1
        if not 0 <= length <= MAX_ACTION_BYTES:
            self.close_connection = True
            self._error(HTTPStatus.BAD_REQUEST, "an action is a small JSON body with a Content-Length")
            return
        body = self.rfile.read(length)
        if not self._client_may_act():
            self._error(HTTPStatus.FORBIDDEN, self._actions_reason())
            return
        # Cross-site pages cannot post here: they cannot send JSON without a preflight this
        # server does not answer, their Origin names another host, and a rebound name of
        # theirs is no Host this server answers to.
        origin = self.headers.get("Origin")
        origin_url = None if origin is None else _split_url(origin)
        if not self._host_is_ours() or origin is not None and (
                origin_url is None or origin_url.netloc != self.headers.get("Host")):
            self._error(HTTPStatus.FORBIDDEN, f"actions from pages of another site ({origin or 'no origin'}, "
                                              f"host {self.headers.get('Host')}) are refused")
            return
        if (self.headers.get("Content-Type") or "").split(";")[0].strip() != "application/json":
            self._error(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, 'post JSON: {"action": "take"} or {"action": "undo"}')
            return
        action = parse_action(body)
        if action is None:
            self._error(HTTPStatus.BAD_REQUEST, 'expected {"action": "take"} or {"action": "undo"}')
            return
        if state is None or state.static["mode"] != "interactive":
            self._error(HTTPStatus.CONFLICT, "this capture takes its samples itself (automatic): take and undo are off")
            return
        if not state.queue_action(action):
            self._error(HTTPStatus.TOO_MANY_REQUESTS if not state.closed else HTTPStatus.SERVICE_UNAVAILABLE,
                        "the capture has ended" if state.closed else "too many actions waiting for the capture loop")
            return
        self._json(HTTPStatus.ACCEPTED, {"accepted": action})

    def do_OPTIONS(self) -> None:  # noqa: N802 - BaseHTTPRequestHandler's name
        self._error(HTTPStatus.METHOD_NOT_ALLOWED, "no cross-origin requests")
