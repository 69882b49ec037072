"""The patient's screen: a read-only page on a port of its own, for a display in front of the patient.

A small HTTP server (the standard library's, one thread per request) serves two things, both by GET:
``/`` the page (``static/patient.html``: self-contained, no script or font from outside) and ``/state`` the
session's state as JSON (``Glance.for_patient``), which the page asks for ten times a second. It has no
route that writes: every other method is refused (405) and every other path is 404, so the patient's screen
can never take control or change anything. The dashboard publishes the state at its frame rate; a STOP from
any clinician's browser therefore shows on the patient's screen within a frame and a poll (≈ 0.15 s).
"""

from __future__ import annotations

import http.server
import importlib.resources
import json
import logging
import threading
import time

log = logging.getLogger(__name__)

WATCHED_FOR_S = 2.0
"""A patient's screen counts as open while it asked for the state within this time [s]."""
NO_STATE = {"state": "CONNECTING", "running": False, "message": "Waiting for the session", "steps": 0}


def page_html() -> bytes:
    """The page as shipped in the package."""
    return importlib.resources.files("exoffc_app").joinpath("static/patient.html").read_bytes()


class PatientPage:
    """The patient's page server.

    Args:
        host: Address to bind (the dashboard's).
        port: Port (0: any free port; read ``port`` after).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self.host = host
        self._lock = threading.Lock()
        self._state = json.dumps(NO_STATE).encode()
        self._asked = -1e9
        page = page_html()
        owner = self

        class Handler(http.server.BaseHTTPRequestHandler):
            server_version = "exoffc-patient"

            def do_GET(self) -> None:
                route = self.path.split("?", 1)[0]
                if route == "/":
                    self._send(200, "text/html; charset=utf-8", page)
                elif route == "/state":
                    self._send(200, "application/json", owner._read())
                else:
                    self._send(404, "text/plain; charset=utf-8", b"not found")

            def _refuse(self) -> None:
                self._send(405, "text/plain; charset=utf-8", b"the patient's screen is read-only", allow=True)

            do_POST = do_PUT = do_DELETE = do_PATCH = _refuse

            def _send(self, code: int, kind: str, body: bytes, allow: bool = False) -> None:
                self.send_response(code)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                if allow:
                    self.send_header("Allow", "GET")
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, format: str, *args: object) -> None:
                log.debug("patient page: " + format, *args)

        self._server = http.server.ThreadingHTTPServer((host, port), Handler)
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, name="exoffc-patient-page", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return int(self._server.server_address[1])

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    @property
    def watched(self) -> bool:
        """A patient's screen asked for the state within ``WATCHED_FOR_S``."""
        return time.monotonic() - self._asked < WATCHED_FOR_S

    def publish(self, state: dict) -> None:
        """The state the next ``/state`` answers (``Glance.for_patient``)."""
        body = json.dumps(state, allow_nan=False).encode()
        with self._lock:
            self._state = body

    def _read(self) -> bytes:
        self._asked = time.monotonic()
        with self._lock:
            return self._state

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5.0)
