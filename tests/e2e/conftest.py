"""When a browser test fails, what the dashboard's server was doing: a page that stops updating
could be the frame thread stuck, the server's loop stuck, or one connection's sender parked.

The failure report gains a section with whether the frame thread still draws (frames counted over
one second), the state of every viser message buffer (messages queued, what each connection has
been sent, whether its sender is waiting), and the stack of every thread of this process.
"""

from __future__ import annotations

import sys
import threading
import time
import traceback

import pytest


def _dashboards(item) -> list:
    from exoffc_app.server import Dashboard

    found = []
    for value in getattr(item, "funcargs", {}).values():
        candidates = value.values() if isinstance(value, dict) else (value,)
        found += [v for v in candidates if isinstance(v, Dashboard)]
    return found


def _buffer_line(name: str, buffer) -> str:
    event = buffer.message_event
    flag = "set" if event.is_set() else "clear"
    return (
        f"  {name}: {buffer.message_counter} pushed, {len(buffer.message_from_id)} held, "
        f"atomic {buffer.atomic_counter}, sent up to {dict(buffer.generator_cursors)}, "
        f"event {flag} with {len(event._waiters or ())} waiting, done {buffer.done}"
    )


def server_state(dashboard) -> str:
    before = dashboard.frames
    time.sleep(1.0)
    lines = [f"frame thread: {dashboard.frames - before} frames in 1 s (alive {dashboard._thread.is_alive()})"]
    ws = dashboard.server._websock_server
    lines.append(_buffer_line("broadcast", ws._broadcast_buffer))
    for client_id, state in dict(ws._client_state_from_id).items():
        lines.append(_buffer_line(f"client {client_id}", state.message_buffer))
    return "\n".join(lines)


def thread_stacks() -> str:
    names = {t.ident: t.name for t in threading.enumerate()}
    out = []
    for ident, frame in sys._current_frames().items():
        out.append(f"--- thread {names.get(ident, ident)}")
        out.append("".join(traceback.format_stack(frame)[-12:]))
    return "\n".join(out)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    if report.when == "call" and report.failed:
        try:
            for dashboard in _dashboards(item):
                report.sections.append(("dashboard server state", server_state(dashboard)))
            report.sections.append(("threads of the test process", thread_stacks()))
        except Exception as exc:  # the diagnosis must never hide the failure
            report.sections.append(("dashboard server state", f"could not be read: {exc!r}"))
    return report
