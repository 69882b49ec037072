"""What a command prints while the control loop starts: on a machine's first start numba compiles the loop's
kernels (4–5 s here; under half a second from its cache afterwards), and a silent wait would look hung."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TextIO

TICK_S = 2.0
"""Seconds between the lines that say the start still runs (none when it is done sooner)."""


@contextmanager
def announce_start(prefix: str, stream: TextIO, tick_s: float = TICK_S) -> Iterator[None]:
    """Say the loop is starting, then every ``tick_s`` that it still is, then how long it took.

    ``prefix`` starts every line (``"exoffc serve"``); the lines go to ``stream``, flushed. A start that
    fails prints no "ready" line (the caller reports the error).
    """
    print(f"{prefix}: starting the control loop (a first start on this machine compiles it: a few seconds)",
          file=stream, flush=True)  # fmt: skip
    started = time.monotonic()
    done = threading.Event()

    def still_starting() -> None:
        while not done.wait(tick_s):
            print(f"{prefix}: still compiling the control loop ({time.monotonic() - started:.0f} s)", file=stream,
                  flush=True)  # fmt: skip

    ticker = threading.Thread(target=still_starting, name="exoffc-startup-progress", daemon=True)
    ticker.start()
    try:
        yield
    finally:
        done.set()
        ticker.join()
    print(f"{prefix}: control loop ready in {time.monotonic() - started:.1f} s", file=stream, flush=True)
