"""``exoffc export RECORDING --format c3d|mot|csv``: a recorded session for the gait lab (``records.export``)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from exoffc_core.errors import ExoffcError
from exoffc_core.records.c3d_file import POINT_RATE_HZ
from exoffc_core.records.export import FORMATS, export_recording
from exoffc_core.records.mot_file import MODEL


def add_parser(sub) -> None:
    e = sub.add_parser("export", help="export a recorded session as C3D, OpenSim .mot or CSV")
    e.add_argument("recording", type=Path, help="a recording (its <name>.json or <name>.rows), or a folder holding one")
    e.add_argument("--format", choices=FORMATS, required=True,
                   help=f"c3d: points at {POINT_RATE_HZ:g} Hz, analogs and gait events; mot: {MODEL} joint angles; "
                        "csv: the recording's own table")  # fmt: skip
    e.add_argument("--side", choices=("right", "left"), default=None,
                   help="the leg the device drives (default: the recording's preset's, else right)")  # fmt: skip
    e.add_argument("--out", type=Path, default=None, help="file to write (default: beside the recording)")
    e.add_argument("--from", dest="start", type=float, default=None, help="export from this time [s of the recording]")
    e.add_argument("--to", dest="end", type=float, default=None, help="export up to this time [s of the recording]")


def run(args: argparse.Namespace) -> int:
    try:
        window = None
        if args.start is not None or args.end is not None:
            window = (args.start if args.start is not None else 0.0, args.end if args.end is not None else math.inf)
        out = export_recording(args.recording, args.format, args.out, args.side, window)
    except (ExoffcError, OSError) as exc:
        print(f"exoffc export: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0
