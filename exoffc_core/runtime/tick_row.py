"""One tick's telemetry row around the compiled tick (which packs it: ``tick_kernel``): σ unwrapped across
the path's end, and the row a loop that died leaves.
"""

from __future__ import annotations

import numpy as np

from exoffc_core.model.path_kernels import unwrap_phase
from exoffc_core.runtime.telemetry import FLAG_FAULT, OFFSETS


class ArcLengthUnwrap:
    """σ of successive ticks continued past the path's end (``total`` [m], None before the first), as the
    loop's compiled tick keeps it (``path_kernels.unwrap_phase`` on ``state``)."""

    def __init__(self) -> None:
        self.state = np.zeros(3)
        """(total [m], previous σ [m], whether a total is held)."""

    @property
    def total(self) -> float | None:
        return float(self.state[0]) if self.state[2] else None

    def update(self, s: float, length: float) -> float:
        return float(unwrap_phase(self.state, float(s), float(length)))

    def restart(self) -> None:
        """The next σ starts the count afresh (after a pose reset)."""
        self.state[2] = 0.0


def faulted_row(row: np.ndarray) -> np.ndarray:
    """A copy of the last row saying the loop faulted: zero torque sent and commanded, the fault flag set."""
    out = row.copy()
    out[OFFSETS["tau"]] = 0.0
    out[OFFSETS["tau_cmd"]] = 0.0
    out[OFFSETS["flags"]] = int(row[OFFSETS["flags"]][0]) | FLAG_FAULT
    return out
