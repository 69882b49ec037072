"""The plant contract: the conformance check, and the simulated leg against the core plant integration."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from exoffc_core import GaitPath, LegModel, LegParams
from exoffc_core.conventions import direction
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.model.kinematics import foot_position, jacobian
from exoffc_core.plant import NoDevice, Plant, PlantCapabilities, PlantState, check_plant
from exoffc_core.sim.patient import PatientModel
from exoffc_core.sim.plant_kernels import rk4_period
from exoffc_core.sim.simulated_leg import SimulatedLeg

T = 1e-3
Q0 = np.radians([172.0, 28.0])


def torque_sequence(n: int, seed: int = 1) -> np.ndarray:
    """A seeded, varied joint torque sequence [N·m], shape (n, 2)."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)[:, None]
    return 8.0 * np.sin(2 * np.pi * k / np.array([700.0, 430.0])) + 3.0 * rng.standard_normal((n, 2))


def run(leg: SimulatedLeg, taus: np.ndarray) -> list[PlantState]:
    out = [leg.read()]
    for tau in taus:
        leg.apply(tau)
        out.append(leg.read())
    return out


# -- the conformance check --------------------------------------------------------------------


def test_simulated_leg_passes_the_check(path):
    check_plant(SimulatedLeg(path))


def test_noisy_simulated_leg_passes_the_check(path):
    """Seeded noise is part of the determinism, at another control rate too."""
    patient = PatientModel(effort=0.6, torque_noise=0.5, sensor_noise=0.002, encoder_counts=2**14, seed=9)
    check_plant(SimulatedLeg(path, patient, rate_hz=500.0))


class FakePlant(NoDevice):
    """A minimal plant that honours the contract; each subclass below breaks one rule."""

    capabilities = PlantCapabilities(simulated_patient=True, ticks_are_time=True, device=False)
    period = T
    pushing = False

    def true_parameters(self) -> np.ndarray | None:
        return np.ones(8)

    def describe_patient(self) -> dict | None:
        return {}

    def __init__(self) -> None:
        self.t, self.q, self.tau, self.closed = 0.0, np.zeros(2), np.zeros(2), False

    def reset(self, q: np.ndarray) -> None:
        self.t, self.q, self.tau = 0.0, np.asarray(q, dtype=float).copy(), np.zeros(2)

    def read(self) -> PlantState:
        return PlantState(t=self.t, q=self.q.copy(), tau_measured=self.tau.copy())

    def apply(self, tau: np.ndarray) -> None:
        if self.closed:
            raise RuntimeError("closed")
        self.tau = np.asarray(tau, dtype=float).copy()
        self.q = self.q + 1e-4 * self.tau
        self.t += self.period

    def close(self) -> None:
        self.closed = True


class HardwareLikeFake(FakePlant):
    capabilities = PlantCapabilities(simulated_patient=False, ticks_are_time=False, device=True)

    def link_status(self) -> dict | None:
        return {"address": "fake"}

    def true_parameters(self) -> np.ndarray | None:
        return None


class DeviceWithoutLinkStatus(HardwareLikeFake):
    def link_status(self) -> dict | None:
        return None


class SimulationWithoutTruth(FakePlant):
    def true_parameters(self) -> np.ndarray | None:
        return None


class LimitsCheckAnswersBool(FakePlant):
    def check_limits(self, q_min, q_max, torque_limit):
        return True


class WrongQShape(FakePlant):
    def read(self) -> PlantState:
        return dataclasses.replace(super().read(), q=np.append(self.q, 0.0))


class WrongTauShape(FakePlant):
    def read(self) -> PlantState:
        return dataclasses.replace(super().read(), tau_measured=self.tau[:1])


class NonFiniteState(FakePlant):
    def read(self) -> PlantState:
        return dataclasses.replace(super().read(), q=np.array([math.nan, 0.3]))


class AnglesInDegrees(FakePlant):
    def read(self) -> PlantState:
        return dataclasses.replace(super().read(), q=np.degrees(self.q))


class FrozenClock(FakePlant):
    def apply(self, tau: np.ndarray) -> None:
        super().apply(tau)
        self.t = 0.0


