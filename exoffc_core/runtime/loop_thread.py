"""The background thread that runs a loop's ticks on deadlines of a monotonic clock."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from exoffc_core.realtime import request_fifo
from exoffc_core.runtime.clock import Clock
from exoffc_core.runtime.timing import LoopTiming

log = logging.getLogger(__name__)


class LoopThread:
    """Calls ``step`` every ``interval()`` seconds of ``clock`` until ``stop``.

    A tick that ends later than one interval past its deadline counts an overrun and moves the
    deadline to now (no burst of catch-up ticks). An exception in ``step`` ends the thread through
    ``on_exception``; ``on_exit`` runs last, whatever ended it (the loop sends zero torque there).

    Args:
        step: One tick.
        interval: The wall time between ticks [s], asked each tick (the speed factor may change).
        clock: The scheduling clock.
        timing: Where overruns and the real-time flag are counted.
        on_exception: Called with the exception that ended the thread.
        on_exit: Called when the thread ends.
        realtime_priority: If given, ask for SCHED_FIFO at this priority (1–99; Linux, root or
            CAP_SYS_NICE); refused, the thread runs at normal priority.
    """

    def __init__(self, step: Callable[[], None], interval: Callable[[], float], clock: Clock, timing: LoopTiming,
                 on_exception: Callable[[BaseException], None], on_exit: Callable[[], None],
                 realtime_priority: int | None = None) -> None:  # fmt: skip
        self._step, self._interval, self._clock, self._timing = step, interval, clock, timing
        self._on_exception, self._on_exit = on_exception, on_exit
        self._priority = realtime_priority
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="exoffc-control-loop", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> bool:
        """Ask the thread to end and wait up to ``timeout`` [s]; True once it has ended."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)
        return not self._thread.is_alive()

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    @property
    def native_id(self) -> int | None:
        return self._thread.native_id

    def _run(self) -> None:
        if self._priority is not None:
            refused = request_fifo(self._priority)
            self._timing.realtime = not refused
            if refused:
                log.info("real-time priority refused (%s); the loop runs at normal priority", refused)
        clock = self._clock
        deadline = clock.now()
        try:
            while not self._stop.is_set():
                self._step()
                interval = self._interval()
                deadline += interval
                now = clock.now()
                if now > deadline + interval:
                    self._timing.overruns += 1
                    deadline = now
                clock.sleep_until(deadline)
        except Exception as exc:
            log.exception("control loop stopped by an exception; torque set to zero")
            self._on_exception(exc)
        finally:
            self._on_exit()
