"""The loop's call of its compiled tick (``tick_kernel.loop_tick``): the arguments, built once and kept.

Most of the tick's ~70 arguments (the path's tables, the gains' records, the limits, the plant's and the
estimator's state arrays, the ring) change only when a setting does: ``TickCall`` keeps them in a list,
rebuilds it when one of the objects they come from is replaced (a new gain set or ramp step, new limits, a
new patient, another estimate or mode), and writes only the per-tick values into it before each call. The
compiled entry is made once for the types every tick passes (``jit.entry_point``): the per-call type
dispatch of numba would cost more than the tick.
"""

from __future__ import annotations

import inspect
import math
from typing import Any

import numpy as np

from exoffc_core.control.law import CONTROL_MODES, ControlSettings, start_phase
from exoffc_core.control.law_kernel import LawSwitches, law_gains
from exoffc_core.jit import entry_point
from exoffc_core.plant import PlantState
from exoffc_core.runtime.telemetry import FLAG_CATCH, FLAG_FROZEN, FLAG_PAUSED, FLAG_RAMPING, FLAG_STOP
from exoffc_core.runtime.tick_kernel import LAW_OUT, ROW_SETTINGS, SENSOR, loop_tick
from exoffc_core.safety.supervise import ARM_RAMP_S, CORE_BITS
from exoffc_core.safety.supervised_step_kernel import EVENT_IN
from exoffc_core.sim.leg_kernel import LEG_STATE
from exoffc_core.sim.patient import PatientModel
from exoffc_core.sim.plant_kernels import patient_arrays
from exoffc_core.sim.simulated_leg import SimulatedLeg

_IDLE = LawSwitches(False, False, False, False, True, 1.0, 1.0, 1.0, 0.01)
"""The switches passed on a tick whose law does not run (its records are not read)."""
_MODE_INDEX = {mode: float(i) for i, mode in enumerate(CONTROL_MODES)}
_ENTRY: list = []
_NAMES = tuple(inspect.signature(loop_tick.py_func).parameters)
_AT = {name: i for i, name in enumerate(_NAMES)}
"""Each of ``loop_tick``'s parameters: its position in the argument list."""
LAW_WANTED, S0, TRACK, FIELD, ADAPTATION = _AT["law_wanted"], _AT["s0"], _AT["track"], _AT["field"], _AT["adaptation"]
SWITCHES, BLEND_FROM, T_SAFE, T_VALID, STOP = (
    _AT["switches"],
    _AT["blend_from"],
    _AT["t_safe"],
    _AT["t_valid"],
    _AT["stop"],
)
DEVICE_STOP, DEVICE_FAULT, NOISE0, NOISE1 = _AT["device_stop"], _AT["device_fault"], _AT["noise0"], _AT["noise1"]
DRAW0, DRAW1, ADVANCE, SLOT, TICK = _AT["draw0"], _AT["draw1"], _AT["advance"], _AT["slot"], _AT["tick"]
FLAGS_IN, FAULTED_BEFORE = _AT["flags_in"], _AT["faulted_before"]


