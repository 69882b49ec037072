"""How a ``ControlLoop`` runs and ends: on a background thread with deadline scheduling, or synchronously
(``run_for``); zero torque on stop, on an exception inside a tick and at interpreter exit."""

from __future__ import annotations

import atexit
import logging
import threading
import weakref
from typing import Any, Self

import numpy as np

from exoffc_core.plant import Plant
from exoffc_core.runtime.clock import Clock
from exoffc_core.runtime.loop_thread import LoopThread
from exoffc_core.runtime.telemetry import TelemetryRing
from exoffc_core.runtime.tick_row import faulted_row
from exoffc_core.runtime.timing import LoopTiming

log = logging.getLogger("exoffc_core.runtime.loop")
_LIVE_LOOPS: weakref.WeakSet[LoopLifecycle] = weakref.WeakSet()


@atexit.register
def _stop_all_loops() -> None:
    for loop in list(_LIVE_LOOPS):
        loop.stop()


class LoopLifecycle:
    """The running and stopping of a loop (``ControlLoop`` is one); it ticks with ``step``."""

    plant: Plant
    clock: Clock
    timing: LoopTiming
    ring: TelemetryRing
    recorder: Any
    period: float
    rate_hz: float
    speed_factor: float
    realtime_priority: int | None
    fault: str | None
    dead: bool
    _closed: bool
    _thread: LoopThread | None

    def step(self) -> None:
        raise NotImplementedError

    def log_event(self, kind: str, sender: str, detail: dict | str) -> None:
        raise NotImplementedError

    def keep_alive_until_exit(self) -> None:
        """Stop this loop (zero torque) at interpreter exit, if it still runs then."""
        _LIVE_LOOPS.add(self)

    # -- lifecycle ----------------------------------------------------------------------------
    def start(self) -> None:
        """Run on a background thread (``loop_thread.LoopThread``) until ``stop``."""
        if self.dead or self._closed:
            raise RuntimeError("this loop ended (exception or close); build a new one")
        if self._thread is not None:
            raise RuntimeError("the loop is already running")
        self._thread = LoopThread(self.step, lambda: self.period / self.speed_factor, self.clock, self.timing,
                                  self._die, self._zero_torque, self.realtime_priority)  # fmt: skip
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread (if any) and command zero torque. Idempotent."""
        thread = self._thread
        if thread is not None and not thread.stop(timeout=5.0):
            log.error("the control loop thread did not stop within 5 s")
            return  # it still owns the plant; it sends zero torque itself when it ends
        self._thread = None
        self._zero_torque()
        if self.recorder is not None:
            self.log_event("loop_stopped", "loop", "")
            rec, self.recorder = self.recorder, None
            rec.stop()

    def close(self) -> None:
        """Stop, then close the plant (frees its resources: a socket, for hardware). Idempotent."""
        self.stop()
        if not self._closed:
            self._closed = True
            self.plant.close()
        _LIVE_LOOPS.discard(self)

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.alive

    def run_for(self, duration: float) -> None:
        """Run ticks synchronously, as fast as the clock allows, for ``duration`` [s] of loop time.

        An exception inside a tick latches a fault, sends zero torque and is raised again.
        """
        try:
            for _ in range(round(duration * self.rate_hz)):
                self.step()
        except Exception as exc:
            self._die(exc)
            raise

    def _die(self, exc: BaseException) -> None:
        """After an exception in a tick: latch the fault, zero torque, and say so in the telemetry and the log."""
        self.fault = f"exception in the control loop: {type(exc).__name__}: {exc}"
        self.dead = True
        self._zero_torque()
        try:
            last = self.ring.last_row()
            if last is not None:
                self.ring.write(faulted_row(last))
            self.log_event("fault", "loop", self.fault)
        except Exception:
            log.exception("could not publish the fault")
        if self.recorder is not None:
            rec, self.recorder = self.recorder, None
            threading.Thread(target=rec.stop, name="exoffc-recording-stop").start()

    def _zero_torque(self) -> None:
        try:
            self.plant.enable = False  # the device disables, too
            self.plant.apply(np.zeros(2))
        except Exception:
            log.exception("could not command zero torque")
