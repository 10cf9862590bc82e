"""The viewer's HTTP side: static files, a small JSON API and a Server-Sent Events stream.

Standard library only: ``ThreadingHTTPServer`` (a daemon thread per connection). Frames go
out through a ``Hub``: each SSE client has a one-slot box holding the newest frame (and the
newest map, if it changed), so a slow client skips frames instead of queueing them.
"""

from __future__ import annotations

import json
import math
import socket
import socketserver
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

STATIC_DIR = Path(__file__).resolve().parent / "static"
MAX_BODY = 64 * 1024
CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".mjs": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".json": "application/json",
    ".map": "application/json",
    ".svg": "image/svg+xml",
    ".png": "image/png",
    ".ico": "image/x-icon",
    ".txt": "text/plain; charset=utf-8",
}
_QUIET = (BrokenPipeError, ConnectionResetError, ConnectionAbortedError, TimeoutError,
          socket.timeout)


def sse_event(event: str, data: str) -> bytes:
    """One SSE event; ``data`` is one line of JSON (json.dumps never writes a newline)."""
    return f"event: {event}\ndata: {data}\n\n".encode()


class ClientBox:
    """One SSE client's mailbox: the newest frame and the newest map, nothing older."""

    def __init__(self):
        self.cond = threading.Condition()
        self.frame: bytes | None = None
        self.map: bytes | None = None
        self.closed = False

    def put(self, frame: bytes | None = None, map_event: bytes | None = None) -> None:
        with self.cond:
            if frame is not None:
                self.frame = frame
            if map_event is not None:
                self.map = map_event
            self.cond.notify()

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify()

    def take(self, timeout: float) -> tuple[bytes | None, bytes | None] | None:
        """(map event, frame event) to send next, either None if none; None once closed."""
        with self.cond:
            if self.frame is None and self.map is None and not self.closed:
                self.cond.wait(timeout)
            if self.closed:
                return None
            out = (self.map, self.frame)
            self.frame = self.map = None
            return out


