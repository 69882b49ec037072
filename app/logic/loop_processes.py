"""The loop processes a dashboard starts: the one it drives, a replacement for a new configuration."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from exoffc_core.runtime.process import LoopConfig, ProcessClient

log = logging.getLogger(__name__)


class LoopProcesses:
    """Starts a loop process per configuration and closes the one it replaces.

    ``start`` builds the new process while the old one runs on (a device that does not answer
    raises there, and nothing has changed); ``retire`` closes the old one once the session has
    moved to the new. The processes this object started are closed with it; the first client was
    the caller's, and is closed only when a replacement retires it.

    Args:
        start: Builds a running loop client for a configuration (``ProcessClient``; tests pass stand-ins).
    """

    def __init__(self, start: Callable[[LoopConfig], Any] = ProcessClient) -> None:
        self._start = start
        self._started: list[Any] = []

    def start(self, config: LoopConfig) -> Any:
        """A new running loop for ``config`` (raises ``ExoffcError`` / ``LinkError`` as its constructor does)."""
        client = self._start(config)
        self._started.append(client)
        return client

    def retire(self, old: Any) -> None:
        """Close a client the session no longer drives (whoever started it)."""
        if old in self._started:
            self._started.remove(old)
        try:
            old.close()
        except Exception:
            log.exception("closing the replaced loop process failed")

    def close(self) -> None:
        """Close every process this object started and has not retired."""
        for client in self._started:
            client.close()
        self._started.clear()
