"""Gait events of a recorded session, on the path: foot strike and foot off of the leg the device drives.

The events are those of the tracked path point P_d, as the natural-gait tests define stance: **foot strike** where
the gait phase of P_d wraps from the end of the cycle to its start (heel strike is phase 0 of the normative data),
**foot off** where it passes the normative foot off of the path's speed group (``gait_data.FOOT_OFF``: 0.59 for
Free). The two alternate: a phase that jitters back over a threshold gives no second event.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from exoffc_core.model.gait_data import FOOT_OFF, SPEED_GROUPS

FOOT_STRIKE = "Foot Strike"
FOOT_OFF_LABEL = "Foot Off"
"""The labels gait-lab software (Vicon Nexus, Mokka, the ``c3d`` readers) uses in a C3D file's EVENT group."""
_GROUP = re.compile(r"Schwartz et al\. 2008, (" + "|".join(SPEED_GROUPS) + r") speed")


@dataclasses.dataclass(frozen=True)
class GaitEvent:
    time: float
    """[s] on the recording's loop clock."""
    label: str
    """``FOOT_STRIKE`` or ``FOOT_OFF_LABEL``."""


def speed_group_of(path_source: str) -> str | None:
    """The normative speed group a recorded path was made from (its ``source``), or None for a custom path."""
    match = _GROUP.search(path_source)
    return match.group(1) if match else None


def foot_events(t: np.ndarray, gait_phase: np.ndarray, foot_off: float) -> list[GaitEvent]:
    """Foot strikes and foot offs from the gait phase of P_d [0, 1) sampled at times t [s].

    An event is dated at the first sample past its threshold. Samples whose phase is NaN (no path point: before
    the first tick) are skipped. The first event is the first crossing of either kind; after it they alternate.
    """
    if not 0.0 < foot_off < 1.0:
        raise ValueError(f"foot off must be a gait phase in (0, 1), got {foot_off}")
    t, phase = np.asarray(t, dtype=float), np.asarray(gait_phase, dtype=float)
    ok = np.isfinite(phase)
    t, phase = t[ok], phase[ok]
    if len(phase) < 2:
        return []
    prev, now = phase[:-1], phase[1:]
    strike = now - prev < -0.5  # the phase wraps: 0.99 → 0.01
    off = (prev < foot_off) & (now >= foot_off) & ~strike
    events: list[GaitEvent] = []
    last = None
    for k in np.flatnonzero(strike | off):
        label = FOOT_STRIKE if strike[k] else FOOT_OFF_LABEL
        if label != last:
            events.append(GaitEvent(float(t[k + 1]), label))
            last = label
    return events


def foot_off_for(path_source: str) -> float:
    """The foot off of the recorded path's speed group; Free's for a custom path."""
    return FOOT_OFF[speed_group_of(path_source) or "Free"]
