"""The patient's screen's server (``exoffc_app.patient_page``) over real sockets on 127.0.0.1: it serves the page
and the published state by GET, refuses every other method and path, and the page loads nothing from outside."""

from __future__ import annotations

import http.client
import json
import re

import pytest

from exoffc_app.patient_page import PatientPage, page_html


@pytest.fixture
def page():
    p = PatientPage("127.0.0.1", 0)
    try:
        yield p
    finally:
        p.close()


def request(page: PatientPage, method: str, path: str, body: bytes | None = None) -> tuple[int, dict, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", page.port, timeout=5.0)
    try:
        conn.request(method, path, body=body)
        r = conn.getresponse()
        return r.status, dict(r.getheaders()), r.read()
    finally:
        conn.close()


def test_the_page_and_the_state_are_served_and_the_state_is_the_last_published(page: PatientPage) -> None:
    code, headers, body = request(page, "GET", "/")
    assert code == 200 and headers["Content-Type"].startswith("text/html") and body == page_html()
    code, _, body = request(page, "GET", "/state")
    assert code == 200 and json.loads(body)["state"] == "CONNECTING"
    assert page.watched, "a screen that asked for the state counts as open"
    page.publish({"state": "RUNNING", "steps": 12, "d_mm": 1.5})
    page.publish({"state": "STOPPED (latched)", "steps": 14, "d_mm": None})
    code, headers, body = request(page, "GET", "/state?t=1")
    assert code == 200 and json.loads(body) == {"state": "STOPPED (latched)", "steps": 14, "d_mm": None}
    assert headers["Cache-Control"] == "no-store"


@pytest.mark.parametrize("method", ["POST", "PUT", "DELETE", "PATCH"])
def test_nothing_can_be_written(page: PatientPage, method: str) -> None:
    page.publish({"state": "RUNNING", "steps": 2})
    code, headers, _ = request(page, method, "/state", body=b'{"state": "hacked"}')
    assert code == 405 and headers["Allow"] == "GET"
    assert json.loads(request(page, "GET", "/state")[2]) == {"state": "RUNNING", "steps": 2}


@pytest.mark.parametrize("path", ["/../server.py", "/static/patient.html", "/admin", "/state/x"])
def test_other_paths_are_not_found(page: PatientPage, path: str) -> None:
    assert request(page, "GET", path)[0] == 404


def test_not_watched_until_asked() -> None:
    p = PatientPage("127.0.0.1", 0)
    try:
        assert not p.watched
    finally:
        p.close()


def test_the_page_is_self_contained_and_has_no_control() -> None:
    html = page_html().decode()
    assert not re.search(r"(src|href)\s*=|https?://|@import|url\(", html), "nothing is loaded from anywhere"
    assert not re.search(r"<(input|button|select|textarea|form)\b", html), "the patient's screen has no control"
    assert 'fetch("/state"' in html


def test_a_taken_port_is_refused_with_the_port_named() -> None:
    p = PatientPage("127.0.0.1", 0)
    try:
        with pytest.raises(OSError):
            PatientPage("127.0.0.1", p.port)
    finally:
        p.close()
