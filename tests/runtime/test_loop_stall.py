"""The loop's own stalls on a free-running device (issue 17, items 9 and 10).

A stalled host holds the device's last torque until the device's own watchdog: the loop logs each
stall as its own cause (LOOP_STALL, not latched), so a stall is never mistaken for a lost link, and
a watchdog that latches right after one says so. The first tick that runs the law (the tick of an
Arm) loads nothing from numba's cache: that took up to 175 ms and tripped the device's 20 ms watchdog.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from stand_ins import HardwareStandIn

from exoffc_core import GaitPath
from exoffc_core.control.controller import AdaptiveFFC
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.loop import ControlLoop

STALL = 0.05


def armed(plant: HardwareStandIn) -> ControlLoop:
    loop = ControlLoop(plant, AdaptiveFFC(GaitPath.normative()), clock=plant.clock)
    loop.submit(C.Arm())
    loop.run_for(0.6)  # through the arming ramp
    assert loop.armed and loop.fault is None, loop.fault
    return loop


def test_a_host_stall_is_logged_as_its_own_cause_and_latches_nothing():
    plant = HardwareStandIn()
    loop = armed(plant)
    plant.clock.sleep_until(plant.clock.now() + STALL)  # the host stalls; the device's states keep coming
    loop.run_for(0.01)
    st = loop.status()
    (event,) = [e for e in st.fault_log if e["cause"] == "LOOP_STALL"]
    assert event["value"] > STALL and event["limit"] == 0.01
    assert loop.armed and loop.fault is None and "WATCHDOG" not in st.safety.event_counts
    assert loop.timing.stalls.summary(plant.clock.now())["count"] == 1
    assert np.any(plant.sent[-1] != 0.0), "torque flows on after the stall"


def test_a_watchdog_right_after_a_stall_says_the_host_had_stalled():
    plant = HardwareStandIn()
    loop = armed(plant)
    plant.silent = True  # the device goes silent while the host is stalled
    plant.clock.sleep_until(plant.clock.now() + STALL)
    loop.step()
    assert not loop.armed and "WATCHDOG" in loop.fault
    assert "the host itself had stalled" in loop.fault and "this loop's own ticks: 1 gap over 10 ms" in loop.fault
    causes = [e["cause"] for e in loop.status().fault_log]
    assert causes[-2:] == ["LOOP_STALL", "WATCHDOG"]
    np.testing.assert_array_equal(plant.sent[-1], np.zeros(2))


def test_a_simulated_leg_logs_no_stall():
    from exoffc_core.runtime.clock import FakeClock
    from exoffc_core.runtime.process import LoopConfig, build_loop

    clock = FakeClock()
    loop = build_loop(LoopConfig(), clock=clock)
    loop.run_for(0.1)
    clock.sleep_until(clock.now() + STALL)
    loop.run_for(0.1)
    assert loop.timing.stalls is None and "LOOP_STALL" not in loop.status().safety.event_counts


def test_building_a_loop_loads_what_the_first_law_tick_calls():
    """In a fresh interpreter: after the loop is built, the phase seed's Jacobian and the cycle metrics' kernel are
    loaded, so the Arm's tick does not wait for numba's cache (they are not when the warm-up is left out)."""
    code = (
        "from exoffc_core.model import kinematics_kernel as K\n"
        "from exoffc_core.runtime import metrics_kernel as M\n"
        "from exoffc_core.runtime.process import LoopConfig, build_loop\n"
        "from exoffc_core.runtime.clock import FakeClock\n"
        "before = (len(K.jacobian_entries.signatures), len(M.accumulate.signatures))\n"
        "build_loop(LoopConfig(), clock=FakeClock())\n"
        "print(before, (len(K.jacobian_entries.signatures), len(M.accumulate.signatures)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    before, after = out.stdout.strip().split(") (")
    assert before == "(0, 0" and after == "1, 1)", out.stdout
