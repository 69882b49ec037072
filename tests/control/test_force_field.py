"""Tests of ``exoffc_core.control.force_field`` and ``exoffc_core.control.gains`` (docs/formulation.md §Force field).

The field is checked against Eq. 16–17 written out independently here:

    φ(d) = 1 if |d| ≤ D_t else 0,   K_n = 1 / D_nⁿ (n odd),
    F_total = [φ(d) (K_ft − K_dt v_t),  −K_n dⁿ − K_dn v_n].

The gain sets are checked for their validation rules (one test per rule, the message naming
the offending field), their named presets (the paper's Fig. 5 and Fig. 6–11 values) and the
discrete-time admission check ``check_sampled``.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from exoffc_core.control.force_field import field_energy, force_field
from exoffc_core.control.gains import AdaptationGains, FieldGains, check_sampled
from exoffc_core.errors import GainSetNotAllowed

FLOAT_FIELDS = (
    "tunnel_half_width",
    "tangential_push",
    "tangential_damping",
    "normal_damping",
    "normal_scale",
    "curvature_cap",
)
"""Every float-valued field of FieldGains."""


def _expected_field(d: float, vt: float, vn: float, kft: float, kdt: float, kdn: float, dn: float, dt: float, n: int):
    """Eq. 16–17 with φ and K_n = 1/D_nⁿ, written independently of the package."""
    phi = 1.0 if abs(d) <= dt else 0.0
    kn = 1.0 / dn**n
    return np.array([phi * (kft - kdt * vt), -kn * d**n - kdn * vn])


def _gain_sets() -> list[FieldGains]:
    return [
        FieldGains(),
        FieldGains.paper(),
        FieldGains.paper_fig5(),
        FieldGains(tangential_push=7.0, tangential_damping=30.0, normal_damping=11.0, normal_scale=0.002,
                   normal_exponent=5, tunnel_half_width=0.02),
    ]  # fmt: skip


def _args(g: FieldGains) -> tuple:
    return (g.tangential_push, g.tangential_damping, g.normal_damping, g.normal_scale, g.tunnel_half_width,
            g.normal_exponent)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# The field, Eq. 16–17
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("gains", _gain_sets(), ids=lambda g: f"{g.name}-n{g.normal_exponent}")
def test_force_field_matches_eq16_17(gains):
    rng = np.random.default_rng(11)
    dt = gains.tunnel_half_width
    inside = outside = 0
    for _ in range(400):
        d = rng.uniform(-3 * dt, 3 * dt)
        vt, vn = rng.uniform(-1.0, 1.0, 2)
        got = force_field(d, np.array([vt, vn]), gains)
        want = _expected_field(d, vt, vn, *_args(gains))
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        inside += abs(d) <= dt
        outside += abs(d) > dt
    assert inside > 50 and outside > 50


@pytest.mark.parametrize("gains", _gain_sets(), ids=lambda g: f"{g.name}-n{g.normal_exponent}")
def test_tangential_push_only_inside_the_tunnel(gains):
    dt = gains.tunnel_half_width
    v = np.array([0.01, 0.0])
    push = gains.tangential_push - gains.tangential_damping * 0.01
    for d in (dt, -dt, 0.0, 0.5 * dt):  # |d| = D_t exactly is inside
        assert force_field(d, v, gains)[0] == pytest.approx(push, rel=1e-14, abs=1e-14)
    for d in (math.nextafter(dt, 1.0), -math.nextafter(dt, 1.0), 1.01 * dt, -5 * dt):
        assert force_field(d, v, gains)[0] == 0.0


@pytest.mark.parametrize("gains", _gain_sets(), ids=lambda g: f"{g.name}-n{g.normal_exponent}")
def test_normal_stiffness_is_one_newton_at_normal_scale(gains):
    n, dn = gains.normal_exponent, gains.normal_scale
    assert gains.normal_stiffness == pytest.approx(1.0 / dn**n, rel=1e-12)
    zero = np.zeros(2)
    assert force_field(dn, zero, gains)[1] == pytest.approx(-1.0, rel=1e-12)
    assert force_field(-dn, zero, gains)[1] == pytest.approx(1.0, rel=1e-12)
    assert force_field(0.0, zero, gains)[1] == 0.0
    # The potential of the pull: K_n d^(n+1)/(n+1), and −dU/dd = F_n.
    d, h = 0.7 * dn, 1e-6 * dn
    fd = -(field_energy(d + h, gains) - field_energy(d - h, gains)) / (2 * h)
    assert fd == pytest.approx(force_field(d, zero, gains)[1], rel=1e-6)
    assert field_energy(-d, gains) == pytest.approx(field_energy(d, gains), rel=1e-14) and field_energy(d, gains) > 0


@pytest.mark.parametrize("gains", _gain_sets(), ids=lambda g: f"{g.name}-n{g.normal_exponent}")
def test_normal_force_points_toward_the_path(gains):
    rng = np.random.default_rng(5)
    ds = np.concatenate([rng.uniform(-0.05, 0.05, 200), rng.uniform(-3, 3, 50) * gains.normal_scale])
    for d in ds:
        if d == 0.0:
            continue
        fn = force_field(d, np.array([rng.uniform(-1, 1), 0.0]), gains)[1]
        assert np.sign(fn) == -np.sign(d), (d, fn)


def test_normal_damping_opposes_normal_velocity():
    g = FieldGains()
    for vn in (-0.3, 0.2):
        assert force_field(0.0, np.array([0.0, vn]), g)[1] == pytest.approx(-g.normal_damping * vn, rel=1e-14)


# ---------------------------------------------------------------------------------------------
# FieldGains validation: one test per rule, the message names the field
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("value", [0.0, -0.01])
def test_tunnel_half_width_must_be_positive(value):
    with pytest.raises(ValueError, match="tunnel_half_width"):
        FieldGains(tunnel_half_width=value)


@pytest.mark.parametrize("value", [0.0, -1e-4])
def test_normal_scale_must_be_positive(value):
    with pytest.raises(ValueError, match="normal_scale"):
        FieldGains(normal_scale=value)


@pytest.mark.parametrize("n", [2, 4, 6])
def test_normal_exponent_must_be_odd(n):
    with pytest.raises(ValueError, match="normal_exponent"):
        FieldGains(normal_exponent=n)


@pytest.mark.parametrize("n", [0, -1])
def test_normal_exponent_must_be_at_least_one(n):
    with pytest.raises(ValueError, match="normal_exponent"):
        FieldGains(normal_exponent=n)


def test_odd_exponents_accepted():
    for n in (1, 3, 5, 7):
        assert FieldGains(normal_exponent=n).normal_exponent == n


@pytest.mark.parametrize("value", [0.0, -5.0])
def test_tangential_damping_must_be_positive(value):
    with pytest.raises(ValueError, match="tangential_damping"):
        FieldGains(tangential_damping=value)


def test_tangential_push_must_not_be_negative():
    with pytest.raises(ValueError, match="tangential_push"):
        FieldGains(tangential_push=-1.0)
    assert FieldGains(tangential_push=0.0).free_speed == 0.0


def test_normal_damping_must_not_be_negative():
    with pytest.raises(ValueError, match="normal_damping"):
        FieldGains(normal_damping=-1.0)
    assert FieldGains(normal_damping=0.0).normal_damping == 0.0


@pytest.mark.parametrize("field", FLOAT_FIELDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_float_fields_refused(field, bad):
    with pytest.raises(ValueError, match=field):
        FieldGains(**{field: bad})


@pytest.mark.parametrize("field", ["dead_zone", "error_gate", "freeze_below_assistance"])
def test_non_finite_adaptation_fields_refused(field):
    with pytest.raises(ValueError, match=field):
        AdaptationGains(gain=np.ones(8), **{field: math.nan})


def test_non_finite_adaptation_gain_refused():
    P = np.eye(8)
    P[2, 2] = math.nan
    with pytest.raises(ValueError, match="gain"):
        AdaptationGains(gain=P)


def test_unknown_field_refused():
    with pytest.raises(ValueError, match="tunnel_width"):
        FieldGains(tunnel_width=0.01)
    with pytest.raises(ValueError, match="gain_matrix"):
        AdaptationGains(gain=np.ones(8), gain_matrix=1.0)


# ---------------------------------------------------------------------------------------------
# AdaptationGains validation
# ---------------------------------------------------------------------------------------------


def _spd(seed: int) -> np.ndarray:
    B = np.random.default_rng(seed).normal(size=(8, 8))
    return B @ B.T + 0.5 * np.eye(8)


def test_adaptation_gain_must_be_symmetric():
    P = _spd(1)
    P[0, 3] += 0.1
    with pytest.raises(ValueError, match="gain.*symmetric"):
        AdaptationGains(gain=P)


def test_adaptation_gain_must_be_positive_definite():
    P = _spd(2)
    w, V = np.linalg.eigh(P)
    w[0] = -0.1
    with pytest.raises(ValueError, match="gain.*positive definite"):
        AdaptationGains(gain=V @ np.diag(w) @ V.T)
    with pytest.raises(ValueError, match="positive definite"):
        AdaptationGains(gain=[1, 1, 1, 0, 1, 1, 1, 1])  # semidefinite


@pytest.mark.parametrize("shape", [(7,), (9,), (8, 7), (7, 7)])
def test_adaptation_gain_must_be_8x8(shape):
    with pytest.raises(ValueError, match="gain.*8×8"):
        AdaptationGains(gain=np.ones(shape) if len(shape) == 1 else np.eye(*shape))


@pytest.mark.parametrize("which", ["lower_bound", "upper_bound"])
def test_adaptation_bounds_both_or_neither(which):
    with pytest.raises(ValueError, match="lower_bound and upper_bound"):
        AdaptationGains(gain=np.ones(8), **{which: tuple(np.ones(8))})


def test_adaptation_lower_bound_below_upper():
    lo, hi = -np.ones(8), np.ones(8)
    lo[5] = hi[5]
    with pytest.raises(ValueError, match="lower_bound must be < upper_bound"):
        AdaptationGains(gain=np.ones(8), lower_bound=tuple(lo), upper_bound=tuple(hi))
    lo[5] = 2.0
    with pytest.raises(ValueError, match="lower_bound"):
        AdaptationGains(gain=np.ones(8), lower_bound=tuple(lo), upper_bound=tuple(hi))


def test_a_box_needs_a_diagonal_gain():
    """Clipping to the box is a projection in the P⁻¹ metric only for a diagonal P (issue 16, item 6): a full P with a
    box is refused, naming why; a full P without one, or a diagonal P with one, is accepted."""
    box = {"lower_bound": tuple(-np.ones(8)), "upper_bound": tuple(np.ones(8))}
    with pytest.raises(ValueError, match="box on â .* needs a diagonal gain P"):
        AdaptationGains(gain=_spd(4), **box)
    assert not AdaptationGains(gain=_spd(4)).is_diagonal
    assert AdaptationGains(gain=np.arange(1.0, 9.0), **box).is_diagonal


def test_adaptation_diagonal_shorthand():
    diag = np.arange(1.0, 9.0)
    ad = AdaptationGains(gain=diag)
    np.testing.assert_array_equal(ad.P, np.diag(diag))
    assert ad.is_diagonal
    full = _spd(3)
    ad_full = AdaptationGains(gain=full)
    np.testing.assert_array_equal(ad_full.P, full)
    assert not ad_full.is_diagonal


def test_adaptation_scaled():
    nom = np.array([1.0, 0.3, 0.2, 2.0, 10.0, 3.0, 5.0, 45.0])
    ad = AdaptationGains.scaled(0.03, 10.0, box=3.0)
    np.testing.assert_allclose(np.diag(ad.P), np.concatenate([0.03 * nom[:4] ** 2, 10.0 * nom[4:] ** 2]), rtol=1e-14)
    np.testing.assert_allclose(ad.upper_bound, 3 * nom, rtol=1e-14)
    np.testing.assert_allclose(ad.lower_bound, -3 * nom, rtol=1e-14)
    assert AdaptationGains.scaled(1.0, 1.0).lower_bound is None


# ---------------------------------------------------------------------------------------------
# Frozen sets and replace
# ---------------------------------------------------------------------------------------------


def test_field_gains_frozen():
    g = FieldGains()
    with pytest.raises(ValueError):
        g.tangential_push = 10.0
    assert g.tangential_push == 50.0
    with pytest.raises(ValueError):
        g.adaptation.dead_zone = 0.1


def test_replace_validates_and_copies():
    g = FieldGains()
    with pytest.raises(ValueError, match="normal_exponent"):
        g.replace(normal_exponent=2)
    with pytest.raises(ValueError, match="tunnel_half_width"):
        g.replace(tunnel_half_width=-1.0)
    with pytest.raises(ValueError, match="no_such_field"):
        g.replace(no_such_field=1.0)
    h = g.replace(normal_exponent=3, name="stiff")
    assert (h.normal_exponent, h.name) == (3, "stiff")
    assert (g.normal_exponent, g.name) == (1, "default")
    assert h.adaptation == g.adaptation


# ---------------------------------------------------------------------------------------------
# Named sets
# ---------------------------------------------------------------------------------------------


def test_default_set():
    g = FieldGains()
    assert g.name == "default" and g.study == "sampled"
    assert g.free_speed == pytest.approx(0.5, rel=1e-14)
    assert math.isfinite(g.normal_stiffness) and g.normal_stiffness > 0
    assert FieldGains.named("default") == g


def test_paper_set_fig6_11():
    g = FieldGains.paper()
    assert (g.tangential_push, g.tangential_damping, g.normal_damping) == (90.0, 2000.0, 17000.0)
    assert (g.normal_scale, g.tunnel_half_width, g.normal_exponent) == (0.0004, 0.01, 3)
    assert g.free_speed == pytest.approx(0.045, rel=1e-14)
    assert g.normal_stiffness == pytest.approx(1.5625e10, rel=1e-12)
    assert g.study == "continuous"
    assert FieldGains.named("paper") == FieldGains.named("paper-fig6") == g


def test_paper_set_fig5():
    g = FieldGains.paper_fig5()
    assert (g.tangential_push, g.tangential_damping, g.normal_damping) == (100.0, 25.0, 50.0)
    assert (g.tunnel_half_width, g.normal_scale, g.normal_exponent) == (0.005, 0.0025, 3)
    assert g.free_speed == pytest.approx(4.0, rel=1e-14)
    assert g.normal_stiffness == pytest.approx(1.0 / 0.0025**3, rel=1e-12)
    assert g.study == "continuous"
    assert FieldGains.named("paper-fig5") == g


def test_unknown_named_set():
    with pytest.raises(KeyError) as info:
        FieldGains.named("papr")
    text = str(info.value)
    for known in ("default", "paper", "paper-fig6", "paper-fig5"):
        assert repr(known) in text


# ---------------------------------------------------------------------------------------------
# check_sampled
# ---------------------------------------------------------------------------------------------


def test_default_set_admitted_at_1khz():
    check_sampled(FieldGains(), 1000.0)


def test_paper_set_refused_as_continuous_only():
    with pytest.raises(GainSetNotAllowed, match="continuous"):
        check_sampled(FieldGains.paper(), 1000.0)
    with pytest.raises(GainSetNotAllowed, match="continuous"):
        check_sampled(FieldGains.paper_fig5(), 1e9)


def test_paper_values_refused_by_tangential_damping_bound():
    g = FieldGains.paper().replace(study="sampled")
    with pytest.raises(GainSetNotAllowed, match=re.escape("K_dt·T/m_min ≤ 1")):
        check_sampled(g, 1000.0)


def test_normal_damping_bound():
    g = FieldGains().replace(normal_damping=2000.0)
    with pytest.raises(GainSetNotAllowed, match=re.escape("K_dn·T/m_min ≤ 1")):
        check_sampled(g, 1000.0)
    check_sampled(g, 2000.0)  # K_dn·T = 1: on the bound


@pytest.mark.parametrize("dn, ok_rate", [(1e-3, 2e4), (1e-4, 1e6)])
def test_normal_stiffness_bound(dn, ok_rate):
    g = FieldGains().replace(normal_exponent=3, normal_scale=dn)
    with pytest.raises(GainSetNotAllowed, match=re.escape("n·K_n")):
        check_sampled(g, 1000.0)
    # n K_n (2 D_t)^(n−1) T² ≤ 0.1 holds at ok_rate (and the damping bounds hold there too).
    T = 1.0 / ok_rate
    assert 3 / dn**3 * (2 * g.tunnel_half_width) ** 2 * T**2 <= 0.1
    check_sampled(g, ok_rate)
    with pytest.raises(GainSetNotAllowed, match=re.escape("n·K_n")):
        check_sampled(g, ok_rate / 2)
