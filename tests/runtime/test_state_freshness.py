"""The supervisor's clock and the last valid state on it, for each kind of plant (``runtime.state_freshness``)."""

from __future__ import annotations

import math
import types

from exoffc_core.plant import PlantCapabilities
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.state_freshness import StateFreshness


def plant(ticks_are_time: bool, device: bool, last_valid_time: float | None = None):
    caps = PlantCapabilities(simulated_patient=not device, ticks_are_time=ticks_are_time, device=device)
    return types.SimpleNamespace(capabilities=caps, last_valid_time=last_valid_time)


def test_a_simulation_is_always_fresh_on_loop_time():
    clock = FakeClock(100.0)
    f = StateFreshness(plant(ticks_are_time=True, device=False), clock)
    assert f.safety_time(2.5) == 2.5  # loop time, not the clock's 100 s
    assert f.last_valid(2.5) == 2.5


def test_a_free_running_device_is_judged_on_the_monotonic_clock_by_the_link_stamp():
    clock = FakeClock(50.0)
    p = plant(ticks_are_time=False, device=True, last_valid_time=None)
    f = StateFreshness(p, clock)
    assert f.safety_time(0.3) == 50.0
    assert math.isnan(f.last_valid(50.0)), "no state yet"
    p.last_valid_time = 49.995
    assert f.last_valid(50.0) == 49.995


def test_a_lockstep_device_is_fresh_at_the_tick_its_reply_came_and_ages_in_ticks():
    """A host stall does not age a lockstep state (no tick, no age); ticks without a reply do."""
    clock = FakeClock()
    p = plant(ticks_are_time=True, device=True, last_valid_time=1.0)
    f = StateFreshness(p, clock)
    assert f.last_valid(0.001) == 0.0, "connected: the handshake's state counts from loop time 0"
    p.last_valid_time = 1.2  # a reply came during tick 5
    assert f.last_valid(0.005) == 0.005
    clock.t += 60.0  # a minute's stall of the host: the clock moves, loop time does not
    assert f.safety_time(0.006) == 0.006
    assert f.last_valid(0.006) == 0.005, "no reply since: the state is one tick old, not a minute"


def test_stale_once_the_last_valid_state_is_older_than_the_timeout_and_before_any():
    clock = FakeClock(10.0)
    p = plant(ticks_are_time=False, device=True, last_valid_time=None)
    f = StateFreshness(p, clock)
    assert f.stale(10.0, 0.01), "no state yet: stale"
    p.last_valid_time = 9.99
    assert not f.stale(10.0, 0.01), "exactly the timeout old: still fresh"
    assert f.stale(10.0 + 1e-6, 0.01)
    assert not StateFreshness(plant(ticks_are_time=True, device=False), clock).stale(5.0, 0.0), "a simulation"
