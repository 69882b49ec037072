"""``realtime.request_fifo``: SCHED_FIFO for one thread or a whole process, or the reason it was refused."""

from __future__ import annotations

import os
import threading

import pytest

from exoffc_core.realtime import request_fifo


def test_a_priority_outside_1_to_99_is_an_error() -> None:
    for bad in (0, 100, -5):
        with pytest.raises(ValueError, match="1–99"):
            request_fifo(bad)


def test_one_thread_gets_it_and_the_others_keep_theirs() -> None:
    """Asked from one thread, only that thread changes policy (the rest of the process keeps its own)."""
    seen: dict[str, object] = {}

    def worker() -> None:
        seen["refused"] = request_fifo(20)
        seen["policy"] = os.sched_getscheduler(0)
        seen["priority"] = os.sched_getparam(0).sched_priority
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert os.sched_getscheduler(0) == os.SCHED_OTHER, "the calling test's own thread is untouched"
    if seen["refused"]:
        assert seen["policy"] == os.SCHED_OTHER and isinstance(seen["refused"], str)
    else:
        assert (seen["policy"], seen["priority"]) == (os.SCHED_FIFO, 20)
