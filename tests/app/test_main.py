"""``exoffc serve``'s options that shape the dashboard, refused before anything starts when they are wrong."""

from __future__ import annotations

import math
import signal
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
