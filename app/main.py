"""``exoffc``: the command line with the dashboard (``exoffc serve``); the other commands are the core's.

``exoffc serve`` starts the control loop in its own process, on the simulated leg or (``--hardware
host:port``) on a device over UDP, the viser dashboard in this one, and prints the URL. Ctrl-C or
SIGTERM stops both, torque zero.
"""

from __future__ import annotations

import argparse
import dataclasses
import ipaddress
import logging
import math
import signal
import sys
import threading
from pathlib import Path
from typing import Literal

from pydantic import ValidationError

from exoffc_app.logic.session_record import DEFAULT_MARKS
from exoffc_app.rates import FRAME_HZ
from exoffc_core.cli import main as core_cli
from exoffc_core.cli.startup import announce_start
from exoffc_core.control.gains import check_sampled
from exoffc_core.errors import ExoffcError, InvalidParameter
from exoffc_core.runtime import commands as C

LOOPBACK_NAMES = ("localhost",)
NO_LOGIN_WARNING = (
    "WARNING: the exoffc dashboard has no login. Anyone who can reach {host}:{port} can watch the session, "
    "take control and change the assistance (and read the patient's screen on its port). Bind it to 127.0.0.1 "
    "unless the network is trusted."
)


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _add_serve(sub) -> None:
    s = sub.add_parser("serve", help="start the dashboard: the control loop (simulated leg or a device), a browser GUI")
    s.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    s.add_argument("--port", type=int, default=8080, help="port (default 8080; 0: any free port)")
    s.add_argument("--preset", default="default", help="patient preset to start with (default: 'default')")
    s.add_argument("--presets-dir", default=None, help="preset directory (default: the shipped presets/)")
    s.add_argument("--sessions-dir", default=None, metavar="DIR",
                   help="where every session is recorded, one folder per preset (default: sessions/ in the "
                        "current directory)")  # fmt: skip
    s.add_argument("--no-record", action="store_true", help="record no session (the dashboard says so)")
    s.add_argument("--marks", default=",".join(DEFAULT_MARKS), metavar="LABELS",
                   help=f"the one-click marks, comma-separated (default: {', '.join(DEFAULT_MARKS)})")  # fmt: skip
    s.add_argument("--hardware", default=None, metavar="HOST:PORT",
                   help="drive the device at udp://HOST:PORT (e.g. `exoffc emulate`) instead of the simulated leg; "
                        "it starts disarmed")  # fmt: skip
    s.add_argument("--studies-dir", default=None, metavar="DIR",
                   help="directory of population studies (`exoffc sweep --out DIR/NAME`) for the Studies tab "
                        "(default: the current directory)")  # fmt: skip
    s.add_argument("--scene-hz", type=float, default=FRAME_HZ, metavar="HZ",
                   help=f"how often the 3D scene moves [Hz] (default {FRAME_HZ:g}; 5-10 on a computer without a "
                        "graphics card, where the browser draws it in software)")  # fmt: skip
    s.add_argument("--patient-port", type=int, default=None, metavar="PORT",
                   help="port of the patient's screen, a read-only page for a display in front of the patient "
                        "(default: the dashboard's port + 1; 0: any free port)")  # fmt: skip
    s.add_argument("--no-patient-screen", action="store_true", help="do not serve the patient's screen")
    s.add_argument("--allow-remote", action="store_true",
                   help="allow binding an address other than loopback (the dashboard has no login)")  # fmt: skip


def parser() -> argparse.ArgumentParser:
    return core_cli.build_parser(extra=_add_serve)


