"""``exoffc serve``'s options that shape the dashboard, refused before anything starts when they are wrong."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from unittest import mock

import pytest

from exoffc_app.main import parser, serve
from exoffc_app.rates import FRAME_HZ


class _Built(Exception):
    """Raised by the stand-in Dashboard: serve got as far as building it."""


@pytest.mark.parametrize("bad", ["0", "-2", "nan", "inf", str(FRAME_HZ + 1)])
def test_a_scene_rate_that_is_not_positive_or_above_the_frame_rate_is_refused(bad: str, capsys) -> None:
    args = parser().parse_args(["serve", "--scene-hz", bad])
    with mock.patch("exoffc_core.runtime.process.ProcessClient") as started:
        assert serve(args) == 2
    err = capsys.readouterr().err
    assert "--scene-hz" in err and "at most 30" in err
    started.assert_not_called()  # refused before the loop process starts


def test_the_scene_rate_reaches_the_dashboard_and_defaults_to_the_frame_rate() -> None:
    assert parser().parse_args(["serve"]).scene_hz == FRAME_HZ
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}  # serve installs its own
    try:
        for given, expected in ((None, FRAME_HZ), ("5", 5.0)):
            argv = ["serve", "--port", "0"] + ([] if given is None else ["--scene-hz", given])
            with mock.patch("exoffc_core.runtime.process.ProcessClient"), \
                    mock.patch("exoffc_app.server.Dashboard", side_effect=_Built) as dashboard:  # fmt: skip
                with pytest.raises(_Built):
                    serve(parser().parse_args(argv))
            kwargs = dashboard.call_args.kwargs
            assert math.isclose(kwargs["scene_hz"], expected) and kwargs["frame_hz"] == FRAME_HZ
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_serve_s_whole_process_group_stops_it_cleanly(tmp_path, signum) -> None:
    """Ctrl-C in a terminal, or a process manager's SIGTERM, reaches every process of the group, the loop process
    too: serve stops with the torque at zero, exit status 0, and no traceback from either process (issue 17, item 8:
    the loop process printed a KeyboardInterrupt traceback, or "terminated by signal 15")."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "exoffc_app.main", "serve", "--port", str(port)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    try:
        deadline = time.monotonic() + 120.0
        lines = []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()  # type: ignore[union-attr]
            lines.append(line)
            if "exoffc dashboard: http://" in line or not line:
                break
        assert "exoffc dashboard: http://" in lines[-1], "".join(lines)
        os.killpg(proc.pid, signum)
        out, err = proc.communicate(timeout=30.0)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, err
    assert "stopped, torque zero" in out
    assert "Traceback" not in err and "KeyboardInterrupt" not in err and "terminated by signal" not in err, err
