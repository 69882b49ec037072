"""What an export needs of a recording, in the gait lab's terms (clinical angles, flexion moments, positions).

Conventions (``exoffc_core.conventions``): q1 is the thigh angle from the upward vertical, q2 the knee angle, both
clockwise positive in the sagittal plane with x forward and y up. So **hip flexion** = π − q1 (the thigh against the
vertical: the pelvis is not measured, pelvic tilt 0) and **knee flexion** = q2; a joint torque τ_j is clockwise
positive, so the **hip flexion moment** is −τ1 and the **knee flexion moment** +τ2 (the device's torque on the leg).
The field's force is given in frame 0: F_0 = F_t t̂ + F_n n̂.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from exoffc_core.conventions import LegSide
from exoffc_core.errors import ExoffcError
from exoffc_core.model.kinematics import knee_position
from exoffc_core.records.gait_events import GaitEvent, foot_events, foot_off_for
from exoffc_core.runtime.recording_file import Recording


class ExportError(ExoffcError):
    """A recording cannot be exported (no rows, gaps, an existing output file, an unknown format)."""


@dataclasses.dataclass(frozen=True)
class SessionData:
    """One recorded session, sample by sample at the loop's rate (N samples)."""

    time: np.ndarray
    """[s] from the first sample (0 at the first row)."""
    rate_hz: float
    side: LegSide
    hip_flexion: np.ndarray
    """[rad], shape (N,)."""
    knee_flexion: np.ndarray
    """[rad], shape (N,)."""
    hip_flexion_moment: np.ndarray
    """[N·m] the device's torque sent to the hip, positive flexing, shape (N,)."""
    knee_flexion_moment: np.ndarray
    """[N·m] likewise at the knee, shape (N,)."""
    hip: np.ndarray
    """[m] in frame 0, shape (N, 2): the origin."""
    knee: np.ndarray
    """[m] shape (N, 2)."""
    foot: np.ndarray
    """[m] shape (N, 2)."""
    path_point: np.ndarray
    """[m] P_d, the tracked point of the desired path, shape (N, 2)."""
    field_force: np.ndarray
    """[N] the field's force F_total in frame 0, shape (N, 2)."""
    deviation: np.ndarray
    """[m] signed distance d to the path, shape (N,)."""
    events: tuple[GaitEvent, ...]
    """Foot strikes and foot offs, times from the first sample."""
    thigh_length: float
    shank_length: float


def session_data(recording: Recording, side: LegSide, window: tuple[float, float] | None = None) -> SessionData:
    """The export's view of a recording, or of the part ``window`` = (from, to) [s from its first row]; refused when
    it has no rows or its ticks have gaps (dropped rows)."""
    if side not in ("right", "left"):
        raise ExportError(f"side must be 'right' or 'left', got {side!r}")
    keep = slice(None)
    if window is not None:
        start, end = window
        t_all = recording.column("t")
        if not (np.isfinite(start) and 0.0 <= start < end):  # end may be +inf: to the last row
            raise ExportError(f"the part to export must be 0 ≤ from < to [s], got {start}, {end}")
        keep = (t_all - t_all[0] >= start - 1e-9) & (t_all - t_all[0] < end - 1e-9)
    rows = recording.rows[keep]
    if len(rows) < 2:
        where = "" if window is None else f" from {window[0]:g} s to {window[1]:g} s"
        raise ExportError(f"the recording holds {len(rows)} rows{where}: nothing to export")
    recording = dataclasses.replace(recording, rows=rows)
    tick = recording.column("tick")
    gaps = int(np.sum(np.diff(tick) != 1.0))
    if gaps:
        raise ExportError(
            f"the recording's ticks have {gaps} gaps (rows dropped while recording: "
            f"{recording.meta.get('dropped_rows')}); an export needs every sample"
        )
    settings = recording.settings
    try:
        rate = float(settings["rate_hz"])
        path = settings["path"]
        l1, l2, source = float(path["l1_m"]), float(path["l2_m"]), str(path["source"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ExportError(f"the recording's settings lack the rate or the path ({exc})") from None
    t_loop = recording.column("t")
    q = recording.column("q")
    tau = recording.column("tau")
    f_p = recording.column("F_total")
    force = recording.column("t_hat") * f_p[:, :1] + recording.column("n_hat") * f_p[:, 1:]
    events = tuple(
        GaitEvent(e.time - float(t_loop[0]), e.label)
        for e in foot_events(t_loop, recording.column("gait_phase"), foot_off_for(source))
    )
    return SessionData(
        time=t_loop - t_loop[0], rate_hz=rate, side=side,
        hip_flexion=np.pi - q[:, 0], knee_flexion=q[:, 1].copy(),
        hip_flexion_moment=-tau[:, 0], knee_flexion_moment=tau[:, 1].copy(),
        hip=np.zeros((len(rows), 2)), knee=knee_position(l1, q), foot=recording.column("foot").copy(),
        path_point=recording.column("p_d").copy(), field_force=force, deviation=recording.column("d").copy(),
        events=events, thigh_length=l1, shank_length=l2,
    )  # fmt: skip