class TickCall:
    """``loop_tick`` for one loop: its arguments kept between ticks (module docstring)."""

    def __init__(self, loop: Any) -> None:
        # ``loop``: the ``runtime.loop.ControlLoop`` that owns this call (not imported: it imports this module).
        self.loop = loop
        self.sensor = np.zeros(SENSOR)
        self.settings = np.zeros(ROW_SETTINGS)
        self.event_in = np.zeros(EVENT_IN)
        self.law_out = np.full(LAW_OUT, math.nan)
        self.W, self.Y, self.a_dot = np.zeros((2, 8)), np.zeros((2, 8)), np.zeros(8)
        self.joint, self.target = np.zeros(2, np.int64), np.zeros(2)
        self._key: tuple = (None,) * 9
        self._settings: ControlSettings | None = None
        self.args: list = []
        self.simulated = isinstance(loop.plant, SimulatedLeg)
        """The plant is a ``SimulatedLeg``: the tick reads and advances it itself."""

    def _constant_key(self) -> tuple:
        # The objects the kept arguments come from (compared by identity each tick).
        loop = self.loop
        c = loop.controller
        patient = loop.plant.patient if self.simulated else None
        return (c.path, c.law_parameters(), c.estimate, loop.supervisor.limits, patient, loop.true_theta,
                loop.ring.buffer, loop.velocity.state, loop.arc_length.state)  # fmt: skip

    def _changed(self) -> bool:
        # ``_constant_key() != self._key`` by identity, without building the tuple (this runs every tick).
        k, loop = self._key, self.loop
        c = loop.controller
        return (c.law_parameters() is not k[1] or c.estimate is not k[2] or loop.supervisor.limits is not k[3]
                or c.path is not k[0] or (self.simulated and loop.plant.patient is not k[4])
                or loop.true_theta is not k[5] or loop.ring.buffer is not k[6] or loop.velocity.state is not k[7]
                or loop.arc_length.state is not k[8])  # fmt: skip

    def _build(self, key: tuple) -> None:
        loop = self.loop
        c, sup = loop.controller, loop.supervisor
        path, limits, L = c.path, sup.limits, sup.limits.arrays
        gains, a_law = law_gains(c.gains), key[1]
        if self.simulated:
            leg = loop.plant
            x, counter, _, _, _, _, patient, theta, l1, l2, _, substeps, stops, q_min, q_max = leg.advance_arguments(
                0.0, 0.0
            )
            p = leg.patient
            sensor_noise, resolution = float(p.model.sensor_noise), float(p.encoder_resolution)
        else:
            x, counter, patient, theta, l1, l2, substeps, stops, q_min, q_max = _idle_leg()
            sensor_noise, resolution = 0.0, 0.0
        a_true = loop.true_theta if loop.true_theta is not None else np.full(8, math.nan)
        named = dict(
            simulate=self.simulated, advance=True, law_wanted=False, sensor=self.sensor, rate=loop.velocity.state,
            alpha=float(loop.velocity.estimator.alpha), l1=path.l1, l2=path.l2, a_law=a_law,
            a_hat=c.estimate, s0=0.0, track=False, table=path.spline_table, field=gains.field,
            adaptation=gains.adaptation, switches=_IDLE, blend_from=gains.field, dt=float(loop.period), t_safe=0.0,
            t_valid=0.0, sup=sup.values, stop=False, device_stop=False, device_fault=False, q_min=L.q_min,
            q_max=L.q_max, velocity=L.velocity, band_lo=L.band_lo, band_hi=L.band_hi, tau_limit=L.tau,
            rate_limit=L.rate, timeout=float(limits.watchdog_timeout(loop.period)),
            lost_after=loop.supervisor.lost_after(), ramp_s=ARM_RAMP_S, bits=CORE_BITS,
            W=self.W, Y=self.Y, a_dot=self.a_dot, joint=self.joint, target=self.target, law_out=self.law_out,
            event_in=self.event_in, leg_x=x, leg_counter=counter, noise0=0.0, noise1=0.0, patient=patient,
            theta=theta, leg_l1=float(l1), leg_l2=float(l2), substeps=int(substeps), end_stops=bool(stops),
            stop_min=q_min, stop_max=q_max, sensor_noise=sensor_noise, draw0=0.0, draw1=0.0, resolution=resolution,
            ring=loop.ring.buffer, slot=0, unwrap=loop.arc_length.state, phase_table=path.phase_table, tick=0,
            a_true=np.ascontiguousarray(a_true, dtype=float), settings=self.settings, flags_in=0,
            faulted_before=False,
        )  # fmt: skip
        self.args = [named[n] for n in _NAMES]
        self._key = key
        self._settings = None

    def compile(self) -> None:
        """Make the compiled entry (or load it from numba's cache) for the types every tick passes: before any
        tick; nothing runs."""
        self._build(self._constant_key())
        if not _ENTRY:
            _ENTRY.append(entry_point(loop_tick, tuple(self.args)))

    def __call__(self, state: PlantState | None, run_law: bool, t_safe: float, t_valid: float, slot: int,
                 period: float, period_error: float) -> tuple:  # fmt: skip
        """One tick: ``state`` is the device's reading (None: the simulated leg, read by the tick itself)."""
        loop = self.loop
        if self._changed():
            self._build(self._constant_key())
        a, c, sup = self.args, loop.controller, loop.supervisor
        armed = sup.armed
        law_wanted = armed and run_law
        if law_wanted:
            settings = c.begin_sample(loop.period)
            if settings is not self._settings:
                gains = law_gains(settings.gains)
                a[FIELD], a[ADAPTATION] = gains.field, gains.adaptation
                a[SWITCHES], a[BLEND_FROM] = settings.switches()
                self._settings = settings
            s = c.s
            if (
                s is None
            ):  # tracking starts: the foot's seed on the path (q as the sensors read it, q̇ as last estimated)
                q = (state if state is not None else loop.plant.read()).q
                a[S0], a[TRACK] = start_phase(c.path, q, None, loop.velocity.state[2:4])
            else:
                a[S0], a[TRACK] = s, True
        a[LAW_WANTED], a[T_SAFE], a[T_VALID] = law_wanted, t_safe, t_valid
        a[STOP] = sup.stop_requested
        if state is None:
            leg = loop.plant
            patient = leg.patient
            k = int(leg.counter[0])
            a[NOISE0], a[NOISE1] = patient.torque_noise(k)
            a[DRAW0], a[DRAW1] = patient.sensor_noise(k)
            a[ADVANCE] = not loop.paused
        else:
            sensor = self.sensor
            sensor[0], sensor[1], sensor[2] = state.t, state.q[0], state.q[1]
            qd = state.qd
            if qd is None:
                sensor[3] = 0.0
            else:
                sensor[3], sensor[4], sensor[5] = 1.0, qd[0], qd[1]
            sensor[6], sensor[7] = state.tau_measured[0], state.tau_measured[1]
            tp = state.tau_patient
            sensor[8], sensor[9] = (0.0, 0.0) if tp is None else (tp[0], tp[1])
            a[DEVICE_STOP], a[DEVICE_FAULT] = bool(armed and state.device_stop), bool(armed and state.device_fault)
        st, timing = self.settings, loop.timing
        st[0], st[1], st[2] = _MODE_INDEX[c.mode], c.assistance, c.effective_gains.tunnel_half_width
        st[3], st[4], st[5], st[6], st[7] = (
            c.compensation_level,
            period,
            period_error,
            timing.overruns,
            timing.achieved_speed,
        )
        flags = (FLAG_PAUSED if loop.paused else 0) | (FLAG_FROZEN if c.frozen else 0)
        flags |= (FLAG_STOP if loop.stop_latched else 0) | (FLAG_RAMPING if c.ramping else 0)
        if loop.catch is not None and loop.catch.phase == "catch":
            flags |= FLAG_CATCH
        a[SLOT], a[TICK], a[FLAGS_IN], a[FAULTED_BEFORE] = slot, loop.tick_count, flags, loop.fault is not None
        return _ENTRY[0](*a)


_IDLE_LEG: list = []


def _idle_leg() -> tuple:
    # advance_leg's arguments, of the types a SimulatedLeg passes, for a loop whose plant is another (never read).
    if not _IDLE_LEG:
        p = patient_arrays([PatientModel()], [], [0], np.zeros((1, 8)), [1.0], [0.0], [1.0])
        _IDLE_LEG.append((np.zeros(LEG_STATE), np.zeros(2, np.int64), p, (0.0,) * 8, 1.0, 1.0, 4, False, np.zeros(2),
                          np.zeros(2)))  # fmt: skip
    return _IDLE_LEG[0]
