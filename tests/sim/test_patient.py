"""The simulated patient: desired gait, effort, impairments, noise, sensors, validation; de Leva anthropometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from exoffc_core import LegModel, LegParams
from exoffc_core.jit import signature_of
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.model.kinematics import foot_position
from exoffc_core.model.leg_model import inverse_dynamics
from exoffc_core.sim import patient as patient_module
from exoffc_core.sim.patient import DesiredGait, PatientModel, SimulatedPatient
from exoffc_core.sim.plant_kernels import advance_clock

T = 1e-3
"""Control period [s]."""
CYCLE = 2.0
"""Default gait cycle [s] handed to SimulatedPatient in these tests."""


@pytest.fixture(scope="module")
def gait(path) -> DesiredGait:
    return DesiredGait(path, LegModel().theta)


def patient(path, **settings) -> SimulatedPatient:
    return SimulatedPatient(PatientModel(**settings), path, default_cycle_time=CYCLE)


def states(gait: DesiredGait, n: int = 300, seed: int = 7) -> list[tuple[int, float, np.ndarray, np.ndarray]]:
    """(k, t, q, q̇) near the desired gait at the phase of t (start phase 0), perturbed."""
    rng = np.random.default_rng(seed)
    out = []
    for k in rng.integers(0, 20_000, size=n):
        t = float(k) * T
        q_d, qd_d, _ = gait.pose(t / CYCLE, CYCLE)
        out.append((int(k), t, q_d + rng.normal(0.0, 0.1, 2), qd_d + rng.normal(0.0, 0.5, 2)))
    return out


# -- desired gait -----------------------------------------------------------------------------


def test_desired_gait_follows_the_path_at_its_phase(path, gait):
    """q_d(φ) puts the foot on the path, at the path point of gait phase φ."""
    for phase in np.linspace(0.0, 1.0, 500, endpoint=False):
        q, _, _ = gait.pose(phase, CYCLE)
        pr = path.project(foot_position(path.l1, path.l2, q))
        assert abs(pr.d) < 1e-3
        assert abs((pr.phase - phase + 0.5) % 1.0 - 0.5) < 0.01


def test_desired_gait_is_band_limited_and_close_to_the_path(path, gait):
    """25 harmonics (the data's own bandwidth): the foot within 1 mm of the path, and τ_ID without the
    heel-strike spikes that the fast phase rate there gave before the band limit (200+ N·m)."""
    phases = np.linspace(0, 1, 2000)
    d = [abs(path.project(foot_position(path.l1, path.l2, gait.pose(p, CYCLE)[0])).d) for p in phases]
    assert max(d) < 1e-3
    tau = np.array([gait.torque(p, 2.85) for p in phases])
    assert np.max(np.abs(tau[:, 0])) < 60.0 and np.max(np.abs(tau[:, 1])) < 15.0


def test_desired_gait_torque_is_the_inverse_dynamics(path):
    """τ_ID(φ) = M q̈_d + C q̇_d + G with the patient's true parameters (also for a non-Table-1 leg)."""
    for params in (LegParams(), LegParams(thigh_mass=12.0, shank_inertia=0.08, shank_com_perp=0.01)):
        leg = LegModel(params)
        gait = DesiredGait(path, leg.theta)
        for phase in np.linspace(0.0, 1.0, 37, endpoint=False):
            for cycle in (1.1, 2.8):
                q, qd, qdd = gait.pose(phase, cycle)
                tau = gait.torque(phase, cycle)
                np.testing.assert_allclose(tau, inverse_dynamics(leg.theta, leg.l1, q, qd, qdd), rtol=1e-12, atol=1e-12)
                # and the leg driven by it accelerates as the gait does
                np.testing.assert_allclose(leg.forward_dynamics(q, qd, tau), qdd, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("cycle", [1.2, 2.8])
def test_desired_gait_rates_match_finite_differences(gait, cycle):
    """q̇_d = dq_d/dφ · 1/T_cycle and q̈_d = dq̇_d/dφ · 1/T_cycle, periodic across φ = 0.

    A tiny step h: the cubic spline's third derivative jumps at its knots (including φ = 0), which
    biases a central difference straddling a knot by |Δq⃛| h / 4.
    """
    h = 1e-7
    for phase in np.linspace(-0.5, 1.5, 81):
        q, qd, qdd = gait.pose(phase, cycle)
        q_p, qd_p, _ = gait.pose(phase + h, cycle)
        q_m, qd_m, _ = gait.pose(phase - h, cycle)
        np.testing.assert_allclose(qd, (q_p - q_m) / (2 * h) / cycle, atol=1e-6)
        np.testing.assert_allclose(qdd, (qd_p - qd_m) / (2 * h) / cycle, rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(gait.pose(phase + 1.0, cycle)[0], q, atol=1e-12)
    # the rate scales with the cadence
    np.testing.assert_allclose(gait.pose(0.3, cycle)[1], gait.pose(0.3, 1.0)[1] / cycle, rtol=1e-12)


# -- voluntary effort and impairments -------------------------------------------------------------


def test_effort_scales_the_torque_linearly(path, gait):
    full, half = patient(path, effort=1.0), patient(path, effort=0.5)
    for k, t, q, qd in states(gait):
        tau = full.torque(k, t, q, qd)
        np.testing.assert_allclose(half.torque(k, t, q, qd), 0.5 * tau, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(tau)) > 1.0  # a real torque, not 0 = 0.5 · 0


@pytest.mark.parametrize("damping", [0.0, 2.0])
def test_zero_effort_is_passive(path, gait, damping):
    """0 % effort, no impairment: exactly −b q̇ (zero without damping), whatever the PD gains."""
    p = patient(path, effort=0.0, pd_stiffness=50.0, pd_damping=5.0, passive_damping=damping)
    for k, t, q, qd in states(gait, 100):
        np.testing.assert_array_equal(p.torque(k, t, q, qd) + damping * qd, np.zeros(2))


def test_passive_damping_adds_to_effort(path, gait):
    base, damped = patient(path, effort=0.7), patient(path, effort=0.7, passive_damping=3.0)
    for k, t, q, qd in states(gait, 50):
        np.testing.assert_allclose(damped.torque(k, t, q, qd) - base.torque(k, t, q, qd), -3.0 * qd, atol=1e-12)


@pytest.mark.parametrize("joint", [0, 1])
def test_flexion_weakness_scales_only_flexion_torque_of_its_joint(path, gait, joint):
    """Knee flexion is τ2 > 0, hip flexion is τ1 < 0 (conventions): only those are scaled, by 0.3."""
    field = "hip_flexion_strength" if joint == 0 else "knee_flexion_strength"
    flexing = (lambda tau: tau < 0.0) if joint == 0 else (lambda tau: tau > 0.0)
    stiff = {"pd_stiffness": 300.0, "pd_damping": 5.0}  # a strong PD so both torque signs occur at both joints
    ref, weak = patient(path, effort=1.0, **stiff), patient(path, effort=1.0, **stiff, **{field: 0.3})
    n_flex = n_other = 0
    for k, t, q, qd in states(gait):
        tau, tau_w = ref.torque(k, t, q, qd), weak.torque(k, t, q, qd)
        assert tau_w[1 - joint] == tau[1 - joint]
        if flexing(tau[joint]):
            n_flex += 1
            assert tau_w[joint] == pytest.approx(0.3 * tau[joint], rel=1e-12)
        else:
            n_other += 1
            assert tau_w[joint] == tau[joint]
    assert n_flex > 20 and n_other > 20  # both signs occur over the cycle


def test_spasticity_resists_only_above_the_threshold_and_opposes_motion(path):
    """τ_j = −s_j (|q̇_j| − q̇_th) sign(q̇_j) above the threshold, nothing below it."""
    s, threshold = (2.0, 3.0), 0.5
    p = patient(path, spasticity=s, spasticity_threshold=threshold)
    q = np.array([math.pi, 0.4])
    for w1 in np.linspace(-3.0, 3.0, 25):
        for w2 in np.linspace(-3.0, 3.0, 25):
            qd = np.array([w1, w2])
            tau = p.torque(0, 0.37, q, qd)
            for j in range(2):
                excess = abs(qd[j]) - threshold
                if excess <= 0.0:
                    assert tau[j] == 0.0
                else:
                    assert tau[j] * qd[j] < 0.0
                    assert abs(tau[j]) == pytest.approx(s[j] * excess, rel=1e-12)


def test_spasticity_adds_to_voluntary_torque(path, gait):
    ref, spastic = patient(path, effort=0.8), patient(path, effort=0.8, spasticity=(1.5, 4.0), spasticity_threshold=1.0)
    for k, t, q, qd in states(gait, 100):
        expected = -np.array([1.5, 4.0]) * np.maximum(np.abs(qd) - 1.0, 0.0) * np.sign(qd)
        np.testing.assert_allclose(spastic.torque(k, t, q, qd) - ref.torque(k, t, q, qd), expected, atol=1e-12)


def test_negative_spasticity_raises():
    with pytest.raises(ValidationError, match="spasticity"):
        PatientModel(spasticity=(-1.0, 0.0))


@pytest.mark.parametrize("frequency", [3.3, 7.0])
def test_tremor_frequency_and_amplitude(path, frequency):
    p = patient(path, tremor_amplitude=2.5, tremor_frequency=frequency)
    n = 10_000  # 10 s at 1 kHz: 0.1 Hz bins, both frequencies on a bin
    q, qd = np.array([math.pi, 0.3]), np.zeros(2)
    tau = np.array([p.torque(k, k * T, q, qd) for k in range(n)])
    freqs = np.fft.rfftfreq(n, T)
    for j in range(2):
        spectrum = np.abs(np.fft.rfft(tau[:, j])) * 2.0 / n
        peak = int(np.argmax(spectrum))
        assert freqs[peak] == pytest.approx(frequency)
        assert spectrum[peak] == pytest.approx(2.5, rel=1e-3)
        assert np.max(np.delete(spectrum, peak)) < 0.01  # a pure sinusoid
        assert np.max(np.abs(tau[:, j])) == pytest.approx(2.5, rel=1e-3)


# -- noise and sensors ------------------------------------------------------------------------


def test_torque_noise_is_reproducible_from_the_seed(path):
    q, qd = np.array([math.pi, 0.3]), np.zeros(2)
    samples = [0, 3, 4095, 4096, 5000, 123_456]
    a, b = patient(path, torque_noise=1.5, seed=11), patient(path, torque_noise=1.5, seed=11)
    other = patient(path, torque_noise=1.5, seed=12)
    for k in samples:
        np.testing.assert_array_equal(a.torque(k, k * T, q, qd), b.torque(k, k * T, q, qd))
        assert not np.array_equal(a.torque(k, k * T, q, qd), other.torque(k, k * T, q, qd))
    # Independent of call order (sample 5000 before sample 3) and of how many blocks were touched.
    c, d = patient(path, torque_noise=1.5, seed=11), patient(path, torque_noise=1.5, seed=11)
    first = c.torque(5000, 5.0, q, qd)
    early = c.torque(3, 0.003, q, qd)
    for k in range(0, 20 * 4096, 4096):
        c.torque(k, 0.0, q, qd)
    np.testing.assert_array_equal(early, d.torque(3, 0.003, q, qd))
    np.testing.assert_array_equal(first, d.torque(5000, 5.0, q, qd))
    np.testing.assert_array_equal(c.torque(5000, 5.0, q, qd), first)
    # Held per control sample: it depends on the sample index only, not on time or state.
    np.testing.assert_array_equal(a.torque(42, 0.0, q, qd), a.torque(42, 9.9, q + 0.2, qd))


def test_torque_noise_statistics(path):
    p = patient(path, torque_noise=1.5, seed=3)
    q, qd = np.array([math.pi, 0.3]), np.zeros(2)
    tau = np.array([p.torque(k, k * T, q, qd) for k in range(20_000)])
    np.testing.assert_allclose(np.std(tau, axis=0), 1.5, rtol=0.03)
    np.testing.assert_allclose(np.mean(tau, axis=0), 0.0, atol=4 * 1.5 / math.sqrt(20_000))
    assert abs(np.corrcoef(tau[:, 0], tau[:, 1])[0, 1]) < 0.05
    assert abs(np.corrcoef(tau[1:, 0], tau[:-1, 0])[0, 1]) < 0.05  # white from sample to sample


def test_sensor_noise_std_and_reproducibility(path):
    sigma = 0.01
    p = patient(path, sensor_noise=sigma, seed=5)
    q = np.array([math.pi - 0.2, 0.5])
    err = np.array([p.measure(k, q) - q for k in range(20_000)])
    np.testing.assert_allclose(np.std(err, axis=0), sigma, rtol=0.03)
    np.testing.assert_allclose(np.mean(err, axis=0), 0.0, atol=4 * sigma / math.sqrt(20_000))
    again = patient(path, sensor_noise=sigma, seed=5)
    np.testing.assert_array_equal(again.measure(777, q), p.measure(777, q))
    assert not np.array_equal(patient(path, sensor_noise=sigma, seed=6).measure(777, q), p.measure(777, q))
    # The torque noise and the sensor noise are separate streams of the same seed.
    both = patient(path, sensor_noise=sigma, torque_noise=1.0, seed=5)
    tau = np.array([both.torque(k, 0.0, q, np.zeros(2)) for k in range(2000)])
    assert abs(np.corrcoef(tau[:, 0], err[:2000, 0])[0, 1]) < 0.1


def test_ideal_sensor_reports_the_true_angles(path):
    p = patient(path)
    q = np.array([2.9876543210, 0.123456789])
    np.testing.assert_array_equal(p.measure(10, q), q)


@pytest.mark.parametrize("counts", [4096, 2**14])
@pytest.mark.parametrize("sigma", [0.0, 0.002])
def test_quantization_to_the_encoder_resolution(path, counts, sigma):
    res = 2 * math.pi / counts
    p = patient(path, encoder_counts=counts, sensor_noise=sigma, seed=2)
    rng = np.random.default_rng(0)
    for k in range(500):
        q = np.array([rng.uniform(-math.pi, 2 * math.pi), rng.uniform(0.0, 2.0)])
        m = p.measure(k, q)
        np.testing.assert_allclose(m / res, np.round(m / res), atol=1e-9)
        if sigma == 0.0:
            assert np.all(np.abs(m - q) <= res / 2 * (1 + 1e-9))
    # below one count apart, the same reading
    q = np.array([100.25 * res, 7.1 * res])
    if sigma == 0.0:
        np.testing.assert_array_equal(p.measure(0, q), p.measure(0, q + 0.2 * res))


# -- validation -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("effort", 1.5),
        ("effort", -0.1),
        ("effort", math.nan),
        ("effort", math.inf),
        ("passive_damping", -1.0),
        ("torque_noise", -0.5),
        ("sensor_noise", -0.01),
        ("tremor_amplitude", -1.0),
        ("tremor_frequency", 0.0),
        ("spasticity_threshold", -0.2),
        ("knee_flexion_strength", 1.2),
        ("hip_flexion_strength", -0.1),
        ("pd_stiffness", math.nan),
        ("cycle_time", math.nan),
        ("cycle_time", 0.0),
        ("encoder_counts", 10),
        ("encoder_counts", 4096.5),
        ("seed", -1),
        ("spasticity", (math.nan, 0.0)),
        ("walking_speed", 1.0),  # unknown field
    ],
)
def test_patient_model_validation_names_the_field(field, value):
    with pytest.raises(ValidationError) as exc:
        PatientModel(**{field: value})
    assert field in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_patient_model_is_frozen():
    m = PatientModel()
    with pytest.raises(ValidationError):
        m.effort = 0.5  # type: ignore[misc]


def test_default_patient_is_passive_table_1():
    m = PatientModel()
    assert m.effort == 0.0 and m.passive_damping == 0.0 and m.torque_noise == 0.0 and m.tremor_amplitude == 0.0
    assert m.leg_params() == LegParams()


# -- gait clock -------------------------------------------------------------------------------


def test_phase_oscillator_advances_one_over_cycle_time_per_second(path):
    p = SimulatedPatient(PatientModel(entrainment=0.0), path, default_cycle_time=2.0, start_phase=0.1)
    assert p.cycle_time == 2.0  # cycle_time None: the default handed in
    for t in np.linspace(0.0, 7.0, 57):
        assert p.phase(t) == pytest.approx((0.1 + t / 2.0) % 1.0, abs=1e-12)
    own = SimulatedPatient(PatientModel(cycle_time=1.25, entrainment=0.0), path, default_cycle_time=2.0)
    assert own.cycle_time == 1.25
    assert (own.phase(0.5) - own.phase(0.0)) % 1.0 == pytest.approx(0.4, abs=1e-12)


def test_patient_torque_follows_its_own_clock(path):
    """With PD off, the torque is effort · τ_ID at the clock's phase, for the clock's cadence."""
    none = SimulatedPatient(PatientModel(effort=1.0, pd_stiffness=0.0, pd_damping=0.0), path, default_cycle_time=1.6)
    explicit = SimulatedPatient(
        PatientModel(effort=1.0, pd_stiffness=0.0, pd_damping=0.0, cycle_time=1.6), path, default_cycle_time=2.8
    )
    q, qd = np.array([math.pi - 0.1, 0.3]), np.array([0.5, -1.0])
    for k in range(0, 4000, 97):
        t = k * T
        tau = none.torque(k, t, q, qd)
        np.testing.assert_allclose(tau, none.gait.torque(none.phase(t), 1.6), rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(explicit.torque(k, t, q, qd), tau)


# -- anthropometry (de Leva 1996, Table 4, p. 1229) -------------------------------------------


def lumped_shank(length: float, m_shank: float, com: float, gyration: float, extra: list[tuple[float, float]]):
    """Mass, COM from the knee and inertia about it of a shank plus point masses (mass, position)."""
    parts = [(m_shank, com * length)] + extra
    m = sum(mi for mi, _ in parts)
    p = sum(mi * xi for mi, xi in parts) / m
    inertia = m_shank * (gyration * length) ** 2 + sum(mi * (xi - p) ** 2 for mi, xi in parts)
    return m, p, inertia


def test_male_de_leva_table_4():
    lp = Anthropometry(body_mass=70.0, height=1.741, sex="male").leg_params()
    # thigh: 422.2 mm, 14.16 %, COM 40.95 % from the hip, sagittal radius of gyration 32.9 %
    assert lp.thigh_length == pytest.approx(0.4222, rel=1e-12)
    assert lp.thigh_mass == pytest.approx(9.912, rel=1e-12)
    assert lp.thigh_com_along == pytest.approx(0.4095 * 0.4222, rel=1e-12)
    assert lp.thigh_inertia == pytest.approx(9.912 * (0.329 * 0.4222) ** 2, rel=1e-12)
    # shank: 434.0 mm, 4.33 %, COM 44.59 %, gyration 25.5 %; foot 1.37 % at the ankle
    m_shank, m_foot = 0.0433 * 70.0, 0.0137 * 70.0
    m2 = m_shank + m_foot
    p2 = (m_shank * 0.4459 * 0.434 + m_foot * 0.434) / m2
    i2 = m_shank * (0.255 * 0.434) ** 2 + m_shank * (0.4459 * 0.434 - p2) ** 2 + m_foot * (0.434 - p2) ** 2
    assert lp.shank_length == pytest.approx(0.4340, rel=1e-12)
    assert lp.shank_mass == pytest.approx(3.99, rel=1e-12)
    assert lp.shank_com_along == pytest.approx(p2, rel=1e-12)
    assert lp.shank_inertia == pytest.approx(i2, rel=1e-12)
    assert p2 == pytest.approx(0.2513, abs=1e-4)  # the foot pulls the COM distally (0.1935 m without it)
    assert lp.thigh_com_perp == 0.0 and lp.shank_com_perp == 0.0
    assert lp.gravity == 9.81


def test_female_de_leva_table_4():
    lp = Anthropometry(body_mass=60.0, height=1.735, sex="female").leg_params()
    l1, l2 = 0.3685, 0.4323  # of 1735 mm stature
    assert lp.thigh_length == pytest.approx(l1, rel=1e-12)
    assert lp.thigh_mass == pytest.approx(0.1478 * 60.0, rel=1e-12)
    assert lp.thigh_com_along == pytest.approx(0.3612 * l1, rel=1e-12)
    assert lp.thigh_inertia == pytest.approx(0.1478 * 60.0 * (0.369 * l1) ** 2, rel=1e-12)
    m2, p2, i2 = lumped_shank(l2, 0.0481 * 60.0, 0.4416, 0.271, [(0.0129 * 60.0, l2)])
    assert lp.shank_length == pytest.approx(l2, rel=1e-12)
    assert lp.shank_mass == pytest.approx(m2, rel=1e-12)
    assert lp.shank_com_along == pytest.approx(p2, rel=1e-12)
    assert lp.shank_inertia == pytest.approx(i2, rel=1e-12)


@pytest.mark.parametrize("sex", ["male", "female"])
def test_anthropometry_scales_with_height_and_mass(sex):
    a = Anthropometry(body_mass=70.0, height=1.70, sex=sex).leg_params()
    b = Anthropometry(body_mass=91.0, height=1.90, sex=sex).leg_params()
    h, m = 1.90 / 1.70, 91.0 / 70.0
    for name, factor in [
        ("thigh_length", h), ("shank_length", h), ("thigh_com_along", h), ("shank_com_along", h),
        ("thigh_mass", m), ("shank_mass", m), ("thigh_inertia", m * h * h), ("shank_inertia", m * h * h),
    ]:  # fmt: skip
        assert getattr(b, name) == pytest.approx(factor * getattr(a, name), rel=1e-12), name


def test_exoskeleton_masses_add_at_the_given_fraction():
    body = Anthropometry(body_mass=70.0, height=1.741, sex="male")
    bare = body.leg_params()
    exo = Anthropometry(body_mass=70.0, height=1.741, sex="male", exo_thigh_mass=3.0, exo_shank_mass=2.0,
                        exo_com_fraction=0.4).leg_params()  # fmt: skip
    l1, l2 = 0.4222, 0.4340
    m1, p1, i1 = lumped_shank(l1, 0.1416 * 70.0, 0.4095, 0.329, [(3.0, 0.4 * l1)])
    m2, p2, i2 = lumped_shank(l2, 0.0433 * 70.0, 0.4459, 0.255, [(0.0137 * 70.0, l2), (2.0, 0.4 * l2)])
    assert (exo.thigh_length, exo.shank_length) == (bare.thigh_length, bare.shank_length)
    assert exo.thigh_mass == pytest.approx(bare.thigh_mass + 3.0, rel=1e-12)
    assert exo.shank_mass == pytest.approx(bare.shank_mass + 2.0, rel=1e-12)
    for got, want in [(exo.thigh_mass, m1), (exo.thigh_com_along, p1), (exo.thigh_inertia, i1),
                      (exo.shank_mass, m2), (exo.shank_com_along, p2), (exo.shank_inertia, i2)]:  # fmt: skip
        assert got == pytest.approx(want, rel=1e-12)
    # zero exoskeleton mass at any fraction is the bare body
    assert Anthropometry(body_mass=70.0, height=1.741, exo_com_fraction=0.9).leg_params() == bare


@pytest.mark.parametrize(
    ("field", "value"),
    [("body_mass", 10.0), ("height", math.nan), ("sex", "other"), ("exo_thigh_mass", -1.0), ("exo_com_fraction", 1.0)],
)
def test_anthropometry_validation_names_the_field(field, value):
    with pytest.raises(ValidationError, match=field):
        Anthropometry(**{field: value})


def test_patient_model_uses_its_anthropometry():
    body = Anthropometry(body_mass=82.0, height=1.80, sex="female")
    assert PatientModel(anthropometry=body).leg_params() == body.leg_params()


def test_every_patient_passes_the_one_signature_of_the_compiled_torque_entry(path, monkeypatch):
    """The torque is computed through the compiled entry of one signature (``jit.entry_point``), which unboxes
    its arguments unchecked: patients passive or walking, weak, spastic, trembling, noisy, of another cycle
    must all build arguments of exactly those types, and give the dispatcher's own result."""
    seen = set()
    real = patient_module._patient_torque_entry

    def spy(args):
        seen.add(signature_of(args))
        got = real(args)(*args)
        assert got == patient_module.patient_torque(*args)  # the entry computes what the dispatcher does
        return real(args)

    monkeypatch.setattr(patient_module, "_patient_torque_entry", spy)
    kinds = [
        {}, {"effort": 0.6}, {"effort": 0.5, "knee_flexion_strength": 0.3, "hip_flexion_strength": 0.5},
        {"spasticity": (2.0, 3.0)}, {"tremor_amplitude": 1.0}, {"torque_noise": 0.5, "effort": 0.2},
        {"passive_damping": 1.0, "cycle_time": 1.6},
    ]  # fmt: skip
    q, qd = np.radians([170.0, 25.0]), np.array([0.3, -0.5])
    for settings in kinds:
        sim = patient(path, **settings)
        for k in range(3):
            sim.torque(k, k * T, q, qd)
    assert len(seen) == 1, seen


# -- entrainment ------------------------------------------------------------------------------


def _walk_the_leg_at(p: SimulatedPatient, cadence: float, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Move the leg along the desired gait at ``cadence`` [cycles/s] from phase 0 (the leg prescribed, not
    simulated) and advance the patient's clock each period: (leg phase, clock phase) per sample, unwrapped."""
    n = round(seconds / T)
    leg, clock = np.empty(n), np.empty(n)
    run = 0.0
    for k in range(n):
        phase = (cadence * k * T) % 1.0
        q, _, _ = p.gait.pose(phase, 1.0 / cadence)
        leg[k] = cadence * k * T
        before = p.phase(k * T)
        advance_clock(0, T, float(q[0]), float(q[1]), p.arrays)
        run += (p.phase((k + 1) * T) - before + 0.5) % 1.0 - 0.5
        clock[k] = run
    return leg, clock


@pytest.mark.parametrize("gain", [0.5, 1.0, 2.0])
def test_an_entrained_clock_locks_to_the_leg_with_the_lag_the_law_gives(path, gain):
    """φ̇ = 1/T + K_e e locks where the leg's cadence f is within 0.25 K_e of 1/T, with e = (f − 1/T) / K_e."""
    p = SimulatedPatient(PatientModel(effort=1.0, entrainment=gain), path, default_cycle_time=CYCLE)
    f = 1.0 / CYCLE + 0.1 * gain  # 0.4 of the locking range away from the patient's own cadence
    p.set_phase(0.0, 0.0)
    leg, clock = _walk_the_leg_at(p, f, 12.0)
    late = slice(len(leg) // 2, None)
    lag = leg[late] - clock[late]
    # Locked: over the last 6 s (3–5 cycles) the clock gains on its own cadence what the leg does, within 0.01 cycle.
    assert np.ptp(lag) < 0.01, "locked: the clock runs at the leg's cadence"
    assert np.mean(lag) == pytest.approx((f - 1.0 / CYCLE) / gain, abs=0.01)


def test_a_free_clock_keeps_its_own_cadence_and_a_leg_too_fast_slips_an_entrained_one(path):
    free = SimulatedPatient(PatientModel(effort=1.0, entrainment=0.0), path, default_cycle_time=CYCLE)
    leg, clock = _walk_the_leg_at(free, 0.6, 6.0)
    assert clock[-1] == pytest.approx(6.0 / CYCLE, abs=2e-3), "K_e = 0: φ = φ_0 + t / T whatever the leg does"
    weak = SimulatedPatient(PatientModel(effort=1.0, entrainment=0.5), path, default_cycle_time=CYCLE)
    leg, clock = _walk_the_leg_at(weak, 1.0 / CYCLE + 0.5, 12.0)  # 4 × the locking range 0.25 K_e away
    assert leg[-1] - clock[-1] > 3.0, "beyond the locking range the clock slips whole cycles"


def test_entrainment_is_validated_and_zero_reproduces_the_free_clock(path):
    with pytest.raises(ValidationError, match="entrainment"):
        PatientModel(entrainment=patient_module.MAX_ENTRAINMENT * 1.01)
    with pytest.raises(ValidationError, match="entrainment"):
        PatientModel(entrainment=-0.1)
    free = SimulatedPatient(PatientModel(effort=1.0, entrainment=0.0), path, default_cycle_time=CYCLE)
    free.set_phase(0.3, 1.0)
    assert free.phase(1.0) == pytest.approx(0.3, abs=1e-12)
    assert free.phase(2.0) == pytest.approx(0.3 + 1.0 / CYCLE, abs=1e-12)
