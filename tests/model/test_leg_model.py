"""Physics tests of ``exoffc_core.model.leg_model`` against an independent Lagrangian derivation.

The reference dynamics are derived here from first principles with sympy (COM positions from
``LegParams``, T and U, then M = ∂²T/∂q̇², C in Christoffel form and G = ∂U/∂q), following only
docs/formulation.md §Conventions. Nothing below calls the functions under test to build an expected
value; they are only ever compared with the sympy model, finite differences or an integrator.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from exoffc_core.model import leg_model
from exoffc_core.model.leg_model import LegModel, LegParams

REL_TOL = 1e-10

PARAM_FIELDS = (
    "thigh_length",
    "shank_length",
    "thigh_mass",
    "shank_mass",
    "thigh_com_along",
    "shank_com_along",
    "thigh_com_perp",
    "shank_com_perp",
    "thigh_inertia",
    "shank_inertia",
    "gravity",
)
POSITIVE_FIELDS = ("thigh_length", "shank_length", "thigh_mass", "shank_mass", "thigh_inertia", "shank_inertia")

TABLE1_THETA = ("0.86071", "-0.25315", "0.210978", "2.02558", "8.443565", "-2.483402", "-4.882437", "44.261052")
"""docs/formulation.md §Dynamics: the true vector a with Table 1, as printed (the digits matter)."""


def _random_params(seed: int) -> LegParams:
    """A physically plausible leg unlike Table 1 (other masses, COM offsets of both signs, lengths)."""
    rng = np.random.default_rng(seed)
    return LegParams(
        thigh_length=rng.uniform(0.25, 0.7),
        shank_length=rng.uniform(0.2, 0.6),
        thigh_mass=rng.uniform(2.0, 25.0),
        shank_mass=rng.uniform(1.0, 12.0),
        thigh_com_along=rng.uniform(-0.1, 0.4),
        shank_com_along=rng.uniform(-0.1, 0.4),
        thigh_com_perp=rng.uniform(-0.1, 0.1),
        shank_com_perp=rng.uniform(-0.1, 0.1),
        thigh_inertia=rng.uniform(0.01, 0.5),
        shank_inertia=rng.uniform(0.01, 0.3),
        gravity=rng.uniform(1.0, 20.0),
    )


PARAM_SETS = (LegParams(), _random_params(1), _random_params(2), _random_params(3))
PARAM_IDS = ("table1", "random1", "random2", "random3")


# ---------------------------------------------------------------------------------------------
# Independent sympy reference
# ---------------------------------------------------------------------------------------------


def _direction(angle: sp.Expr) -> sp.Matrix:
    """Unit vector at clockwise angle ``angle`` from +y: (sin θ, cos θ)."""
    return sp.Matrix([sp.sin(angle), sp.cos(angle)])


@functools.lru_cache(maxsize=1)
def _reference():
    """Lambdified (M, C, G, U) from the Lagrangian; arguments (q1, q2, qd1, qd2, *physical)."""
    q1, q2, qd1, qd2 = sp.symbols("q1 q2 qd1 qd2", real=True)
    l1, m1, m2, p1, p2, c1, c2, i1, i2, g = sp.symbols("l1 m1 m2 p1 p2 c1 c2 I1 I2 g", real=True)
    q = [q1, q2]
    qd = sp.Matrix([qd1, qd2])

    z1, z2 = sp.atan2(c1, p1), sp.atan2(c2, p2)
    lc1, lc2 = sp.sqrt(p1**2 + c1**2), sp.sqrt(p2**2 + c2**2)
    knee = l1 * _direction(q1)
    com1 = lc1 * _direction(q1 - z1)
    com2 = knee + lc2 * _direction(q1 + q2 - z2)

    def velocity(pos: sp.Matrix) -> sp.Matrix:
        return pos.jacobian(q) * qd

    v1, v2 = velocity(com1), velocity(com2)
    kinetic = (
        sp.Rational(1, 2) * m1 * v1.dot(v1)
        + sp.Rational(1, 2) * m2 * v2.dot(v2)
        + sp.Rational(1, 2) * i1 * qd1**2
        + sp.Rational(1, 2) * i2 * (qd1 + qd2) ** 2
    )
    potential = m1 * g * com1[1] + m2 * g * com2[1]

    mass = sp.hessian(kinetic, (qd1, qd2)).applyfunc(sp.simplify)
    coriolis = sp.zeros(2, 2)
    for k in range(2):
        for j in range(2):
            coriolis[k, j] = sum(
                sp.Rational(1, 2)
                * (sp.diff(mass[k, j], q[i]) + sp.diff(mass[k, i], q[j]) - sp.diff(mass[i, j], q[k]))
                * qd[i]
                for i in range(2)
            )
    gravity = sp.Matrix([sp.diff(potential, qi) for qi in q])

    args = (q1, q2, qd1, qd2, l1, m1, m2, p1, p2, c1, c2, i1, i2, g)
    exprs = (mass.tolist(), coriolis.tolist(), list(gravity), potential)
    return tuple(sp.lambdify(args, expr, modules="math") for expr in exprs)


def _physical(p: LegParams) -> tuple[float, ...]:
    return (
        p.thigh_length,
        p.thigh_mass,
        p.shank_mass,
        p.thigh_com_along,
        p.shank_com_along,
        p.thigh_com_perp,
        p.shank_com_perp,
        p.thigh_inertia,
        p.shank_inertia,
        p.gravity,
    )


def ref_mass(p: LegParams, q: np.ndarray) -> np.ndarray:
    return np.array(_reference()[0](q[0], q[1], 0.0, 0.0, *_physical(p)), dtype=float)


def ref_coriolis(p: LegParams, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    return np.array(_reference()[1](q[0], q[1], qd[0], qd[1], *_physical(p)), dtype=float)


def ref_gravity(p: LegParams, q: np.ndarray) -> np.ndarray:
    return np.array(_reference()[2](q[0], q[1], 0.0, 0.0, *_physical(p)), dtype=float).reshape(2)


def ref_potential(p: LegParams, q: np.ndarray) -> float:
    return float(_reference()[3](q[0], q[1], 0.0, 0.0, *_physical(p)))


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------


def assert_rel_close(actual, expected, scale: float, rel: float = REL_TOL) -> None:
    """max |actual − expected| ≤ rel · scale (scale: the magnitude of the quantity compared)."""
    err = float(np.max(np.abs(np.asarray(actual, dtype=float) - np.asarray(expected, dtype=float))))
    assert err <= rel * scale, f"error {err:.3e} > {rel:.1e} × scale {scale:.3e}"


def _mass_scale(p: LegParams, q: np.ndarray) -> float:
    return float(np.abs(ref_mass(p, q)).max())


def _gravity_scale(p: LegParams) -> float:
    """Largest possible gravity torque: g Σ m_i × (distance of COM_i from the hip)."""
    lc1 = math.hypot(p.thigh_com_along, p.thigh_com_perp)
    lc2 = math.hypot(p.shank_com_along, p.shank_com_perp)
    return p.gravity * (p.thigh_mass * lc1 + p.shank_mass * (p.thigh_length + lc2))


def _samples(seed: int, n: int = 50, qd_max: float = 6.0):
    """n seeded random (q, q̇, q̈) triples; q over whole turns, q̇, q̈ bounded."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 2)
        qd = rng.uniform(-qd_max, qd_max, 2)
        qdd = rng.uniform(-30.0, 30.0, 2)
        yield q, qd, qdd


