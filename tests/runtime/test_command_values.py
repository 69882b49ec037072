"""Bad values in every numeric command (issue 17): refused with a reason naming the field, nothing changed, the
loop ticking on. A clumsy slider must not drop the leg, so a bad command is refused, never faulted.

Each is refused where it is built, and refused again by the loop, which judges every command it is given: a
command that came by pickle through the loop process's pipe, or was edited after it was built, skipped its
constructor's checks (``dataclasses.replace`` re-runs them at the tick boundary).
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from exoffc_core.control.gains import FieldGains
from exoffc_core.errors import InvalidParameter
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop

GOOD = {
    "SetTunnelWidth.half_width": (C.SetTunnelWidth(0.02), "half_width"),
    "SetAssistance.level": (C.SetAssistance(0.5), "level"),
    "SetCompensation.level": (C.SetCompensation(0.5), "level"),
    "ResetPose.q": (C.ResetPose((3.0, 0.4)), "q"),
    "Push.force": (C.Push(10.0, 0.0, 0.1), "force"),
    "Push.direction": (C.Push(10.0, 0.0, 0.1), "direction"),
    "Push.duration": (C.Push(10.0, 0.0, 0.1), "duration"),
    "SetSpeedFactor.factor": (C.SetSpeedFactor(2.0), "factor"),
    "ResetAdaptation.a_hat": (C.ResetAdaptation(a_hat=(0.0,) * 8), "a_hat"),
    "LoadSettings.assistance": (C.LoadSettings(FieldGains(), 0.5, 0.5), "assistance"),
    "LoadSettings.compensation": (C.LoadSettings(FieldGains(), 0.5, 0.5), "compensation"),
}
BAD = (math.nan, math.inf, -math.inf, 1e308, -1e308)


def bad_value(cmd: C.Command, field: str, x: float):
    """``x`` in the shape of the field: a scalar, or the first entry of a tuple."""
    current = getattr(cmd, field)
    return (x, *current[1:]) if isinstance(current, tuple) else x


@pytest.mark.parametrize(
    ("case", "x"),
    # A finite pose (1e308 rad) is judged against the safety range by the loop (the next test), not here.
    [(c, x) for c in sorted(GOOD) for x in BAD if not (c == "ResetPose.q" and math.isfinite(x))],
)
def test_a_bad_value_is_refused_where_the_command_is_built(case: str, x: float) -> None:
    cmd, field = GOOD[case]
    with pytest.raises(InvalidParameter, match=field):
        dataclasses.replace(cmd, **{field: bad_value(cmd, field, x)})


@pytest.mark.parametrize("x", BAD)
@pytest.mark.parametrize("case", sorted(GOOD))
def test_a_bad_value_that_reaches_the_loop_is_refused_and_changes_nothing(case: str, x: float) -> None:
    loop = build_loop(LoopConfig(), clock=FakeClock())
    try:
        loop.run_for(0.05)
        before, tick = loop.settings(), loop.tick_count
        good, field = GOOD[case]
        cmd = dataclasses.replace(good)
        object.__setattr__(cmd, field, bad_value(cmd, field, x))  # as an unpickled command would be: unchecked
        pending = loop.submit(cmd)
        loop.run_for(0.05)
        result = pending.result(0)
        assert not result.accepted and result.reason, case
        assert field in result.reason or "range" in result.reason, result.reason
        assert loop.settings() == before and loop.fault is None and loop.armed
        assert loop.tick_count == tick + 50 and not loop.dead
    finally:
        loop.close()
