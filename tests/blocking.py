"""A call that must not block (a read of a FIFO would): run it with a deadline, so a blocked read fails the test
instead of hanging the run."""

from __future__ import annotations

import threading

WAIT = 60.0
"""[s] far longer than any read of a small file; a blocked one never returns."""


def returns_within(call, seconds: float = WAIT):
    """``call()``'s result or exception, or AssertionError if it is still running after ``seconds``."""
    box: dict = {}

    def run() -> None:
        try:
            box["value"] = call()
        except BaseException as exc:  # handed to the test, whatever it is
            box["error"] = exc

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(seconds)
    assert not th.is_alive(), "the call blocked"
    if "error" in box:
        raise box["error"]
    return box["value"]