angle = st.floats(-2 * np.pi, 2 * np.pi, allow_nan=False, allow_infinity=False)
rate = st.floats(-8.0, 8.0, allow_nan=False, allow_infinity=False)
params_index = st.integers(0, len(PARAM_SETS) - 1)
SAMPLES = settings(max_examples=50, deadline=None, derandomize=True, database=None)


# ---------------------------------------------------------------------------------------------
# M, C, G against the Lagrangian
# ---------------------------------------------------------------------------------------------


def test_sympy_reference_is_nontrivial():
    """Guard the reference itself: the COM offsets really enter M, and gravity is not zero."""
    p = LegParams()
    q = np.array([2.0, 0.7])
    m = ref_mass(p, q)
    # Point masses on the axis would give M12 = I2 + m2 (lc2² + l1 p2 cos q2) with no sin q2 term.
    no_perp = p.model_copy(update={"shank_com_perp": 0.0})
    assert abs(m[0, 1] - ref_mass(no_perp, q)[0, 1]) > 1e-3
    assert np.abs(ref_gravity(p, q)).max() > 1.0


@SAMPLES
@given(q1=angle, q2=angle, k=params_index)
def test_mass_matrix_matches_lagrangian(q1, q2, k):
    p = PARAM_SETS[k]
    q = np.array([q1, q2])
    expected = ref_mass(p, q)
    assert_rel_close(LegModel(p).mass_matrix(q), expected, scale=np.abs(expected).max())


