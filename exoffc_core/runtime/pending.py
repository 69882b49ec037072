"""What the loop hands back for a submitted command: its verdict, once the next tick has applied or refused it."""

from __future__ import annotations

import threading

from exoffc_core.runtime import commands as C


class PendingCommand:
    """A submitted command; ``result()`` waits for the loop's verdict at the next tick boundary."""

    def __init__(self, command: C.Command) -> None:
        self.command = command
        self.prepared: object = None
        self._done = threading.Event()
        self._result: C.CommandResult | None = None

    def resolve(self, result: C.CommandResult) -> None:
        """The loop's verdict (called once, by the loop or by ``submit`` when it refuses at once)."""
        self._result = result
        self._done.set()

    @property
    def done(self) -> bool:
        """True once resolved (applied or refused)."""
        return self._done.is_set()

    def result(self, timeout: float | None = 5.0) -> C.CommandResult:
        if not self._done.wait(timeout):
            return C.CommandResult(False, "the loop did not take the command in time (is it running?)")
        assert self._result is not None
        return self._result
