"""Real-time scheduling: ask the kernel for SCHED_FIFO for the calling thread (Linux).

A control loop (and, in tests, the device emulator that stands for a device's own processor) asks
for it so that other work on the machine does not delay its ticks. It needs the right to (root or
CAP_SYS_NICE); refused, the thread runs on at normal priority.
"""

from __future__ import annotations

import os

LOOP_PRIORITY = 50
"""SCHED_FIFO priority of the control loop's thread when it asks for one (``ProcessClient``, ``exoffc serve``)."""
DEVICE_PRIORITY = LOOP_PRIORITY - 10
"""For an emulated device sharing a machine with the loop (``exoffc emulate --realtime-priority``): below it."""


def check_fifo_priority(priority: int) -> None:
    """Raise ``ValueError`` unless ``priority`` is a SCHED_FIFO priority (1–99)."""
    if not 1 <= priority <= 99:
        raise ValueError(f"a SCHED_FIFO priority is 1–99, got {priority!r}")


def request_fifo(priority: int, whole_process: bool = False) -> str:
    """Ask for SCHED_FIFO at ``priority`` (1–99) for the calling thread, or for every thread of this process
    (threads started later inherit it from the one that starts them); "" if granted, else why not."""
    check_fifo_priority(priority)
    try:
        threads = [int(t) for t in os.listdir("/proc/self/task")] if whole_process else [0]
        for tid in threads:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        return str(exc) or type(exc).__name__
    return ""


__all__ = ["DEVICE_PRIORITY", "LOOP_PRIORITY", "check_fifo_priority", "request_fifo"]
