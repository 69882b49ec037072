"""``cli.startup.announce_start``: what serve and simulate print while the loop compiles."""

from __future__ import annotations

import io
import re
import time

import pytest

from exoffc_core.cli.startup import announce_start


class Lines(io.StringIO):
    def lines(self) -> list[str]:
        return self.getvalue().splitlines()


def test_a_slow_start_says_it_still_runs_then_how_long_it_took() -> None:
    out = Lines()
    with announce_start("exoffc test", out, tick_s=0.05):
        deadline = time.monotonic() + 30.0  # the body lasts until the ticker has spoken twice (no race on load)
        while sum("still compiling" in line for line in out.lines()) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
    lines = out.lines()
    assert lines[0].startswith("exoffc test: starting the control loop")
    assert all(re.fullmatch(r"exoffc test: still compiling the control loop \(\d+ s\)", x) for x in lines[1:-1])
    assert len(lines) >= 4
    assert re.fullmatch(r"exoffc test: control loop ready in \d+\.\d s", lines[-1])


def test_a_quick_start_prints_two_lines_and_a_failed_one_no_ready_line() -> None:
    out = Lines()
    with announce_start("exoffc test", out, tick_s=30.0):
        pass
    assert len(out.lines()) == 2 and "ready in" in out.lines()[1]
    failed = Lines()
    with pytest.raises(RuntimeError), announce_start("exoffc test", failed, tick_s=30.0):
        raise RuntimeError("the device did not answer")
    assert len(failed.lines()) == 1 and "ready" not in failed.getvalue()
