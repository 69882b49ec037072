"""The dashboard's session: who holds control, validated edits into the loop, STOP from anyone.

Data flows one way: the GUI reads telemetry and status, and writes settings only through here,
as validated commands. Every browser is a client id; one holds control (the first to connect,
or whoever takes it), the others watch. While armed on hardware control passes only when the
holder releases it or on disarm. Every transfer is logged. No viser here: tested directly.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from typing import Any, Protocol

import numpy as np

from exoffc_app.logic.settings import BY_KEY, explain
from exoffc_core.errors import ExoffcError, InvalidParameter
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.status import LoopStatus
from exoffc_core.runtime.telemetry import Telemetry

log = logging.getLogger(__name__)


class LoopClient(Protocol):
    """What the session needs of a loop client (``exoffc_core.runtime.process``)."""

    def submit(self, command: C.Command, timeout: float = 5.0) -> C.CommandResult: ...
    def latest(self) -> Telemetry | None: ...
    def history(self, seconds: float | None = None, stride: int = 1) -> np.ndarray: ...
    def rows_since(self, start: int) -> tuple[int, np.ndarray]: ...
    def query(self, name: str, *args, timeout: float = 5.0) -> object: ...


def _status(answer: object) -> LoopStatus:
    if not isinstance(answer, LoopStatus):
        raise TypeError(f"the loop answered the status query with a {type(answer).__name__}, not a LoopStatus")
    return answer


@dataclasses.dataclass(frozen=True)
class Outcome:
    """What happened to a request from the GUI."""

    ok: bool
    message: str = ""


@dataclasses.dataclass(frozen=True)
class Transfer:
    """A change of who holds control."""

    wall_time: float
    previous: int | None
    holder: int | None
    how: str


class Session:
    """Control holding, edits and actions for all connected browsers.

    Args:
        client: The loop client.
        rate_hz: The loop's rate (gain edits are checked against it).
    """

    def __init__(self, client: LoopClient, rate_hz: float = 1000.0) -> None:
        self.client = client
        self.rate_hz = rate_hz
        self._lock = threading.RLock()
        self.holder: int | None = None
        self.clients: list[int] = []
        self.transfers: list[Transfer] = []
        self.status: LoopStatus = _status(client.query("status"))
        base = self.status.gains.adaptation.P
        self.local: dict[str, Any] = {"base_P": base.tolist(), "P_scale": 1.0, "P_factors": (1.0,) * 8}
        """Values only the session knows (the adaptation gain as a scale and factors of the start P)."""
        self.revision = 0
        """Bumped when a displayed setting may have changed (panels resync)."""

    # -- who holds control ---------------------------------------------------------------------
    def connect(self, client_id: int) -> None:
        with self._lock:
            self.clients.append(client_id)
            if self.holder is None:
                self._transfer(client_id, "first to connect")

    def disconnect(self, client_id: int) -> None:
        with self._lock:
            if client_id in self.clients:
                self.clients.remove(client_id)
            if self.holder == client_id:
                self._transfer(None, "holder disconnected")

    def take_control(self, client_id: int) -> Outcome:
        with self._lock:
            if self.holder == client_id:
                return Outcome(True, "you already hold control")
            if self.holder is not None and self.armed_on_hardware:
                return Outcome(False, "armed on hardware: control passes only when the holder releases it or on disarm")
            self._transfer(client_id, "taken")
            return Outcome(True, "you hold control")

    def release(self, client_id: int) -> Outcome:
        with self._lock:
            if self.holder != client_id:
                return Outcome(False, "you do not hold control")
            self._transfer(None, "released")
            return Outcome(True, "control released")

    @property
    def armed_on_hardware(self) -> bool:
        # Either key saying hardware is enough: the stricter reading wins.
        return self.status.armed and self.status.on_hardware

    def _transfer(self, holder: int | None, how: str) -> None:
        t = Transfer(time.time(), self.holder, holder, how)
        self.transfers.append(t)
        log.info("control: %s → %s (%s)", t.previous, t.holder, how)
        self.holder = holder
        self.revision += 1

    def can_edit(self, client_id: int) -> bool:
        return self.holder == client_id

    # -- edits and actions ---------------------------------------------------------------------
    def display(self, key: str) -> Any:
        """The value to show for setting ``key`` (GUI units)."""
        return BY_KEY[key].read(self.status, self.local)

    def edit(self, client_id: int, key: str, value: Any) -> Outcome:
        """Validate an edit from ``client_id`` and send it to the loop; refused edits change nothing."""
        setting = BY_KEY.get(key)
        if setting is None:
            return Outcome(False, f"unknown setting {key!r}")
        with self._lock:
            if not self.can_edit(client_id):
                return Outcome(False, "read-only: take control to change settings")
            if setting.simulated_only and self.status.on_hardware:
                return Outcome(False, f"{setting.label} applies to the simulated leg only")
            try:
                command = setting.command(value, self.status, self.local, self.rate_hz)
            except Exception as exc:  # validation: pydantic, InvalidParameter, GainSetNotAllowed
                return Outcome(False, f"{setting.label}: {explain(exc)}")
            outcome = self._send(dataclasses.replace(command, sender=f"client-{client_id}"))
            if outcome.ok:
                if key == "P_scale":
                    self.local["P_scale"] = float(value)
                elif key.startswith("P_factor_"):
                    factors = list(self.local["P_factors"])
                    factors[int(key.rsplit("_", 1)[1]) - 1] = float(value)
                    self.local["P_factors"] = tuple(factors)
            return outcome

    def act(self, client_id: int, action: str, **kw: float) -> Outcome:
        """A button: start, pause, reset_pose, reset_adaptation, reset_fault, arm, push (holder only)."""
        with self._lock:
            if not self.can_edit(client_id):
                return Outcome(False, "read-only: take control first")
            try:
                command = self._action(action, kw)
            except (InvalidParameter, ExoffcError, ValueError, KeyError, TypeError) as exc:
                return Outcome(False, f"{action}: {exc}")
            return self._send(dataclasses.replace(command, sender=f"client-{client_id}"))

    def stop(self, client_id: int | None) -> Outcome:
        """STOP: anyone may press it, holder or not."""
        return self._send(C.Stop(sender=f"client-{client_id}" if client_id is not None else "server"))

    def _action(self, action: str, kw: dict) -> C.Command:
        if action == "start":
            return C.Resume()
        if action == "pause":
            return C.Pause()
        if action == "reset_pose":
            return C.ResetPose(tuple(kw.get("q", (math.radians(170.0), math.radians(25.0)))))
        if action == "reset_adaptation":
            return C.ResetAdaptation()
        if action == "reset_fault":
            return C.ResetFault()
        if action == "arm":
            return C.Arm()
        if action == "disarm":
            return C.Disarm()
        if action == "push":
            return C.Push(float(kw["force"]), math.radians(float(kw["direction_deg"])), float(kw.get("duration", 0.2)))
        raise InvalidParameter(f"unknown action {action!r}")

    def _send(self, command: C.Command) -> Outcome:
        result = self.client.submit(command)
        self.refresh()
        if not result.accepted:
            return Outcome(False, result.reason)
        return Outcome(True, "")

    def refresh(self) -> None:
        """Re-read the loop's status (after an edit, and periodically for changes made elsewhere)."""
        try:
            status = _status(self.client.query("status"))
        except ExoffcError as exc:
            log.warning("could not read the loop status: %s", exc)
            return
        with self._lock:
            if status != self.status:
                self.status = status
                self.revision += 1