class Hub:
    """The newest frame and map, and every connected SSE client's box."""

    def __init__(self):
        self.lock = threading.Lock()
        self.boxes: set[ClientBox] = set()
        self.frame_json: str | None = None
        self.frame_event: bytes | None = None
        self.map_json: str | None = None
        self.map_event: bytes | None = None
        self.closed = False

    def publish_frame(self, frame_json: str) -> None:
        event = sse_event("frame", frame_json)
        with self.lock:
            self.frame_json, self.frame_event = frame_json, event
            boxes = list(self.boxes)
        for box in boxes:
            box.put(frame=event)

    def publish_map(self, map_json: str) -> None:
        event = sse_event("map", map_json)
        with self.lock:
            self.map_json, self.map_event = map_json, event
            boxes = list(self.boxes)
        for box in boxes:
            box.put(map_event=event)

    def connect(self) -> tuple[ClientBox | None, bytes | None, bytes | None]:
        """A new client's box, with the map and frame to send it first."""
        box = ClientBox()
        with self.lock:
            if self.closed:
                return None, None, None
            self.boxes.add(box)
            return box, self.map_event, self.frame_event

    def disconnect(self, box: ClientBox) -> None:
        with self.lock:
            self.boxes.discard(box)

    @property
    def clients(self) -> int:
        with self.lock:
            return len(self.boxes)

    def close(self) -> None:
        with self.lock:
            self.closed = True
            boxes = list(self.boxes)
            self.boxes.clear()
        for box in boxes:
            box.close()


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def _number(body: dict, name: str, default: float | None = None) -> float:
    value = body.get(name, default)
    if value is None and default is not None:
        value = default
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: expected a number, got {json.dumps(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number")
    return value


def parse_spawn(body: dict) -> tuple[float, float, float, str | None]:
    x, y = _number(body, "x"), _number(body, "y")
    theta = _number(body, "theta", 0.0)
    robot_id = body.get("id")
    if robot_id is not None and not isinstance(robot_id, str):
        raise ValueError(f"id: expected a string, got {json.dumps(robot_id)}")
    return x, y, theta, (robot_id or None)


def parse_delete(body: dict) -> str:
    robot_id = body.get("id")
    if not isinstance(robot_id, str) or not robot_id:
        raise ValueError("id: expected a robot id (a non-empty string)")
    return robot_id


class ViewerHTTPServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address, hub: Hub, scene, actions, static_dir: Path = STATIC_DIR):
        host = address[0]
        if ":" in host:
            self.address_family = socket.AF_INET6
        self.hub, self.scene, self.actions = hub, scene, actions
        self.static_dir = Path(static_dir).resolve()
        self.stopping = threading.Event()
        super().__init__(address, Handler)

    def server_bind(self):
        # HTTPServer's own server_bind asks for the host's FQDN (a DNS lookup that can hang
        # in a container without DNS); the name is never used here
        socketserver.TCPServer.server_bind(self)
        self.server_name, self.server_port = str(self.server_address[0]), self.server_address[1]


class Handler(BaseHTTPRequestHandler):
    server: ViewerHTTPServer
    protocol_version = "HTTP/1.1"
    timeout = 30  # s: a client that stops reading (or an idle keep-alive) is let go
    server_version = "wallsim-view"

    def log_message(self, format, *args):  # no access log on the terminal
        pass

    # ------------------------------------------------------------------ responses
    def _send(self, status: int, body: bytes, content_type: str, head_only: bool = False,
              extra: dict | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-cache")
        for name, value in (extra or {}).items():
            self.send_header(name, value)
        self.end_headers()
        if not head_only:
            self.wfile.write(body)

    def _json(self, status: int, value, head_only: bool = False) -> None:
        text = value if isinstance(value, str) else json.dumps(value, allow_nan=False)
        self._send(status, text.encode(), "application/json", head_only)

    def _text(self, status: int, text: str, head_only: bool = False) -> None:
        self._send(status, text.encode(), "text/plain; charset=utf-8", head_only)

    def handle_one_request(self):
        try:
            super().handle_one_request()
        except _QUIET:
            self.close_connection = True

    # ------------------------------------------------------------------ GET
    def do_GET(self):
        self._get(head_only=False)

    def do_HEAD(self):
        self._get(head_only=True)

    def _get(self, head_only: bool) -> None:
        path = urlsplit(self.path).path
        if path == "/events" and not head_only:
            self._events()
        elif path == "/healthz":
            self._text(200, "ok", head_only)
        elif path == "/api/scene":
            frame = self.server.hub.frame_json or self.server.scene.frame_json()
            self._json(200, frame, head_only)
        elif path == "/api/map":
            _, world_map = self.server.scene.map_snapshot()
            if world_map is None:
                self._json(404, {"ok": False, "error": "the map is not known yet"}, head_only)
            else:
                self._json(200, world_map, head_only)
        elif path.startswith("/api/"):
            self._json(404, {"ok": False, "error": f"no such endpoint: {path}"}, head_only)
        else:
            self._static(path, head_only)

    def _static(self, path: str, head_only: bool) -> None:
        root = self.server.static_dir
        relative = unquote(path).lstrip("/") or "index.html"
        parts = relative.split("/")
        if any(p in ("", ".", "..") or "\\" in p or "\x00" in p for p in parts):
            self._text(404, "not found", head_only)
            return
        file = (root / relative).resolve()
        if not file.is_relative_to(root) or not file.is_file():
            self._text(404, "not found", head_only)
            return
        try:
            body = file.read_bytes()
        except OSError:
            self._text(404, "not found", head_only)
            return
        content_type = CONTENT_TYPES.get(file.suffix.lower(), "application/octet-stream")
        self._send(200, body, content_type, head_only)

    def _events(self) -> None:
        hub = self.server.hub
        box, map_event, frame_event = hub.connect()
        if box is None:
            self._text(503, "shutting down")
            return
        self.close_connection = True
        try:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-cache")
            self.send_header("Connection", "close")
            self.send_header("X-Accel-Buffering", "no")
            self.end_headers()
            first = [b"retry: 1000\n\n"] + [e for e in (map_event, frame_event) if e]
            self.wfile.write(b"".join(first))
            self.wfile.flush()
            last_frame = frame_event
            while not self.server.stopping.is_set():
                taken = box.take(timeout=1.0)
                if taken is None:
                    break
                map_update, frame = taken
                if frame is last_frame:  # already sent on connecting
                    frame = None
                out = [e for e in (map_update, frame) if e is not None]
                if not out:
                    continue
                if frame is not None:
                    last_frame = frame
                self.wfile.write(b"".join(out))
                self.wfile.flush()
        except _QUIET:
            pass  # the client went away
        finally:
            hub.disconnect(box)

    # ------------------------------------------------------------------ POST
    def do_POST(self):
        path = urlsplit(self.path).path
        if path not in ("/api/spawn", "/api/delete"):
            self._drain()
            self._json(404, {"ok": False, "error": f"no such endpoint: {path}"})
            return
        try:
            body = self._body()
            if path == "/api/spawn":
                x, y, theta, robot_id = parse_spawn(body)
                ok, answer = self.server.actions.spawn(x, y, theta, robot_id)
            else:
                ok, answer = self.server.actions.delete(parse_delete(body))
        except ValueError as exc:
            self._json(400, {"ok": False, "error": str(exc)})
            return
        if ok:
            self._json(200, {"ok": True, **answer})
        else:
            self._json(400, {"ok": False, "error": answer})

    def _drain(self) -> None:
        length = self._length()
        if 0 < length <= MAX_BODY:
            self.rfile.read(length)
        elif length:
            self.close_connection = True

    def _length(self) -> int:
        try:
            return max(0, int(self.headers.get("Content-Length") or 0))
        except ValueError:
            return 0

    def _body(self) -> dict:
        length = self._length()
        if length > MAX_BODY:
            self.close_connection = True
            raise ValueError(f"request body too large (at most {MAX_BODY} bytes)")
        raw = self.rfile.read(length) if length else b""
        try:
            body = json.loads(raw or b"{}", parse_constant=_reject_constant)
        except (ValueError, UnicodeDecodeError) as exc:
            raise ValueError(f"the body is not valid JSON: {exc}") from None
        if not isinstance(body, dict):
            raise ValueError("the body must be a JSON object")
        return body
