"""Switching the session between the simulated leg and a device over UDP: whether, and how.

``parse_address`` normalizes what a user typed; ``SourceSwitch`` rebuilds the session on the other
source through the dashboard's restart, keeping the running one when the new one cannot start.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from collections.abc import Callable

from exoffc_app.logic.session import Outcome, Session
from exoffc_core.errors import ExoffcError, InvalidParameter
from exoffc_core.runtime.process import LoopConfig
from exoffc_core.runtime.process import parse_address as core_parse_address

log = logging.getLogger(__name__)

SIMULATED, HARDWARE = "Simulated leg", "Hardware (UDP)"
SOURCES = (SIMULATED, HARDWARE)
ADDRESS_LABEL = "Device address [host:port]"


def parse_address(text: str) -> str:
    """``"host:port"`` normalized; raises ``InvalidParameter`` naming the field (host or port) otherwise."""
    try:
        host, port = core_parse_address(text)
    except InvalidParameter as exc:
        raise InvalidParameter(f"{ADDRESS_LABEL}: {exc}") from None
    return f"{host}:{port}"


class SourceSwitch:
    """Switching the session between the simulated leg and a device (rebuilds it through ``restart``).

    Args:
        session: Who holds control, and the loop status.
        config: The loop configuration in use now (None: unknown, switching is unavailable).
        restart: Rebuilds the session from a configuration; raises ``ExoffcError`` (``LinkError``) and
            keeps the running session when the new one cannot start.
    """

    def __init__(self, session: Session, config: Callable[[], LoopConfig | None],
                 restart: Callable[[LoopConfig], None]) -> None:  # fmt: skip
        self.session, self.config, self.restart = session, config, restart
        self._busy = threading.Lock()
        self.last: Outcome | None = None
        """The outcome of the last attempt (every browser's Hardware tab shows it)."""
        self.revision = 0

    def check(self, client_id: int) -> Outcome:
        """May ``client_id`` switch the source now?"""
        if not self.session.can_edit(client_id):
            return Outcome(False, "read-only: take control to switch the source")
        if self.session.armed_on_hardware:
            return Outcome(False, "armed on hardware: press Disarm first, then switch the source")
        if self.config() is None:
            return Outcome(False, "this dashboard cannot rebuild its session (no loop configuration)")
        return Outcome(True)

    def switch(self, client_id: int, source: str, address_text: str = "") -> Outcome:
        """Rebuild the session on ``source`` (``SIMULATED`` or ``HARDWARE`` at ``address_text``)."""
        if source not in SOURCES:
            return Outcome(False, f"Source: must be one of {SOURCES}, got {source!r}")
        try:
            address = parse_address(address_text) if source == HARDWARE else None
        except InvalidParameter as exc:
            return Outcome(False, str(exc))
        allowed = self.check(client_id)
        if not allowed.ok:
            return allowed
        if not self._busy.acquire(blocking=False):
            return Outcome(False, "a source switch is already in progress")
        try:
            config = self.config()
            assert config is not None  # checked above
            where = f"udp://{address}" if address else "the simulated leg"
            was = self.describe()
            try:
                self.restart(dataclasses.replace(config, hardware=address))
            except ExoffcError as exc:
                log.warning("switch to %s failed: %s", where, exc)
                outcome = Outcome(False, f"could not connect to {where}: {exc}. Still on {was}.")
            else:
                log.info("session switched to %s by client-%s", where, client_id)
                done = f"connected to {where} (disarmed: press Arm)" if address else "on the simulated leg"
                outcome = Outcome(True, done)
            self.last = outcome
            self.revision += 1
            return outcome
        finally:
            self._busy.release()

    @property
    def busy(self) -> bool:
        return self._busy.locked()

    def describe(self) -> str:
        config = self.config()
        address = getattr(config, "hardware", None)
        return f"hardware at udp://{address}" if address else "the simulated leg"