@SAMPLES
@given(q1=angle, q2=angle, qd1=rate, qd2=rate, k=params_index)
def test_coriolis_matrix_matches_christoffel_form(q1, q2, qd1, qd2, k):
    p = PARAM_SETS[k]
    q, qd = np.array([q1, q2]), np.array([qd1, qd2])
    expected = ref_coriolis(p, q, qd)
    scale = _mass_scale(p, q) * max(np.abs(qd).max(), 1e-3)
    assert_rel_close(LegModel(p).coriolis_matrix(q, qd), expected, scale=scale)


@SAMPLES
@given(q1=angle, q2=angle, k=params_index)
def test_gravity_matches_potential_gradient(q1, q2, k):
    p = PARAM_SETS[k]
    q = np.array([q1, q2])
    assert_rel_close(LegModel(p).gravity(q), ref_gravity(p, q), scale=_gravity_scale(p))


@pytest.mark.parametrize("p", PARAM_SETS, ids=PARAM_IDS)
def test_potential_energy_matches_lagrangian_up_to_constant(p):
    model = LegModel(p)
    offsets = [model.potential_energy(q) - ref_potential(p, q) for q, _, _ in _samples(11)]
    scale = _gravity_scale(p)
    assert_rel_close(offsets, offsets[0], scale=scale)
    # The documented zero of U: both COMs at hip height (y = 0), so the constant itself is 0.
    assert abs(offsets[0]) <= REL_TOL * scale
    # The model's U varies: it is not a constant that trivially passes the check above.
    values = [model.potential_energy(q) for q, _, _ in _samples(11)]
    assert np.ptp(values) > 0.5 * scale


