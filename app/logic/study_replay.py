"""Replaying one patient of a population study in the dashboard. No viser here.

A study directory (``exoffc sweep --out DIR``) holds ``sweep.json`` (the ``SweepSpec``) and
``rows.csv`` (one row per patient and gain set). Replaying patient i under gain set g rebuilds
the dashboard's simulated session as the study ran that leg: patient i's ``PatientModel`` and
start pose from ``population.sample_patient`` (its own random stream, so the same patient in any
study size or chunk), g's gains, the study's safety limits, path and rate, adaptive from the
default â, armed, full assistance and compensation, from t = 0. The batched loop that made the
rows is tested equal to this single-leg loop (``tests/batch/test_batch_loop.py``), so the live session
walks as the study's run did, and the row's figures are shown beside it for comparison.

Names come from the listing of the studies directory only: a name typed by a user is matched
against that listing, never joined into a path, and an entry whose real path leaves the
directory (a symlink) is not a study.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from exoffc_app.logic.session import Outcome, Session
from exoffc_core.errors import ExoffcError
from exoffc_core.runtime.process import LoopConfig
from exoffc_core.studies.population import VirtualPatient, sample_patient
from exoffc_core.studies.report import read_rows, read_spec
from exoffc_core.studies.sweep import GainSet, SweepSpec

log = logging.getLogger(__name__)

SPEC_FILE, ROWS_FILE = "sweep.json", "rows.csv"


@dataclasses.dataclass(frozen=True)
class Study:
    """A study as read from its directory: the spec and its rows by (gain set label, patient index)."""

    name: str
    spec: SweepSpec
    rows: dict[tuple[str, int], dict[str, str]]

    @property
    def size(self) -> int:
        return self.spec.population.size

    @property
    def gain_labels(self) -> tuple[str, ...]:
        return tuple(g.label for g in self.spec.gain_sets)

    def gain_set(self, label: str) -> GainSet | None:
        return next((g for g in self.spec.gain_sets if g.label == label), None)

    def row(self, label: str, index: int) -> dict[str, str] | None:
        return self.rows.get((label, index))


class StudyLoad(NamedTuple):
    outcome: Outcome
    study: Study | None = None


class StudyReplay:
    """The studies of one directory, and replaying one of their patients in the session.

    Args:
        session: The control session (who holds control, the loop status).
        studies_dir: The directory whose subdirectories are studies.
        restart: Rebuilds the session from a ``LoopConfig`` (``Dashboard.restart``); raises
            ``ExoffcError`` and keeps the running session when the new one cannot start.
        config: The configuration the session runs now (its history length, real-time priority
            and speed factor are kept); None: ``LoopConfig`` defaults.
    """

    def __init__(self, session: Session, studies_dir: str | Path, restart: Callable[[LoopConfig], None],
                 config: Callable[[], LoopConfig | None] | None = None) -> None:  # fmt: skip
        self.session, self.restart, self.config = session, restart, config
        self.root = Path(studies_dir)
        self._cache: dict[str, tuple[tuple, Study]] = {}
        self._cache_lock = threading.Lock()
        self._busy = threading.Lock()
        self.last: Outcome | None = None
        """The outcome of the last replay (every browser's Studies tab shows it)."""
        self.revision = 0

    @property
    def busy(self) -> bool:
        """A replay is starting (a new loop process)."""
        return self._busy.locked()

    # -- the directory -------------------------------------------------------------------------
    def _entries(self) -> dict[str, Path]:
        """Subdirectories holding a sweep.json, by name; none whose real path leaves the directory."""
        try:
            root = self.root.resolve(strict=True)
            listing = list(os.scandir(root))
        except OSError as exc:
            log.warning("cannot list the studies directory %s: %s", self.root, exc)
            return {}
        out = {}
        for entry in listing:
            if entry.name.startswith("."):
                continue
            try:
                real = Path(entry.path).resolve(strict=True)
                spec = (real / SPEC_FILE).resolve(strict=True)
            except OSError:
                continue
            if real.is_dir() and real.is_relative_to(root) and real != root and spec.is_relative_to(root):
                out[entry.name] = real
        return out

    def studies(self) -> list[str]:
        """The names of the subdirectories holding a valid sweep.json, sorted."""
        return sorted(name for name, where in self._entries().items() if _valid_spec(where / SPEC_FILE))

    def load(self, name: str) -> StudyLoad:
        """Study ``name`` (one of the directory's entries), or why not (a malformed or missing file)."""
        entries = self._entries()
        where = entries.get(name) if isinstance(name, str) else None
        if where is None:
            listed = self.studies()
            return StudyLoad(Outcome(False, f"{name!r} is not a study in {self.root}: pick one of "
                                            f"{listed or 'none (run exoffc sweep --out DIR/NAME)'}"))  # fmt: skip
        spec_path, rows_path = where / SPEC_FILE, where / ROWS_FILE
        try:
            rows_real = rows_path.resolve(strict=True)
            if not rows_real.is_relative_to(self.root.resolve()):
                raise OSError(f"{ROWS_FILE} points outside {self.root}")
            stamp = tuple((s.st_mtime_ns, s.st_size) for s in (spec_path.stat(), rows_real.stat()))
        except OSError as exc:
            return StudyLoad(Outcome(False, f"study {name!r}: {ROWS_FILE} is missing or unreadable ({exc})"))
        with self._cache_lock:
            cached = self._cache.get(name)
        if cached is not None and cached[0] == stamp:
            return StudyLoad(Outcome(True), cached[1])
        try:
            spec = read_spec(spec_path)
        except ValueError as exc:
            return StudyLoad(Outcome(False, f"study {name!r}: {SPEC_FILE} is not a valid study: {_first_line(exc)}"))
        try:
            rows = _index_rows(read_rows(rows_real), spec)
        except (OSError, UnicodeDecodeError, ValueError, KeyError) as exc:
            return StudyLoad(Outcome(False, f"study {name!r}: {ROWS_FILE} is malformed: {_first_line(exc)}"))
        study = Study(name, spec, rows)
        with self._cache_lock:
            self._cache[name] = (stamp, study)
        return StudyLoad(Outcome(True), study)

    # -- replay --------------------------------------------------------------------------------
    def check(self, client_id: int) -> Outcome:
        """May ``client_id`` replay a patient now? (the holder, on the simulated leg)"""
        if not self.session.can_edit(client_id):
            return Outcome(False, "read-only: take control to replay a patient")
        self.session.refresh()  # decide on the loop's state now, not the last 5 Hz read
        status = self.session.status
        if self.session.armed_on_hardware:
            return Outcome(False, "armed on hardware: a replay runs the simulated leg; press Disarm, then switch "
                                  "the source to the simulated leg (Hardware tab)")  # fmt: skip
        if status.on_hardware:
            return Outcome(False, "the session drives hardware: a replay runs the simulated leg; switch the source "
                                  "to the simulated leg first (Hardware tab)")  # fmt: skip
        return Outcome(True)

    def replay(self, client_id: int, name: str, gain_label: str, patient_index: object) -> Outcome:
        """Rebuild the session as study ``name`` ran patient ``patient_index`` under ``gain_label``."""
        allowed = self.check(client_id)
        if not allowed.ok:
            return allowed
        found = self.resolve(name, gain_label, patient_index)
        if not found.ok:
            return found.outcome
        study, gain_set, patient, row = found.study, found.gain_set, found.patient, found.row
        if abs(study.spec.rate_hz - self.session.rate_hz) > 1e-9:
            return Outcome(False, f"study {name!r} ran at {study.spec.rate_hz:g} Hz; this dashboard runs at "
                                  f"{self.session.rate_hz:g} Hz")  # fmt: skip
        if not self._busy.acquire(blocking=False):
            return Outcome(False, "a replay is already starting")
        try:
            allowed = self.check(client_id)  # again: reading the study took time, the session may have changed
            if not allowed.ok:
                return allowed
            config = self.config_for(study, gain_set, patient)
            try:
                self.restart(config)
            except ExoffcError as exc:
                outcome = Outcome(False, f"the session could not be rebuilt: {exc}; the previous session runs on")
            except Exception as exc:  # viser would only print it; the browser must hear
                log.exception("replay of %s patient %d failed", name, patient.index)
                outcome = Outcome(False, f"the session could not be rebuilt: {type(exc).__name__}: {exc}")
            else:
                # The adaptation gain is shown as a scale and factors of the session's start P: now this gain set's.
                self.session.local.update({"base_P": gain_set.gains.adaptation.P.tolist(), "P_scale": 1.0,
                                           "P_factors": (1.0,) * 8})  # fmt: skip
                self.session.refresh()
                self.session.revision += 1
                log.info("replaying study %s patient %d under %r for client-%s", name, patient.index, gain_set.label,
                         client_id)  # fmt: skip
                outcome = Outcome(True, f"replaying patient {patient.index} of {name!r} under {gain_set.label!r} on "
                                        "the simulated leg from t = 0: compare the Metrics tab with the study's "
                                        f"figures.\n\n{figures_text(study, row)}")  # fmt: skip
            self.last = outcome
            self.revision += 1
            return outcome
        finally:
            self._busy.release()

    def resolve(self, name: str, gain_label: str, patient_index: object) -> Found:
        """The study, gain set, patient and row a request names, or why not."""
        loaded = self.load(name)
        if loaded.study is None:
            return Found(loaded.outcome)
        study = loaded.study
        gain_set = study.gain_set(gain_label) if isinstance(gain_label, str) else None
        if gain_set is None:
            return Found(
                Outcome(False, f"gain set {gain_label!r} is not in study {name!r}: it has {list(study.gain_labels)}")
            )
        index = _patient_index(patient_index)
        if index is None or not 0 <= index < study.size:
            return Found(Outcome(False, f"patient number must be a whole number in 0–{study.size - 1} (study "
                                        f"{name!r} has {study.size} patients), got {patient_index!r}"))  # fmt: skip
        row = study.row(gain_set.label, index)
        if row is None:
            return Found(
                Outcome(False, f"{ROWS_FILE} of {name!r} has no row for patient {index} under {gain_set.label!r}")
            )
        patient = sample_patient(study.spec.population, index)
        differ = [k for k, v in patient.row().items() if not _same(row.get(k), v)]
        if differ:
            k = differ[0]
            return Found(Outcome(False, f"patient {index} of {name!r} is not the one the population sampler gives now "
                                        f"({k}: study {row.get(k)}, now {patient.row()[k]}): the study was made by "
                                        "another version; run it again (exoffc sweep --spec sweep.json)"))  # fmt: skip
        return Found(Outcome(True), study, gain_set, patient, row)

    def config_for(self, study: Study, gain_set: GainSet, patient: VirtualPatient) -> LoopConfig:
        """The single-leg session the study ran for ``patient`` under ``gain_set``."""
        defaults = LoopConfig()  # the single-leg loop the batched rows are tested equal to
        base = (self.config() if self.config is not None else None) or defaults
        spec = study.spec
        return dataclasses.replace(
            base, gains=gain_set.gains, patient=patient.model, q0=(float(patient.q0[0]), float(patient.q0[1])),
            safety=spec.safety,
            path=spec.path, speed_group=spec.path.speed_group, rate_hz=spec.rate_hz, mode=defaults.mode,
            a_hat0=None, ramp_seconds=defaults.ramp_seconds, hardware=None, start_paused=False,
            progression=gain_set.progression, start_progression=gain_set.progression is not None,
        )  # fmt: skip

    def row_text(self, name: str, gain_label: str, patient_index: object) -> str:
        """Markdown: the row's patient and figures (or why there is none)."""
        found = self.resolve(name, gain_label, patient_index)
        if not found.ok:
            return f"❌ {found.outcome.message}"
        return figures_text(found.study, found.row)


class Found(NamedTuple):
    outcome: Outcome
    study: Study = None  # type: ignore[assignment]  # set whenever outcome.ok
    gain_set: GainSet = None  # type: ignore[assignment]  # set whenever outcome.ok
    patient: VirtualPatient = None  # type: ignore[assignment]  # set whenever outcome.ok
    row: dict = None  # type: ignore[assignment]  # set whenever outcome.ok

    @property
    def ok(self) -> bool:
        return self.outcome.ok


# -- text -----------------------------------------------------------------------------------------
def figures_text(study: Study, row: dict[str, str]) -> str:
    """A row as the clinician reads it: who the patient is, then what the study found."""
    f = collections.defaultdict(lambda: math.nan, {k: _float(v) for k, v in row.items()})
    spec = study.spec
    who = "; ".join([
        f"{row.get('sex', '—')}, {_n(f['stature_m'], '.2f', ' m')}, {_n(f['body_mass_kg'], '.1f', ' kg')}",
        f"thigh {_n(f['thigh_length_m'], '.3f', ' m')}, shank {_n(f['shank_length_m'], '.3f', ' m')}",
        f"effort {_n(100 * f['effort'], '.0f', ' %')}",
        f"knee flexion strength {_n(100 * f['knee_flexion_strength'], '.0f', ' %')}",
        f"hip flexion strength {_n(100 * f['hip_flexion_strength'], '.0f', ' %')}",
        f"knee spasticity {_n(f['spasticity_knee'], '.2g', ' N·m·s/rad')}",
        f"tremor {_n(f['tremor_amplitude_Nm'], '.2g', ' N·m')}",
        f"start q1 {_n(f['q1_start_deg'], '.1f', '°')}, q2 {_n(f['q2_start_deg'], '.1f', '°')}",
    ])  # fmt: skip
    settle = (
        f"settled at {_n(f['settle_time_s'], '.1f', ' s')}" if math.isfinite(f["settle_time_s"]) else "did not settle"
    )
    limits = f"limits hit: **{_names(row.get('faults'))}**" if row.get("limit_hit") == "True" else "no limit hit"
    if _names(row.get("latched")) != "none":
        limits += f"; latched: **{_names(row.get('latched'))}** (torque zero from then on)"
    found = ", ".join([
        f"RMS |d| **{_n(f['rms_abs_d_mm'], '.1f', ' mm')}** after convergence", settle,
        f"{_n(f['in_tunnel_pct'], '.0f', ' %')} in the tunnel",
        f"peak torque hip {_n(f['peak_tau_hip_Nm'], '.1f', ' N·m')}",
        f"knee {_n(f['peak_tau_knee_Nm'], '.1f', ' N·m')}",
        f"assistance ratio {_n(100 * f['assistance_ratio'], '.0f', ' %')}",
        f"robot work {_n(f['robot_work_J'], '.1f', ' J')} per cycle",
        f"{row.get('cycles', '—')} gait cycles", limits,
    ])  # fmt: skip
    if row.get("progression") == "True":
        found += (f"; progressive assistance: the field level at {_n(f['field_level_pct'], '.0f', ' %')} at the end "
                  f"after {row.get('progression_steps', '—')} steps")  # fmt: skip
    return (
        f"**Patient {row.get('patient')}** of *{study.name}* under **{row.get('gain_set')}**: {who}.\n\n"
        f"The study found ({spec.duration:g} s, the last {spec.window:g} s counted as converged): {found}."
    )


def _names(text: str | None) -> str:
    """Fault names as written (``A|B``, ``NONE``) → ``A, B`` / ``none``."""
    return "none" if not text or text == "NONE" else text.replace("|", ", ")


def _n(x: float, fmt: str, unit: str = "") -> str:
    return format(x, fmt) + unit if math.isfinite(x) else "—"


def _float(text: object) -> float:
    try:
        return float(text)  # type: ignore[arg-type]  # a CSV cell: a bad one raises, caught below
    except (TypeError, ValueError):
        return math.nan


# -- reading --------------------------------------------------------------------------------------
def _valid_spec(path: Path) -> bool:
    try:
        read_spec(path)
    except ValueError as exc:
        log.warning("study listing: skipped %s: %s", path, _first_line(exc))
        return False
    return True


def _index_rows(rows: list[dict[str, str]], spec: SweepSpec) -> dict[tuple[str, int], dict[str, str]]:
    if not rows:
        raise ValueError("no rows")
    missing = {"patient", "gain_set"} - set(rows[0])
    if missing:
        raise ValueError(f"no column {sorted(missing)}")
    labels = {g.label for g in spec.gain_sets}
    out = {}
    for i, r in enumerate(rows, start=2):  # line numbers of the file (line 1: the header)
        index = _patient_index(r["patient"])
        if index is None:
            raise ValueError(f"line {i}: patient {r['patient']!r} is not a patient number")
        if r["gain_set"] not in labels:
            raise ValueError(f"line {i}: gain set {r['gain_set']!r} is not one of {SPEC_FILE}'s {sorted(labels)}")
        out[(r["gain_set"], index)] = r
    return out


def _patient_index(value: object) -> int | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return int(value) if value.is_integer() else None
    if isinstance(value, str) and value.strip().isdigit():
        return int(value.strip())
    return None


def _same(text: str | None, value: object) -> bool:
    if text is None:
        return False
    if isinstance(value, str):
        return text == value
    try:
        return math.isclose(float(text), float(value), rel_tol=1e-9, abs_tol=1e-12)  # type: ignore[arg-type]  # a CSV cell: a bad one raises, caught below
    except ValueError:
        return False


def _first_line(exc: Exception) -> str:
    return " ".join(str(exc).split("\n")[:3])