class ClockGoesBack(FakePlant):
    def apply(self, tau: np.ndarray) -> None:
        super().apply(tau)
        self.t -= 2 * self.period


class WrongTimeUnit(FakePlant):
    """Timestamps in milliseconds while the period is in seconds."""

    def read(self) -> PlantState:
        return dataclasses.replace(super().read(), t=self.t * 1000.0)


class Unseeded(FakePlant):
    def apply(self, tau: np.ndarray) -> None:
        super().apply(tau)
        self.q = self.q + np.random.default_rng().normal(0.0, 1e-6, 2)


class ResetKeepsTime(FakePlant):
    def reset(self, q: np.ndarray) -> None:
        t = self.t
        super().reset(q)
        self.t = t


class ApplyAfterCloseIsIgnored(FakePlant):
    def apply(self, tau: np.ndarray) -> None:
        self.closed = False
        super().apply(tau)


class NoClose:
    capabilities = PlantCapabilities(simulated_patient=True, ticks_are_time=True, device=False)
    period = T

    def reset(self, q: np.ndarray) -> None: ...

    def read(self) -> PlantState: ...

    def apply(self, tau: np.ndarray) -> None: ...


@pytest.mark.parametrize("fake", [FakePlant, HardwareLikeFake])
def test_conforming_fakes_pass(fake):
    """The fakes below fail only through the one rule each breaks."""
    check_plant(fake())


@pytest.mark.parametrize(
    ("fake", "rule"),
    [
        (WrongQShape, "shape"),
        (WrongTauShape, "shape"),
        (NonFiniteState, "finite"),
        (AnglesInDegrees, "radians"),
        (FrozenClock, "timestamps increase"),
        (ClockGoesBack, "timestamps increase"),
        (WrongTimeUnit, "one period per command"),
        (Unseeded, "reproduce"),
        (ResetKeepsTime, "reproduce"),
        (ApplyAfterCloseIsIgnored, "after close"),
        (NoClose, "Plant protocol"),
        (DeviceWithoutLinkStatus, "reports its link"),
        (SimulationWithoutTruth, "true parameters"),
        (LimitsCheckAnswersBool, "check_limits returns a str"),
    ],
)
def test_check_fails_on_broken_plants(fake, rule):
    with pytest.raises(AssertionError, match=rule):
        check_plant(fake())


def test_check_fails_on_a_nondeterministic_simulated_leg(path):
    class JitteryLeg(SimulatedLeg):
        def read(self) -> PlantState:
            st = super().read()
            return dataclasses.replace(st, q=st.q + np.random.default_rng().normal(0.0, 1e-9, 2))

    with pytest.raises(AssertionError, match="reproduce"):
        check_plant(JitteryLeg(path))


def test_simulated_leg_is_a_plant(path):
    assert isinstance(SimulatedLeg(path), Plant)


# -- the simulated leg against the core integration -------------------------------------------


