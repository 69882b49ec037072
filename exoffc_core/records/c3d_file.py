"""A recorded session as a C3D file (through ezc3d), for the gait lab's software.

- **Points** (POINT:UNITS mm, at ``POINT_RATE_HZ``: every k-th sample of the loop): ``HIP``, ``KNEE``, ``FOOT`` and
  ``FOOT_REF`` (P_d, the tracked point of the desired path), prefixed with the side's letter (``RHIP``…). The lab
  frame is the device's sagittal plane: C3D X = x forward, Y = 0, Z = y up (frame 0, hip at the origin).
- **Analogs** at the loop's rate (an integer multiple of the point rate): ``HipFlexion`` and ``KneeFlexion``
  [deg], ``HipFlexionMoment`` and ``KneeFlexionMoment`` [N·m] (the device's torque, positive flexing),
  ``FieldForceX`` and ``FieldForceZ`` [N] (the field's force on the foot, lab frame), ``Deviation`` [mm] (d),
  prefixed likewise; SCALE 1, OFFSET 0, so a reader's scaled values are these.
- **Events** (EVENT group): "Foot Strike" and "Foot Off" with the context "Right" or "Left"
  (``gait_events``), their times in seconds from the first frame (TRIAL:ACTUAL_START_FIELD = 1 is at 0 s).

Conventions of the angles and moments: ``session_data``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from exoffc_core.records.gait_events import FOOT_STRIKE
from exoffc_core.records.session_data import ExportError, SessionData

POINT_RATE_HZ = 100.0
"""The points' rate when the loop's rate is a multiple of it (a motion-capture rate; the analogs keep every sample)."""
POINTS = ("HIP", "KNEE", "FOOT", "FOOT_REF")
ANALOGS = (
    ("HipFlexion", "deg"), ("KneeFlexion", "deg"), ("HipFlexionMoment", "N.m"), ("KneeFlexionMoment", "N.m"),
    ("FieldForceX", "N"), ("FieldForceZ", "N"), ("Deviation", "mm"),
)  # fmt: skip
MAX_FRAMES = 65535
"""The C3D header counts frames in 16 bits (readers such as the ``c3d`` package stop there): 10.9 min at 100 Hz. A
longer session is refused; its parts export one by one (``--from``, ``--to``)."""


def analogs_per_frame(rate_hz: float) -> int:
    """Analog samples per point frame: the loop's rate over ``POINT_RATE_HZ`` when that is an integer, else 1."""
    ratio = rate_hz / POINT_RATE_HZ
    return int(round(ratio)) if ratio >= 1.0 and abs(ratio - round(ratio)) < 1e-9 else 1


def write_c3d(data: SessionData, out: Path) -> None:
    """Write ``data`` to the C3D file ``out`` (the caller makes it atomic)."""
    import ezc3d  # the gait lab's own C3D library (compiled): loaded only when a C3D file is written

    ratio = analogs_per_frame(data.rate_hz)
    frames = len(data.time) // ratio
    if frames < 1:
        raise ExportError(f"the recording is shorter than one C3D frame ({ratio} samples)")
    if frames > MAX_FRAMES:
        minutes = MAX_FRAMES * ratio / data.rate_hz / 60.0
        raise ExportError(f"{frames} frames at {data.rate_hz / ratio:g} Hz: a C3D file holds at most {MAX_FRAMES} "
                          f"({minutes:.1f} min); export the session in parts (--from, --to [s])")  # fmt: skip
    n = frames * ratio
    prefix = data.side[0].upper()
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = np.array([data.rate_hz / ratio])
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(prefix + name for name in POINTS)
    c3d.add_parameter("POINT", "UNITS", ["mm"])
    c3d["parameters"]["ANALOG"]["RATE"]["value"] = np.array([data.rate_hz])
    c3d["parameters"]["ANALOG"]["LABELS"]["value"] = tuple(prefix + name for name, _ in ANALOGS)
    c3d["parameters"]["ANALOG"]["UNITS"]["value"] = tuple(unit for _, unit in ANALOGS)
    c3d.add_parameter("ANALOG", "SCALE", np.ones(len(ANALOGS)).tolist())
    c3d.add_parameter("ANALOG", "OFFSET", np.zeros(len(ANALOGS), dtype=int).tolist())
    c3d.add_parameter("ANALOG", "GEN_SCALE", [1.0])

    points = np.zeros((4, len(POINTS), frames))
    for j, xy in enumerate((data.hip, data.knee, data.foot, data.path_point)):
        sampled = xy[:n:ratio]
        points[0, j], points[2, j] = 1e3 * sampled[:, 0], 1e3 * sampled[:, 1]
    points[3] = 1.0
    c3d["data"]["points"] = points
    analogs = np.stack([
        np.degrees(data.hip_flexion), np.degrees(data.knee_flexion), data.hip_flexion_moment,
        data.knee_flexion_moment, data.field_force[:, 0], data.field_force[:, 1], 1e3 * data.deviation,
    ])[:, :n]  # fmt: skip
    c3d["data"]["analogs"] = analogs[np.newaxis]

    context = data.side.capitalize()
    events = [e for e in data.events if e.time < frames / (data.rate_hz / ratio)]
    if events:
        times = np.array([[e.time // 60.0 for e in events], [e.time % 60.0 for e in events]])
        c3d.add_parameter("EVENT", "USED", len(events))
        c3d.add_parameter("EVENT", "TIMES", times)
        c3d.add_parameter("EVENT", "CONTEXTS", [context] * len(events))
        c3d.add_parameter("EVENT", "LABELS", [e.label for e in events])
        c3d.add_parameter("EVENT", "DESCRIPTIONS", ["foot on the path (phase of P_d)"] * len(events))
        c3d.add_parameter("EVENT", "SUBJECTS", [""] * len(events))
        c3d.add_parameter("EVENT", "ICON_IDS", [1 if e.label == FOOT_STRIKE else 2 for e in events])
        c3d.add_parameter("EVENT", "GENERIC_FLAGS", [0] * len(events))
    c3d.write(str(out))
