"""Command line: ``exoffc sweep`` (a population × a gain grid; see ``sweep``).

Example: ``exoffc sweep --patients 1000 --vary K_ft=10,20,40 --duration 30 --out study/``
(``--dask tcp://scheduler:8786`` runs the same study on a Dask cluster). Writes ``rows.csv``,
``summary.csv``, ``summary.txt`` and ``sweep.json`` into ``--out`` and prints the summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from pydantic import ValidationError

from exoffc_core.control.gains import FieldGains
from exoffc_core.errors import ExoffcError
from exoffc_core.studies.population import PopulationSpec
from exoffc_core.studies.report import check_new_directory, read_spec, summarize, summary_table, write_study
from exoffc_core.studies.runner import Progress, run_sweep
from exoffc_core.studies.sweep import VARIABLE_GAINS, VARIABLE_SCHEDULE, SweepSpec, check_timings, gain_grid


def add_parser(sub) -> None:
    """Add ``sweep`` to the ``exoffc`` subcommands."""
    s = sub.add_parser("sweep", help="simulate a virtual population under a grid of gain sets; rows and a summary")
    s.add_argument(
        "--spec",
        type=Path,
        default=None,
        help="a sweep.json of an earlier study: run it again (the other study options are then refused)",
    )
    s.add_argument("--patients", type=int, default=None, help="population size (default 1000)")
    s.add_argument("--seed", type=int, default=None, help="population seed (default 0)")
    s.add_argument(
        "--population",
        type=Path,
        default=None,
        help="a PopulationSpec JSON file (distributions, impairments, start poses); --patients/--seed override",
    )
    s.add_argument("--preset", default=None, help="base gains, safety limits and path of this preset")
    s.add_argument("--presets-dir", type=Path, default=None, help="preset directory (default: the shipped presets/)")
    s.add_argument("--gains", default=None,
                   help="base gains by name: default, natural, paper, paper-fig5 (instead of --preset)")  # fmt: skip
    s.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="GAIN=V1,V2,...",
        help=f"values of one gain ({', '.join(VARIABLE_GAINS)}; SI units, the cadence in steps/min: natural timing) "
        f"or of progressive assistance ({', '.join(VARIABLE_SCHEDULE)}: progression=0,1 off and on with the preset's "
        "or the default settings; a floor or step as a fraction of the field's level, the RMS target in m); repeat "
        "for a grid",
    )
    s.add_argument("--duration", type=float, default=30.0, help="loop time per run [s] (default 30)")
    s.add_argument(
        "--window", type=float, default=10.0, help="the last this-many seconds count as converged (default 10)"
    )
    s.add_argument(
        "--settle-threshold-mm",
        type=float,
        default=None,
        help="per-cycle RMS |d| that counts as settled [mm] (default: each gain set's D_t)",
    )
    s.add_argument("--chunk-size", type=int, default=None, help="patients per chunk of work (default 250)")
    s.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    s.add_argument("--dask", default=None, metavar="tcp://HOST:PORT", help="run the chunks on this Dask scheduler")
    s.add_argument("--out", type=Path, required=True, help="new directory for the study's files")
    s.add_argument("--quiet", action="store_true", help="no progress bar")


def _parse_vary(items: list[str]) -> dict[str, list[float]]:
    vary: dict[str, list[float]] = {}
    for item in items:
        name, sep, values = item.partition("=")
        name = name.strip()
        if not sep or not values.strip():
            raise ExoffcError(f"--vary {item!r}: expected GAIN=V1,V2,... (e.g. K_ft=10,20,40)")
        if name in vary:
            raise ExoffcError(f"--vary {name} given twice")
        try:
            vary[name] = [float(v) for v in values.split(",")]
        except ValueError:
            raise ExoffcError(f"--vary {item!r}: the values must be numbers separated by commas") from None
    return vary


def build_spec(args: argparse.Namespace) -> SweepSpec:
    """The study the options describe (or the one in ``--spec``)."""
    if args.spec is not None:
        given = [o for o in ("patients", "seed", "population", "preset", "gains", "settle_threshold_mm", "chunk_size")
                 if getattr(args, o) is not None] + (["vary"] if args.vary else [])  # fmt: skip
        if given:
            raise ExoffcError(
                f"--spec gives the whole study; drop {', '.join('--' + g.replace('_', '-') for g in given)}"
            )
        return read_spec(args.spec)
    if args.preset is not None and args.gains is not None:
        raise ExoffcError("--preset and --gains both give the base gains: use one")
    extra = {}
    schedule = None
    if args.preset is not None:
        from exoffc_core.presets.apply import preset_safety
        from exoffc_core.presets.store import PresetStore

        preset = PresetStore(args.presets_dir).load(args.preset)
        base, label = preset.gains, args.preset  # a preset is known by its name in the store
        extra = {"safety": preset_safety(preset), "path": preset.path}
        schedule = preset.progression
    else:
        base = FieldGains.named(args.gains) if args.gains else FieldGains()
        label = base.name
    population = (PopulationSpec.model_validate_json(args.population.read_text(encoding="utf-8"))
                  if args.population is not None else PopulationSpec())  # fmt: skip
    change = {k: getattr(args, k) for k in ("patients", "seed") if getattr(args, k) is not None}
    if change:
        population = PopulationSpec.model_validate({**population.model_dump(), **{
            "size" if k == "patients" else k: v for k, v in change.items()}})  # fmt: skip
    return SweepSpec(
        population=population, gain_sets=gain_grid(base, _parse_vary(args.vary), label, schedule),
        duration=args.duration, window=min(args.window, args.duration),
        settle_threshold=None if args.settle_threshold_mm is None else args.settle_threshold_mm / 1e3,
        chunk_size=args.chunk_size or 250, **extra,
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """``exoffc sweep``: returns the exit code (2 for bad options, 1 for a failed run)."""
    try:
        if args.workers is not None and args.workers < 1:
            raise ExoffcError(f"--workers must be ≥ 1, got {args.workers}")
        if args.workers is not None and args.dask:
            raise ExoffcError("--workers is for the local cores; with --dask the cluster's workers run the chunks")
        spec = build_spec(args)
        # On the whole step it builds the path of every leg length: about 20 s for 1000 patients (135 lengths).
        print("exoffc sweep: checking each gain set's timing against the population's paths", file=sys.stderr)
        check_timings(spec)  # a cadence some patient's path was not made for: a bad option, before anything runs
        check_new_directory(args.out)  # before the run, not only after it
    except (ExoffcError, ValidationError, KeyError, OSError, json.JSONDecodeError) as exc:
        print(f"exoffc sweep: error: {exc}", file=sys.stderr)
        return 2
    where = f"the Dask scheduler {args.dask}" if args.dask else f"{args.workers or 'all'} local worker(s)"
    print(f"{spec.population.size} patients × {len(spec.gain_sets)} gain sets × {spec.duration:g} s "
          f"= {spec.leg_steps:,} leg-steps in {len(spec.chunks())} chunks on {where}", file=sys.stderr)  # fmt: skip
    t0 = time.perf_counter()
    try:
        rows = run_sweep(spec, workers=args.workers, dask_address=args.dask,
                         progress=None if args.quiet else Progress(spec.leg_steps))  # fmt: skip
        summary = summarize(spec, rows)
        write_study(args.out, spec, rows, summary)
    except ExoffcError as exc:
        print(f"exoffc sweep: error: {exc}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    print(summary_table(summary))
    print(f"wrote {args.out}/rows.csv ({len(rows)} rows), summary.csv, summary.txt, sweep.json "
          f"in {wall:.1f} s ({spec.leg_steps / wall:,.0f} leg-steps/s)")  # fmt: skip
    return 0