@pytest.mark.parametrize("patient", [None, PatientModel()])
def test_passive_patient_equals_the_passive_plant(path, patient):
    """0 % effort, no impairment: 4 RK4 substeps of 0.25 ms per tick on the Table 1 leg, to 1e-12."""
    leg_model = LegModel(LegParams())
    sim = SimulatedLeg(path, patient, q0=Q0)
    taus = torque_sequence(2000)
    q, qd = Q0.copy(), np.zeros(2)
    for k, tau in enumerate(taus):
        sim.apply(tau)
        y = rk4_period(tuple(leg_model.theta), leg_model.l1, *q, *qd, *tau, T, 4)
        q, qd = np.array(y[:2]), np.array(y[2:])
        st = sim.read()
        np.testing.assert_allclose(st.q_true, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(st.qd_true, qd, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(st.q, st.q_true)  # ideal sensor
        np.testing.assert_array_equal(st.tau_measured, tau)
        np.testing.assert_array_equal(st.tau_patient, np.zeros(2))
        assert st.t == pytest.approx((k + 1) * T, abs=1e-12)
    assert np.ptp(np.array([s.q_true for s in run(SimulatedLeg(path, q0=Q0), taus[:500])]), axis=0).min() > 0.05


def test_sensor_imperfections_touch_only_the_reading(path):
    """Noise and quantization change read().q, never the dynamics (q_true, q̇_true)."""
    counts = 4096
    noisy = SimulatedLeg(path, PatientModel(sensor_noise=0.01, encoder_counts=counts, seed=4), q0=Q0)
    ideal = SimulatedLeg(path, PatientModel(), q0=Q0)
    taus = torque_sequence(1500)
    a, b = run(noisy, taus), run(ideal, taus)
    res = 2 * math.pi / counts
    errors = []
    for sa, sb in zip(a, b):
        np.testing.assert_array_equal(sa.q_true, sb.q_true)
        np.testing.assert_array_equal(sa.qd_true, sb.qd_true)
        np.testing.assert_allclose(sa.q / res, np.round(sa.q / res), atol=1e-9)
        errors.append(sa.q - sa.q_true)
    errors = np.array(errors)
    assert 0.008 < np.std(errors) < 0.012
    quantized_only = run(SimulatedLeg(path, PatientModel(encoder_counts=counts), q0=Q0), taus)
    for s in quantized_only:
        assert np.all(np.abs(s.q - s.q_true) <= res / 2 * (1 + 1e-9))


def test_push_applies_jacobian_transpose_force_for_its_duration(path):
    """A push of F [N] at the foot equals adding Jᵀ(q) F to the joint torque for exactly the push's ticks."""
    force, angle, duration, start = 40.0, 0.7, 0.05, 250
    n_push = round(duration / T)
    F_0 = force * direction(angle)
    taus = torque_sequence(600)
    pushed = SimulatedLeg(path, q0=Q0)
    equivalent = SimulatedLeg(path, q0=Q0)
    flags = []
    for k, tau in enumerate(taus):
        if k == start:
            pushed.push(force, angle, duration)
        flags.append(pushed.pushing)
        q = equivalent.read().q_true
        extra = jacobian(path.l1, path.l2, q).T @ F_0 if start <= k < start + n_push else np.zeros(2)
        pushed.apply(tau)
        equivalent.apply(tau + extra)
        np.testing.assert_allclose(pushed.read().q_true, equivalent.read().q_true, rtol=0, atol=1e-12)
        np.testing.assert_allclose(pushed.read().qd_true, equivalent.read().qd_true, rtol=0, atol=1e-12)
    assert np.flatnonzero(flags).tolist() == list(range(start, start + n_push))
    # tau_measured is the actuator's torque only; the push is external
    np.testing.assert_array_equal(pushed.read().tau_measured, taus[-1])
    # and it did move the leg
    free = run(SimulatedLeg(path, q0=Q0), taus)
    assert np.max(np.abs(free[-1].q_true - pushed.read().q_true)) > 1e-3


def test_push_lasts_exactly_its_duration_wherever_it_starts(path):
    leg = SimulatedLeg(path, q0=Q0)
    wrong = []
    for start in range(0, 300, 13):
        for duration in (0.005, 0.02, 0.05, 0.1):
            leg.reset(Q0)
            for _ in range(start):
                leg.apply(np.zeros(2))
            leg.push(10.0, 0.0, duration)
            ticks = 0
            while leg.pushing and ticks < 1000:
                leg.apply(np.zeros(2))
                ticks += 1
            if ticks != round(duration / T):
                wrong.append((start, duration, ticks))
    assert not wrong, wrong


def test_default_cycle_time_reaches_the_patient(path):
    assert SimulatedLeg(path, default_cycle_time=1.9).patient.cycle_time == 1.9
    assert SimulatedLeg(path, PatientModel(cycle_time=1.2), default_cycle_time=1.9).patient.cycle_time == 1.2


# -- patients, lengths, gait clock, reset -------------------------------------------------------


def test_set_patient_with_other_leg_lengths_raises(path):
    body = Anthropometry(body_mass=70.0, height=1.741, sex="male")  # l1 = 0.4222 m, l2 = 0.4340 m
    leg = SimulatedLeg(path)
    with pytest.raises(ValueError, match="does not match the path") as exc:
        leg.set_patient(PatientModel(anthropometry=body))
    for length in ("0.4222", "0.4340", "0.4940", "0.4050"):
        assert length in str(exc.value)
    with pytest.raises(ValueError, match="does not match the path"):
        SimulatedLeg(path, PatientModel(anthropometry=body))
    # the failed call left the old patient in place
    assert leg.patient.model == PatientModel()


def test_patient_with_matching_path_is_accepted():
    body = Anthropometry(body_mass=82.0, height=1.80, sex="female")
    params = body.leg_params()
    own_path = GaitPath.normative(l1=params.thigh_length, l2=params.shank_length)
    leg = SimulatedLeg(own_path, PatientModel(anthropometry=body))
    np.testing.assert_array_equal(leg.theta, LegModel(params).theta)
    check_plant(leg)


def test_gait_clock_keeps_its_phase_across_set_patient(path):
    leg = SimulatedLeg(path, PatientModel(effort=0.5, entrainment=0.0), q0=Q0, default_cycle_time=2.8)
    for tau in torque_sequence(737):
        leg.apply(tau)
    t, phase = leg.t, leg.patient.phase(leg.t)
    q_before = leg.read().q_true
    leg.set_patient(PatientModel(effort=0.3, cycle_time=1.3, entrainment=0.0))
    assert leg.t == t
    np.testing.assert_array_equal(leg.read().q_true, q_before)
    assert (leg.patient.phase(leg.t) - phase + 0.5) % 1.0 - 0.5 == pytest.approx(0.0, abs=1e-12)
    for _ in range(500):
        leg.apply(np.zeros(2))
    advanced = (leg.patient.phase(leg.t) - phase) % 1.0
    assert advanced == pytest.approx(0.5 / 1.3, abs=1e-9)  # the new cadence from then on
    phase = leg.patient.phase(leg.t)
    leg.set_patient(PatientModel(entrainment=0.0))  # cycle_time None: back to the default 2.8 s
    assert (leg.patient.phase(leg.t) - phase + 0.5) % 1.0 - 0.5 == pytest.approx(0.0, abs=1e-12)
    assert leg.patient.cycle_time == 2.8


def test_an_entrained_clock_keeps_its_phase_across_set_patient_and_the_warm_up(path):
    leg = SimulatedLeg(path, PatientModel(effort=0.5), q0=Q0, default_cycle_time=2.8)
    assert leg.patient.model.entrainment > 0.0
    # Built, the leg's compiled period has run once on a copy of the state: the clock is still at the start phase.
    assert leg.patient.phase(0.0) == pytest.approx(leg.path.project(leg.patient.leg.foot(Q0)).phase, abs=1e-12)
    for tau in torque_sequence(737):
        leg.apply(tau)
    phase = leg.patient.phase(leg.t)
    leg.set_patient(PatientModel(effort=0.3, cycle_time=1.3, entrainment=2.0))
    assert (leg.patient.phase(leg.t) - phase + 0.5) % 1.0 - 0.5 == pytest.approx(0.0, abs=1e-12)


def test_reset_restarts_time_at_zero(path):
    patient = PatientModel(effort=0.7, torque_noise=0.3, sensor_noise=0.003, seed=8)
    leg = SimulatedLeg(path, patient, q0=Q0)
    taus = torque_sequence(400)
    run(leg, taus)
    leg.push(30.0, 1.0, 1.0)
    leg.apply(np.ones(2))
    q_new = np.radians([165.0, 40.0])
    leg.reset(q_new)
    st = leg.read()
    assert st.t == 0.0 and not leg.pushing
    np.testing.assert_array_equal(st.q_true, q_new)
    np.testing.assert_array_equal(st.qd_true, np.zeros(2))
    np.testing.assert_array_equal(st.tau_measured, np.zeros(2))
    assert leg.patient.phase(0.0) == pytest.approx(path.project(foot_position(path.l1, path.l2, q_new)).phase)
    # From the reset on it is a fresh leg at q_new: the same states, noise samples included.
    after, fresh = run(leg, taus), run(SimulatedLeg(path, patient, q0=q_new), taus)
    for a, b in zip(after, fresh):
        assert a.t == b.t
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.q_true, b.q_true)
        np.testing.assert_array_equal(a.tau_patient, b.tau_patient)


def test_apply_rejects_bad_torques_and_close_zeroes_the_torque(path):
    leg = SimulatedLeg(path)
    for bad in (np.zeros(3), np.array([math.nan, 0.0]), np.array([[1.0, 2.0]])):
        with pytest.raises(ValueError, match="tau"):
            leg.apply(bad)
    leg.apply(np.array([5.0, -3.0]))
    leg.close()
    leg.close()
    np.testing.assert_array_equal(leg.read().tau_measured, np.zeros(2))
    with pytest.raises(RuntimeError):
        leg.apply(np.zeros(2))


def test_an_end_stop_holds_the_joint_at_its_end_and_lets_it_leave(path):
    """A device's mechanical range: a knee driven into full extension stops on q_min, at rest, and
    a flexing torque takes it off the stop again; without stops the same torque hyperextends it."""
    q_min, q_max = np.radians([90.0, 0.0]), np.radians([270.0, 120.0])
    extend = np.array([0.0, -8.0])  # [N·m] knee extension: straightens the knee past 0 in well under 1 s
    free = SimulatedLeg(path, q0=np.radians([180.0, 10.0]))
    stopped = SimulatedLeg(path, q0=np.radians([180.0, 10.0]), end_stops=(q_min, q_max))
    knee_free, knee_stopped, knee_rate = [], [], []
    for _ in range(1000):
        free.apply(extend)
        stopped.apply(extend)
        knee_free.append(free.read().q_true[1])
        knee_stopped.append(stopped.read().q_true[1])
        knee_rate.append(stopped.read().qd_true[1])
    assert min(knee_free) < math.radians(-5.0)  # the negative control: the torque does drive it past
    assert min(knee_stopped) == 0.0 and knee_stopped[-1] == 0.0
    on_stop = np.array(knee_stopped) == 0.0
    assert on_stop.sum() > 500 and np.all(np.array(knee_rate)[on_stop] >= 0.0)
    for _ in range(200):
        stopped.apply(-extend)
    assert stopped.read().q_true[1] > math.radians(1.0) and stopped.read().qd_true[1] > 0.0


def test_end_stops_are_validated(path):
    for bad in ((np.zeros(3), np.ones(3)), (np.array([0.0, math.nan]), np.ones(2)), (np.ones(2), np.zeros(2))):
        with pytest.raises(ValueError, match="end.stop"):
            SimulatedLeg(path, end_stops=bad)


def test_the_emulated_device_stops_its_leg_at_the_range_it_reports():
    from exoffc_core.hardware.emulator.device import Emulator

    with Emulator(port=0, host="127.0.0.1", q_min=np.radians([100.0, 0.0]), q_max=np.radians([260.0, 110.0])) as emu:
        assert emu.leg.end_stops is not None
        np.testing.assert_allclose(emu.leg.end_stops[0], np.radians([100.0, 0.0]))
        np.testing.assert_allclose(emu.leg.end_stops[1], np.radians([260.0, 110.0]))
        q_min, q_max, _ = emu.config.formulation_limits()  # what its CONFIG tells a host
        np.testing.assert_allclose(emu.leg.end_stops[0], q_min)
        np.testing.assert_allclose(emu.leg.end_stops[1], q_max)


def test_the_compiled_plant_is_ready_before_the_first_tick():
    """Built, the leg has compiled (or loaded) its plant for the types every tick passes: the ticks compile
    nothing. In a fresh process, so that nothing else compiled it first."""
    import subprocess
    import sys

    script = """
import numpy as np
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.sim.patient import PatientModel
from exoffc_core.sim.leg_kernel import advance_leg, measured_angle
from exoffc_core.sim.simulated_leg import SimulatedLeg
def sigs():
    return (len(advance_leg.signatures), len(measured_angle.signatures))
print(sigs())
leg = SimulatedLeg(GaitPath.normative(), PatientModel(effort=0.5))
print(sigs())
for k in range(5):
    leg.apply(np.array([3.0, -2.0]) * k)
    leg.read()
leg.push(20.0, 0.3, 0.01)
leg.apply(np.zeros(2))
print(sigs())
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.split("\n")[:3] == ["(0, 0)", "(1, 1)", "(1, 1)"], out.stdout + out.stderr
