"""The dashboard's loop processes (``exoffc_app.logic.loop_processes``): start one, retire the old, close the rest."""

from __future__ import annotations

import pytest

from exoffc_app.logic.loop_processes import LoopProcesses
from exoffc_core.hardware.link import LinkError
from exoffc_core.runtime.process import LoopConfig


class StandIn:
    def __init__(self, config: LoopConfig) -> None:
        self.config, self.closed = config, 0

    def close(self) -> None:
        self.closed += 1


def test_a_replacement_starts_before_the_old_one_is_retired_and_closing_closes_only_what_runs():
    loops = LoopProcesses(StandIn)
    callers = StandIn(LoopConfig())
    first = loops.start(LoopConfig(history_seconds=5.0))
    assert callers.closed == 0, "starting a replacement leaves the running loop alone"
    loops.retire(callers)
    second = loops.start(LoopConfig(history_seconds=6.0))
    loops.retire(first)
    loops.close()
    assert (callers.closed, first.closed, second.closed) == (1, 1, 1), "each closed exactly once"


def test_a_start_that_fails_changes_nothing():
    def refuse(config: LoopConfig):
        raise LinkError("no device at udp://127.0.0.1:9")

    loops = LoopProcesses(refuse)
    with pytest.raises(LinkError, match="no device"):
        loops.start(LoopConfig())
    loops.close()  # nothing started, nothing to close


def test_a_real_loop_process_is_started_and_closed():
    loops = LoopProcesses()
    client = loops.start(LoopConfig(history_seconds=1.0))
    try:
        assert client.query("status").source == "simulated"
    finally:
        loops.close()
    assert not client.process.is_alive(), "the loop process ended"
