"""Compile every loop's kernels into numba's cache now (``python -m exoffc_core.cli.warm``): what the container
image runs at build time, so the first ``exoffc serve`` or ``exoffc simulate`` loads them instead of compiling
(numba compiles again, and the commands say so, on a host whose CPU differs)."""

from __future__ import annotations

import time

import numpy as np

from exoffc_core.control.gains import FieldGains
from exoffc_core.model.leg_model import LegModel
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.sim.simulation import simulate_sampled


def warm() -> float:
    """Compile (or load) the control loop's tick and ``simulate_sampled``'s ticks; returns the seconds it took."""
    start = time.monotonic()
    build_loop(LoopConfig()).close()
    leg = LegModel()
    simulate_sampled(leg, build_path(PathChoice(), leg.l1, leg.l2), FieldGains(), np.radians([170.0, 25.0]), 0.0)
    return time.monotonic() - start


if __name__ == "__main__":
    print(f"exoffc: the loops' compiled kernels are in numba's cache ({warm():.1f} s)")
