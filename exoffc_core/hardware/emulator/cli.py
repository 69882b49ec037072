"""``exoffc emulate``: the device emulator as a process, with fault injection from stdin.

Options set the mode, rate, channel mapping and limits; faults can be given at start and changed
at run time, one command per stdin line (``drop_pct=20``, ``silent=true``, ``clear``, ``die``,
``status``, ``help``), each acknowledged with one line on stdout (``ok ...`` or ``error: ...``).
End of stdin does not stop the emulator: only SIGINT, SIGTERM or ``die`` do.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
from collections.abc import Sequence
from typing import IO, Any

from pydantic import ValidationError

from exoffc_core.hardware import protocol as hp
from exoffc_core.hardware.emulator.device import DEFAULT_PATIENT, EMULATOR_STATE_GAP, Emulator
from exoffc_core.hardware.emulator.faults import FaultInjection
from exoffc_core.realtime import DEVICE_PRIORITY, LOOP_PRIORITY, request_fifo
from exoffc_core.sim.patient import PatientModel

__all__ = ["fault_command", "main", "run_emulator", "serve"]

_BOOLS = {"true": True, "on": True, "1": True, "yes": True, "false": False, "off": False, "0": False, "no": False}
HELP = (
    "commands: KEY=VALUE [KEY=VALUE ...] with KEY one of "
    + ", ".join(FaultInjection.model_fields)
    + "; clear (all faults off); status (JSON); die (stop the emulator); help"
)


def fault_command(line: str, current: FaultInjection) -> tuple[FaultInjection | None, str]:
    """The faults after one stdin command, and its acknowledgement (None: no change, or an error)."""
    words = line.split()
    if not words:
        return None, ""
    if words == ["clear"]:
        return FaultInjection(seed=current.seed), "ok clear: all faults off"
    if words == ["die"]:
        return current.model_copy(update={"die": True}), "ok die: stopping"
    if words == ["help"]:
        return None, HELP
    changes: dict[str, object] = {}
    for word in words:
        key, eq, value = word.partition("=")
        if not eq or key not in FaultInjection.model_fields:
            return None, f"error: {word!r} is not KEY=VALUE with a known KEY; {HELP}"
        value = value.strip().lower()
        if key == "seed":
            changes[key] = None if value in ("none", "") else value
        elif isinstance(FaultInjection.model_fields[key].default, bool):
            if value not in _BOOLS:
                return None, f"error: {key} takes true or false, got {value!r}"
            changes[key] = _BOOLS[value]
        else:
            changes[key] = value
    try:
        new = FaultInjection.model_validate({**current.model_dump(), **changes})
    except ValidationError as exc:
        detail = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        return None, f"error: {detail}"
    return new, "ok " + " ".join(f"{k}={getattr(new, k)}" for k in changes)


def _serve_commands(emu: Emulator, lines: IO[str], out: IO[str]) -> None:
    for line in lines:  # returns at end of input; the emulator keeps running
        if line.strip() == "status":
            print(json.dumps(emu.status()), file=out, flush=True)
            continue
        new, ack = fault_command(line, emu.faults)
        if new is not None:
            emu.set_faults(new)
        if ack:
            print(ack, file=out, flush=True)


def run_emulator(port: int = 0, host: str = "127.0.0.1", *, ready=None, commands: IO[str] | None = None,
                 out: IO[str] | None = None, **kwargs) -> None:  # fmt: skip
    """Serve an ``Emulator(port, host, **kwargs)`` until it dies, SIGTERM or SIGINT: the body of a process.

    ``ready``, if given, is a ``multiprocessing`` connection or queue (or anything with ``put``)
    that receives the bound port. ``commands``, if given, is read line by line for fault commands.
    """
    serve(Emulator(port, host, **kwargs), ready=ready, commands=commands, out=out)


def serve(emu: Emulator, *, ready=None, commands: IO[str] | None = None, out: IO[str] | None = None) -> None:
    """Serve ``emu`` until it dies, SIGTERM or SIGINT (``run_emulator``'s body), then close it."""
    done = threading.Event()

    def _stop(signum, frame) -> None:
        done.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _stop)
        signal.signal(signal.SIGINT, _stop)
    if ready is not None:
        (ready.send if hasattr(ready, "send") else ready.put)(emu.port)
    if commands is not None:
        threading.Thread(target=_serve_commands, args=(emu, commands, out or sys.stdout), daemon=True).start()
    try:
        while not done.is_set() and emu.alive:
            done.wait(0.1)
    finally:
        emu.close()


def _floats(text: str, n: int, name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: {n} comma-separated numbers, got {text!r}") from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{name}: {n} comma-separated finite numbers, got {text!r}")
    return values


_LISTS = ("--signs", "--offsets-deg", "--range-deg", "--torque-limit")


