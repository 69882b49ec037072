"""The dashboard's at-a-glance figures and the patient's screen, driven frame by frame on a fake clock: with no
browser connected but a patient's screen open, the frame thread still publishes the session's state, and the
steps it shows are twice the cycles the loop completed."""

from __future__ import annotations

import http.client
import json

from exoffc_app.server import Dashboard
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop


def get_state(port: int) -> dict:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5.0)
    try:
        conn.request("GET", "/state")
        return json.loads(conn.getresponse().read())
    finally:
        conn.close()


def test_a_patients_screen_gets_the_state_with_no_browser_connected() -> None:
    loop = build_loop(LoopConfig(history_seconds=2.0), clock=FakeClock())
    loop.run_for(0.05)
    client = InThreadClient(loop, start=False)
    dashboard = Dashboard(client, port=0, frame_hz=30.0)
    dashboard._stop.set()  # its frame thread stopped: frames are driven here
    dashboard._thread.join(timeout=5.0)
    try:
        assert dashboard.patient_url == f"http://127.0.0.1:{dashboard.patient.port}/"  # type: ignore[union-attr]
        port = dashboard.patient.port  # type: ignore[union-attr]
        dashboard.frame()
        assert get_state(port)["state"] == "CONNECTING", "nothing is published before a screen asks"
        for _ in range(dashboard._every["text"]):
            dashboard.frame()  # the screen has asked now: the state is published, cycles fetched at the text rate
        first = get_state(port)
        assert first["state"] == "RUNNING" and first["steps"] == 0 and first["target_mm"] == 4.0
        loop.run_for(8.0)  # about three gait cycles of the default path
        for _ in range(dashboard._every["text"]):
            dashboard.frame()
        state = get_state(port)
        completed = client.query("status").cycles_completed  # type: ignore[attr-defined]
        assert completed >= 2 and state["steps"] == 2 * completed
        assert state["last_rms_mm"] is not None and state["verdict"] in ("on", "near", "off")
        assert dashboard.frames == 0, "no browser: nothing drawn"
        stop = loop.submit(C.Stop(sender="test"))
        loop.run_for(0.01)
        assert stop.result(1.0).accepted
        dashboard.frame()
        assert get_state(port)["state"] == "STOPPED (latched)", "a STOP shows on the next frame"
    finally:
        dashboard.close()
        client.close()