def test_hanging_leg_gravity_signs():
    """Straight leg hanging down: G = 0 with COMs on the link axes; a shank COM behind the knee tilts it.

    c2 = −0.05 puts the shank COM 5 cm behind the shank axis (x < 0). Its weight then turns the
    shank anticlockwise (negative q), so the generalised force −G2 = −m2 g |c2| < 0, G2 > 0.
    """
    q_down = np.array([np.pi, 0.0])
    on_axis = LegParams(thigh_com_perp=0.0, shank_com_perp=0.0)
    assert np.abs(LegModel(on_axis).gravity(q_down)).max() < 1e-12
    behind = LegParams(thigh_com_perp=0.0, shank_com_perp=-0.05)
    g = LegModel(behind).gravity(q_down)
    assert g[1] == pytest.approx(0.05 * behind.shank_mass * behind.gravity, rel=1e-12)
    assert g[0] == pytest.approx(g[1], rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Parameter vector
# ---------------------------------------------------------------------------------------------


def test_theta_table1_matches_formulation():
    theta = LegModel().theta
    assert theta.shape == (leg_model.N_PARAMS,)
    for value, stated in zip(theta, TABLE1_THETA):
        digits = len(stated.split(".")[1])
        assert round(float(value), digits) == float(stated), (value, stated)


@pytest.mark.parametrize("p", PARAM_SETS, ids=PARAM_IDS)
def test_theta_definition_from_physical_parameters(p):
    """a of docs/formulation.md written out here from lc_i, z_i (not from p_i, c_i directly)."""
    m1, m2, g, l1 = p.thigh_mass, p.shank_mass, p.gravity, p.thigh_length
    lc1, z1 = math.hypot(p.thigh_com_along, p.thigh_com_perp), math.atan2(p.thigh_com_perp, p.thigh_com_along)
    lc2, z2 = math.hypot(p.shank_com_along, p.shank_com_perp), math.atan2(p.shank_com_perp, p.shank_com_along)
    i1, i2 = p.thigh_inertia, p.shank_inertia
    expected = [
        m2 * lc2 * math.cos(z2),
        m2 * lc2 * math.sin(z2),
        i2 + m2 * lc2**2,
        i1 + i2 + m1 * lc1**2 + m2 * lc2**2 + m2 * l1**2,
        m2 * g * lc2 * math.cos(z2),
        m2 * g * lc2 * math.sin(z2),
        m1 * g * lc1 * math.sin(z1),
        m2 * g * l1 + m1 * g * lc1 * math.cos(z1),
    ]
    np.testing.assert_allclose(LegModel(p).theta, expected, rtol=1e-12, atol=1e-14)


def test_theta_is_read_only():
    model = LegModel()
    before = model.theta.copy()
    assert not model.theta.flags.writeable
    with pytest.raises(ValueError):
        model.theta[0] = 123.0
    with pytest.raises(ValueError):
        model.theta += 1.0
    np.testing.assert_array_equal(model.theta, before)


# ---------------------------------------------------------------------------------------------
# Structural properties
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("p", PARAM_SETS, ids=PARAM_IDS)
def test_mass_matrix_symmetric_positive_definite(p):
    model = LegModel(p)
    for q, _, _ in _samples(21):
        m = model.mass_matrix(q)
        assert m.shape == (2, 2)
        assert m[0, 1] == m[1, 0]
        eig = np.linalg.eigvalsh(m)
        assert eig.min() > 0.0, (q, eig)


@pytest.mark.parametrize("p", PARAM_SETS, ids=PARAM_IDS)
def test_mdot_minus_2c_is_skew(p):
    model = LegModel(p)
    eps = 1e-6
    for q, qd, _ in _samples(31):
        mdot = (model.mass_matrix(q + eps * qd) - model.mass_matrix(q - eps * qd)) / (2 * eps)
        c = model.coriolis_matrix(q, qd)
        n = mdot - 2.0 * c
        sym = 0.5 * (n + n.T)
        assert np.abs(sym).max() <= 1e-6 * np.abs(c).max(), (q, qd, sym)
        # q̇ᵀ (Ṁ − 2C) q̇ = 0 is the energy statement behind it.
        assert abs(qd @ n @ qd) <= 1e-6 * np.abs(c).max() * (qd @ qd)


@pytest.mark.parametrize("p", PARAM_SETS, ids=PARAM_IDS)
def test_regressor_times_theta_is_inverse_dynamics(p):
    model = LegModel(p)
    for q, qd, qdd in _samples(41):
        tau = model.inverse_dynamics(q, qd, qdd)
        w = leg_model.regressor(model.l1, q, qd, qd, qdd)
        assert w.shape == (2, leg_model.N_PARAMS)
        scale = np.abs(tau).max() + _gravity_scale(p)
        assert_rel_close(w @ model.theta, tau, scale=scale)
        assert_rel_close(model.regressor(q, qd, qdd) @ model.theta, tau, scale=scale)


@pytest.mark.parametrize("p", PARAM_SETS, ids=PARAM_IDS)
def test_regressor_with_reference_rates_matches_lagrangian(p):
    """W(q, q̇, q̇_r, q̈_r) a = M q̈_r + C(q, q̇) q̇_r + G, M, C, G from sympy."""
    model = LegModel(p)
    rng = np.random.default_rng(51)
    for q, qd, qdd_ref in _samples(52):
        qd_ref = rng.uniform(-6.0, 6.0, 2)
        expected = ref_mass(p, q) @ qdd_ref + ref_coriolis(p, q, qd) @ qd_ref + ref_gravity(p, q)
        w = leg_model.regressor(model.l1, q, qd, qd_ref, qdd_ref)
        scale = np.abs(expected).max() + _gravity_scale(p)
        assert_rel_close(w @ model.theta, expected, scale=scale)


@pytest.mark.parametrize("p", PARAM_SETS, ids=PARAM_IDS)
def test_inverse_dynamics_matches_lagrangian(p):
    model = LegModel(p)
    for q, qd, qdd in _samples(61):
        expected = ref_mass(p, q) @ qdd + ref_coriolis(p, q, qd) @ qd + ref_gravity(p, q)
        scale = np.abs(expected).max() + _gravity_scale(p)
        assert_rel_close(model.inverse_dynamics(q, qd, qdd), expected, scale=scale)


@pytest.mark.parametrize("p", PARAM_SETS, ids=PARAM_IDS)
def test_forward_dynamics_inverts_inverse_dynamics(p):
    model = LegModel(p)
    rng = np.random.default_rng(71)
    for q, qd, qdd in _samples(72):
        tau = model.inverse_dynamics(q, qd, qdd)
        assert_rel_close(model.forward_dynamics(q, qd, tau), qdd, scale=np.abs(qdd).max(), rel=1e-9)
        tau2 = rng.uniform(-50.0, 50.0, 2)
        acc = model.forward_dynamics(q, qd, tau2)
        back = model.inverse_dynamics(q, qd, acc)
        assert_rel_close(back, tau2, scale=np.abs(tau2).max() + _gravity_scale(p), rel=1e-9)


# ---------------------------------------------------------------------------------------------
# Energy conservation
# ---------------------------------------------------------------------------------------------

START_STATES = (
    ((np.pi, 0.3), (2.0, -3.0)),
    ((2.4, 1.2), (-1.0, 4.0)),
    ((0.5, 2.0), (3.0, 3.0)),
    ((np.pi + 0.2, 0.05), (0.0, -6.0)),
)


@pytest.mark.parametrize("p", PARAM_SETS[:2], ids=PARAM_IDS[:2])
@pytest.mark.parametrize("q0, qd0", START_STATES)
def test_energy_conserved_without_torque(p, q0, qd0):
    model = LegModel(p)
    zero = np.zeros(2)

    def rhs(_t, x):
        return np.concatenate([x[2:], model.forward_dynamics(x[:2], x[2:], zero)])

    x0 = np.array([*q0, *qd0], dtype=float)
    sol = solve_ivp(rhs, (0.0, 3.0), x0, method="DOP853", rtol=1e-11, atol=1e-12, t_eval=np.linspace(0.0, 3.0, 301))
    assert sol.success
    energy = np.array([model.kinetic_energy(x[:2], x[2:]) + model.potential_energy(x[:2]) for x in sol.y.T])
    kinetic0 = model.kinetic_energy(x0[:2], x0[2:])
    scale = kinetic0 + 2.0 * _gravity_scale(p)
    assert np.abs(energy - energy[0]).max() <= 1e-8 * scale
    # The motion is not trivial: the leg really swings and trades kinetic for potential energy.
    assert np.ptp(sol.y[0]) > 0.1
    assert np.ptp([model.potential_energy(x[:2]) for x in sol.y.T]) > 1e-3 * scale


def test_kinetic_energy_matches_lagrangian():
    for p in PARAM_SETS:
        model = LegModel(p)
        for q, qd, _ in _samples(82, n=20):
            expected = 0.5 * qd @ ref_mass(p, q) @ qd
            assert_rel_close(model.kinetic_energy(q, qd), expected, scale=abs(expected) + 1e-12)


# ---------------------------------------------------------------------------------------------
# LegParams validation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("field", POSITIVE_FIELDS)
@pytest.mark.parametrize("value", [0.0, -1e-9, -1.0])
def test_nonpositive_length_mass_inertia_rejected(field, value):
    with pytest.raises(ValueError) as exc:
        LegParams(**{field: value})
    assert field in str(exc.value)


@pytest.mark.parametrize("field", PARAM_FIELDS)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_nonfinite_rejected(field, value):
    with pytest.raises(ValueError) as exc:
        LegParams(**{field: value})
    assert field in str(exc.value)


@pytest.mark.parametrize("field", ("thigh_com_along", "shank_com_along", "thigh_com_perp", "shank_com_perp"))
@pytest.mark.parametrize("value", [0.0, -0.05])
def test_com_offsets_may_be_zero_or_negative(field, value):
    assert getattr(LegParams(**{field: value}), field) == value


def test_unknown_field_rejected():
    with pytest.raises(ValueError) as exc:
        LegParams(thigh_lenght=0.5)
    assert "thigh_lenght" in str(exc.value)


@pytest.mark.parametrize("field", PARAM_FIELDS)
def test_params_frozen(field):
    p = LegParams()
    before = getattr(p, field)
    with pytest.raises(ValueError):
        setattr(p, field, 0.3)
    assert getattr(p, field) == before


def test_table1_defaults():
    p = LegParams()
    assert (p.thigh_length, p.shank_length) == (0.494, 0.405)
    assert (p.thigh_mass, p.shank_mass) == (9.954, 5.063)
    assert (p.thigh_inertia, p.shank_inertia, p.gravity) == (0.148, 0.052, 9.81)