def serve(args: argparse.Namespace) -> int:
    from exoffc_app.logic.source_switch import parse_address
    from exoffc_app.server import Dashboard
    from exoffc_core.runtime.process import ProcessClient

    if not is_loopback(args.host):
        if not args.allow_remote:
            print(f"exoffc serve: error: binding {args.host} exposes a dashboard with no login; "
                  "pass --allow-remote to do it anyway", file=sys.stderr)  # fmt: skip
            return 2
        print(NO_LOGIN_WARNING.format(host=args.host, port=args.port), file=sys.stderr, flush=True)
    try:
        hardware = None if args.hardware is None else parse_address(args.hardware)
    except InvalidParameter as exc:
        print(f"exoffc serve: error: --hardware: {exc}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.scene_hz) and 0.0 < args.scene_hz <= FRAME_HZ):
        print(f"exoffc serve: error: --scene-hz {args.scene_hz:g}: it must be > 0 and at most {FRAME_HZ:g}",
              file=sys.stderr)  # fmt: skip
        return 2
    if args.studies_dir is not None and not Path(args.studies_dir).is_dir():
        print(f"exoffc serve: error: --studies-dir {args.studies_dir}: not a directory", file=sys.stderr)
        return 2
    from exoffc_core.presets.apply import loop_config
    from exoffc_core.presets.store import PresetStore

    try:
        store = PresetStore(args.presets_dir)
        preset = store.load(args.preset)
        check_sampled(preset.gains, 1000.0)
        config, ws = loop_config(preset)
        if hardware is not None:
            config = dataclasses.replace(config, hardware=hardware)
    except (ExoffcError, ValidationError) as exc:
        print(f"exoffc serve: error: preset {args.preset!r}: {exc}", file=sys.stderr)
        return 2
    for problem in ws.problems:
        print(f"exoffc serve: the preset's learned estimate is not used: {problem}", file=sys.stderr)
    marks = tuple(m.strip() for m in str(args.marks).split(",") if m.strip())
    try:
        for m in marks:
            C.Note(label=m)
    except InvalidParameter as exc:
        print(f"exoffc serve: error: --marks: {exc}", file=sys.stderr)
        return 2
    sessions_dir = None if args.no_record else Path(args.sessions_dir or "sessions")
    if sessions_dir is not None:
        try:
            sessions_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            print(f"exoffc serve: error: --sessions-dir {sessions_dir}: {exc}", file=sys.stderr)
            return 2
        print(f"exoffc serve: sessions are recorded in {sessions_dir}", flush=True)
    done = threading.Event()

    def _on_signal(signum, frame):
        done.set()

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    # The loop process compiles its kernels (numba) before its first tick, or loads them from numba's cache.
    try:
        with announce_start("exoffc serve", sys.stdout):
            client = ProcessClient(config)
    except ExoffcError as exc:  # LinkError: the device did not answer
        print(f"exoffc serve: error: {'udp://' + hardware if hardware else 'the control loop'}: {exc}", file=sys.stderr)
        return 1
    dashboard = None
    try:
        patient_port: int | Literal["next"] | None = (
            None if args.no_patient_screen else "next" if args.patient_port is None else int(args.patient_port)
        )
        try:
            dashboard = Dashboard(client, host=args.host, port=args.port, speed_group=config.path_choice().speed_group,
                                  store=store, preset_name=args.preset, preset=preset, studies_dir=args.studies_dir,
                                  frame_hz=FRAME_HZ, scene_hz=args.scene_hz, patient_port=patient_port,
                                  sessions_dir=sessions_dir, marks=marks)  # fmt: skip
        except ExoffcError as exc:  # the patient's screen's port is taken
            print(f"exoffc serve: error: {exc}", file=sys.stderr)
            return 2
        print(f"exoffc dashboard: {dashboard.url}  (Ctrl-C to stop)", flush=True)
        if dashboard.patient_url is not None:
            print(f"exoffc patient screen: {dashboard.patient_url}  (read-only: for a display in front of the patient)",
                  flush=True)  # fmt: skip
        while not done.wait(0.5):
            # The dashboard's client: a rebuilt session (another source, leg or path) has a new one.
            if not dashboard.client.process.is_alive():  # type: ignore[attr-defined]  # serve builds ProcessClients, which have their process
                if done.is_set():  # a signal to the whole group reached the loop process first: the stop asked for
                    break
                print("exoffc serve: error: the control loop process ended", file=sys.stderr)
                return 1
    finally:
        if dashboard is not None:
            dashboard.close()
        client.close()
        print("exoffc serve: stopped, torque zero", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["emulate"]:  # its options are the emulator's own (exoffc emulate --help)
        from exoffc_core.hardware.emulator.cli import main as emulate

        return emulate(argv[1:])
    args = parser().parse_args(argv)
    if args.command == "serve":
        logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
        return serve(args)
    return core_cli.main(args=args)


if __name__ == "__main__":
    sys.exit(main())