def _join_lists(argv: list[str]) -> list[str]:
    """``--signs -1,1`` as ``--signs=-1,1``: argparse would take ``-1,1`` for an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in _LISTS and i + 1 < len(argv):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="exoffc emulate",
        description="Serve the simulated leg over the exoffc UDP protocol (v3). Fault commands on stdin: " + HELP,
    )
    p.add_argument("--port", type=int, default=0, help="UDP port (0: a free one, printed)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind")
    p.add_argument("--rate", type=float, default=1000.0, help="device rate [Hz]")
    p.add_argument("--lockstep", action="store_true", help="one state per command (default: free-running)")
    p.add_argument("--joint-order", default="hip,knee", help="joint of device channels 0,1 (e.g. knee,hip)")
    p.add_argument(
        "--signs", type=lambda s: _floats(s, 2, "--signs"), default=(1.0, 1.0), help="per channel, e.g. -1,1"
    )
    p.add_argument("--offsets-deg", type=lambda s: _floats(s, 2, "--offsets-deg"), default=(0.0, 0.0),
                   help="per channel [deg]: q_formulation = sign * q_device + offset")  # fmt: skip
    p.add_argument("--range-deg", type=lambda s: _floats(s, 4, "--range-deg"), default=None,
                   help="hip min,max,knee min,max [deg], FORMULATION (default 90,270,0,120)")  # fmt: skip
    p.add_argument("--torque-limit", type=lambda s: _floats(s, 2, "--torque-limit"), default=None,
                   help="hip,knee [N·m] (default 100,100)")  # fmt: skip
    for name in ("drop-pct", "delay-s", "duplicate-pct", "reorder-pct", "corrupt-pct", "wrong-session-pct"):
        p.add_argument(f"--{name}", type=float, default=0.0)
    for name in ("freeze", "silent", "nan", "nan-torque", "stop-button"):
        p.add_argument(f"--{name}", action="store_true")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--effort", type=float, default=None,
                   help="the simulated patient's voluntary effort, 0-1 (default 0.5)")  # fmt: skip
    p.add_argument("--passive-damping", type=float, default=None, help="joint damping [N·m·s/rad] (default 1)")
    p.add_argument("--command-timeout", type=float, default=hp.DEVICE_COMMAND_TIMEOUT,
                   help="device watchdog T_dev [s] "
                        "(default 0.02; a lockstep run on a busy machine may raise it)")  # fmt: skip
    p.add_argument("--state-gap", type=float, default=None,
                   help="the longest gap between state frames the emulator declares in its CONFIG [s] (0-0.5; "
                        f"default {EMULATOR_STATE_GAP:g} free-running, 0 --lockstep): the host zeroes the torque on "
                        "a late state and latches a lost link only after this")  # fmt: skip
    p.add_argument("--realtime-priority", type=int, default=None, metavar="1-99",
                   help="serve at SCHED_FIFO priority N, as a device's own processor would not be held up by "
                        "other work (Linux; root or CAP_SYS_NICE; refused, it says so and runs as is). "
                        f"Beside the host loop ({LOOP_PRIORITY}) use one below it, e.g. {DEVICE_PRIORITY}")  # fmt: skip
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """``exoffc emulate``: serve until SIGINT, SIGTERM or ``die`` on stdin. Returns the exit status."""
    parser = _parser()
    a = parser.parse_args(_join_lists(list(sys.argv[1:] if argv is None else argv)))
    kwargs: dict[str, Any] = {"rate_hz": a.rate, "lockstep": a.lockstep}
    try:
        faults = FaultInjection(
            drop_pct=a.drop_pct, delay_s=a.delay_s, duplicate_pct=a.duplicate_pct, reorder_pct=a.reorder_pct,
            corrupt_pct=a.corrupt_pct, wrong_session_pct=a.wrong_session_pct, freeze=a.freeze, silent=a.silent,
            nan=a.nan, nan_torque=a.nan_torque, stop_button=a.stop_button, seed=a.seed,
        )  # fmt: skip
        signs = tuple(int(s) for s in a.signs)
        if signs != a.signs:
            raise ValueError(f"--signs takes +1 or -1 per channel, got {a.signs}")
        kwargs.update(faults=faults, joint_order=tuple(x.strip() for x in a.joint_order.split(",")), signs=signs,
                      offsets=tuple(math.radians(x) for x in a.offsets_deg))  # fmt: skip
        if a.range_deg is not None:
            r = [math.radians(x) for x in a.range_deg]
            kwargs.update(q_min=(r[0], r[2]), q_max=(r[1], r[3]))
        if a.torque_limit is not None:
            kwargs["torque_limit"] = a.torque_limit
        if a.effort is not None or a.passive_damping is not None:
            base = DEFAULT_PATIENT
            kwargs["patient"] = base.model_copy(update={
                "effort": base.effort if a.effort is None else a.effort,
                "passive_damping": base.passive_damping if a.passive_damping is None else a.passive_damping,
            })  # fmt: skip
            PatientModel.model_validate(kwargs["patient"].model_dump())
        kwargs["command_timeout"] = a.command_timeout
        kwargs["state_gap"] = a.state_gap
        # A priority outside 1–99 raises ValueError here, refused like every other option.
        if a.realtime_priority is not None and (refused := request_fifo(a.realtime_priority, whole_process=True)):
            print(f"exoffc emulate: real-time priority refused ({refused}); serving at normal priority",
                  file=sys.stderr)  # fmt: skip
        emu = Emulator(a.port, a.host, **kwargs)
    except (ValueError, ValidationError, hp.ProtocolError, OSError) as exc:
        parser.error(str(exc))
    mode = "lockstep" if a.lockstep else "free-running"

    class _Announce:
        def put(self, port: int) -> None:
            print(f"exoffc emulator listening on udp://{a.host}:{port} ({mode}, {a.rate:g} Hz)", flush=True)

    serve(emu, ready=_Announce(), commands=sys.stdin)
    return 0
