"""The dashboard's settings (``exoffc_app.logic.settings``): labels with units, GUI units ↔ SI, validation,
accepted commands.

Commands are applied to a real (fresh) control loop on a fake clock, one tick at a time.
"""

from __future__ import annotations

import functools
import math
import re

import numpy as np
import pytest
from pydantic import ValidationError

from exoffc_app.logic.settings import (
    BY_KEY,
    MODE_LABELS,
    SETTINGS,
    TIMING_LABELS,
    adaptation_with,
    cadence_top,
    explain,
    gains_of,
)
from exoffc_core.control.gains import FieldGains, check_sampled
from exoffc_core.errors import ExoffcError, GainSetNotAllowed, InvalidParameter
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.path_choice import PathChoice
from exoffc_core.runtime import commands as C
from exoffc_core.runtime.clock import FakeClock
from exoffc_core.runtime.process import LoopConfig, build_loop
from exoffc_core.runtime.status import LoopStatus
from exoffc_core.sim.patient import PatientModel

RATE = 1000.0
_normative = GaitPath.normative


@functools.cache
def _cached_normative(*args, **kw) -> GaitPath:
    return _normative(*args, **kw)


@pytest.fixture
def loop(monkeypatch):
    """A fresh loop (FakeClock); the reference path, immutable and slow to build, is shared between tests."""
    monkeypatch.setattr(GaitPath, "normative", staticmethod(_cached_normative))
    lp = build_loop(LoopConfig(history_seconds=2.0), clock=FakeClock())
    yield lp
    lp.close()


def local_of(status: LoopStatus) -> dict:
    """The session-local values a fresh ``Session`` starts with."""
    return {"base_P": gains_of(status).adaptation.P.tolist(), "P_scale": 1.0, "P_factors": (1.0,) * 8}


def apply(loop, cmd: C.Command) -> C.CommandResult:
    pending = loop.submit(cmd)
    loop.step()
    return pending.result(0.0)


def assert_same(a, b, where: str = "status") -> None:
    """Equal nested values (floats to 1e-12 relative)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool):
        assert b == pytest.approx(a, rel=1e-12, abs=1e-300), where
    else:
        assert a == b, where


NUMERIC = [s.key for s in SETTINGS if s.kind in ("number", "slider")]


# -- labels -------------------------------------------------------------------------------------
def test_every_label_has_a_unit_except_the_dropdowns_and_checkboxes() -> None:
    """A unit in brackets on every label; only the dropdowns and the checkboxes have none."""
    without = {s.key for s in SETTINGS if not re.search(r"\[[^\]]+\]", s.label)}
    choices = {"mode", "timing", "freeze", "progression", "progression_pause", "catch"}
    assert without == choices
    assert {s.key for s in SETTINGS if s.kind in ("dropdown", "checkbox")} == choices


def test_keys_unique_and_sliders_have_bounds() -> None:
    assert len(BY_KEY) == len(SETTINGS)
    for s in SETTINGS:
        assert s.kind in ("number", "slider", "dropdown", "checkbox")
        if s.kind == "slider":
            lo, hi, step = s.bounds
            assert lo < hi and step > 0
            assert ("[%]" in s.label and (lo, hi) == (0.0, 100.0)) or (s.key, lo, hi) == ("cadence", 12.0, 180.0)
    assert BY_KEY["mode"].options == tuple(MODE_LABELS.values())
    assert BY_KEY["timing"].options == tuple(TIMING_LABELS.values())
    assert {s.key for s in SETTINGS if s.folder == "Patient"} <= {s.key for s in SETTINGS if s.simulated_only}


# -- read → command round trip ------------------------------------------------------------------
@pytest.mark.parametrize("key", NUMERIC)
def test_read_then_command_is_accepted_and_changes_nothing(loop, key: str) -> None:
    """Submitting the displayed value gives a command the loop accepts, and the status stays as it was."""
    status = loop.status()
    local = local_of(status)
    setting = BY_KEY[key]
    value = setting.read(status, local)
    assert isinstance(value, (int, float)) and math.isfinite(value)
    cmd = setting.command(value, status, local, RATE)
    assert isinstance(cmd, C.Command)
    result = apply(loop, cmd)
    assert result.accepted, result.reason
    assert_same(settled(status), settled(loop.status()))


def settled(status: LoopStatus) -> dict:
    """The status without what changes tick by tick (the supervisor's findings, the link), as plain values."""
    return status.model_dump(mode="json", exclude={"safety", "link", "fault_log"})


def test_displayed_values_are_in_gui_units(loop) -> None:
    """Defaults: D_t 5 cm, D_n 0.25 mm, levels 100 %, n = 1, patient strengths 100 %, effort 0 %."""
    status = loop.status()
    local = local_of(status)
    shown = {s.key: s.read(status, local) for s in SETTINGS}
    g = FieldGains()
    assert shown["D_t"] == pytest.approx(g.tunnel_half_width * 100)
    assert shown["D_n"] == pytest.approx(g.normal_scale * 1000)
    assert shown["K_ft"] == g.tangential_push and shown["K_dt"] == g.tangential_damping
    assert shown["n"] == 1
    assert shown["assistance"] == 100.0 and shown["compensation"] == 100.0
    assert shown["effort"] == 0.0 and shown["knee_strength"] == pytest.approx(100.0)
    assert shown["mode"] == "adaptive" and shown["freeze"] is False
    assert shown["P_scale"] == 1.0 and all(shown[f"P_factor_{i}"] == 1.0 for i in range(1, 9))


# -- GUI units → SI -----------------------------------------------------------------------------
def test_tunnel_half_width_in_centimetres(loop) -> None:
    status = loop.status()
    cmd = BY_KEY["D_t"].command(2.5, status, local_of(status), RATE)
    assert isinstance(cmd, C.SetGains)
    assert cmd.gains.tunnel_half_width == pytest.approx(0.025, rel=1e-12)
    # Nothing else of the gain set changes.
    assert cmd.gains.replace(tunnel_half_width=0.05) == gains_of(status)
    assert apply(loop, cmd).accepted
    assert loop.status().gains.tunnel_half_width == pytest.approx(0.025, rel=1e-12)
    assert BY_KEY["D_t"].read(loop.status(), {}) == pytest.approx(2.5, rel=1e-12)


def test_normal_scale_in_millimetres(loop) -> None:
    status = loop.status()
    cmd = BY_KEY["D_n"].command(0.5, status, local_of(status), RATE)
    assert cmd.gains.normal_scale == pytest.approx(0.0005, rel=1e-12)
    assert cmd.gains.normal_stiffness == pytest.approx(2000.0)  # K_n = 1 / D_n [N/m] for n = 1
    assert apply(loop, cmd).accepted


@pytest.mark.parametrize(
    ("key", "value", "cls", "attr", "expected"),
    [
        ("assistance", 40, C.SetAssistance, "level", 0.4),
        ("compensation", 12.5, C.SetCompensation, "level", 0.125),
        ("assistance", 0, C.SetAssistance, "level", 0.0),
        ("compensation", 100, C.SetCompensation, "level", 1.0),
    ],
)
def test_percent_levels_become_fractions(loop, key, value, cls, attr, expected) -> None:
    status = loop.status()
    cmd = BY_KEY[key].command(value, status, local_of(status), RATE)
    assert isinstance(cmd, cls) and getattr(cmd, attr) == pytest.approx(expected, rel=1e-12)
    assert apply(loop, cmd).accepted
    assert getattr(loop.status(), key) == pytest.approx(expected, rel=1e-12)
    assert BY_KEY[key].read(loop.status(), {}) == pytest.approx(value)


def test_other_gains_in_si(loop) -> None:
    status = loop.status()
    local = local_of(status)
    assert BY_KEY["K_ft"].command(60, status, local, RATE).gains.tangential_push == 60.0
    assert BY_KEY["K_dt"].command(150, status, local, RATE).gains.tangential_damping == 150.0
    assert BY_KEY["K_dn"].command(300, status, local, RATE).gains.normal_damping == 300.0
    # n = 3 with the default D_n = 0.25 mm is K_n = 6.4e10 N/m³: far too stiff for 1 kHz, refused;
    # with D_n = 10 mm first (K_n = 1e6 N/m³) it passes, and n reaches the loop as a whole number.
    with pytest.raises(GainSetNotAllowed, match="K_n"):
        BY_KEY["n"].command(3.0, status, local, RATE)
    assert apply(loop, BY_KEY["D_n"].command(10.0, status, local, RATE)).accepted
    status = loop.status()
    cmd = BY_KEY["n"].command(3.0, status, local, RATE)
    assert cmd.gains.normal_exponent == 3 and isinstance(cmd.gains.normal_exponent, int)
    assert cmd.gains.normal_scale == pytest.approx(0.01)
    assert apply(loop, cmd).accepted
    assert BY_KEY["n"].read(loop.status(), local) == 3


def test_mode_speed_and_freeze_commands(loop) -> None:
    status = loop.status()
    local = local_of(status)
    assert BY_KEY["mode"].command("field only", status, local, RATE) == C.SetMode("field_only")
    assert BY_KEY["mode"].command("no assistance", status, local, RATE) == C.SetMode("none")
    assert BY_KEY["speed"].command("2.5", status, local, RATE) == C.SetSpeedFactor(2.5)
    assert isinstance(BY_KEY["freeze"].command(True, status, local, RATE), C.FreezeAdaptation)
    assert isinstance(BY_KEY["freeze"].command(False, status, local, RATE), C.UnfreezeAdaptation)
    assert apply(loop, BY_KEY["freeze"].command(True, status, local, RATE)).accepted
    assert BY_KEY["freeze"].read(loop.status(), local) is True
    assert apply(loop, BY_KEY["mode"].command("known model", status, local, RATE)).accepted
    assert BY_KEY["mode"].read(loop.status(), local) == "known model"


# -- invalid values -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("key", "value", "names"),
    [
        ("D_t", -1, "tunnel_half_width"),
        ("D_t", 0, "tunnel_half_width"),
        ("D_t", 80, "tunnel_half_width"),  # 0.8 m > 0.5 m
        ("K_dt", 0, "tangential_damping"),
        ("K_ft", -5, "tangential_push"),
        ("D_n", -0.1, "normal_scale"),
        ("n", 2, "normal_exponent"),  # even
        ("n", 2.5, "n must be an odd whole number"),
        ("n", 11, "normal_exponent"),  # odd but above 9
        ("D_t", float("nan"), "D_t must be finite"),
        ("K_dn", float("inf"), "K_dn must be finite"),
        ("D_t", "abc", "D_t must be a number"),
        ("K_ft", None, "K_ft must be a number"),
        ("assistance", 150, "Field assistance level"),
        ("compensation", -1, "Model compensation level"),
        ("assistance", float("nan"), "Field assistance level must be finite"),
        ("speed", 20, "factor"),
        ("mode", "turbo", "mode"),
        ("P_scale", 0, "Adaptation gain scale"),
        ("P_factor_3", -1, "factor a3"),
        ("P_factor_8", 1e4, "factor a8"),
        ("effort", 150, "effort"),
        ("knee_strength", -10, "knee_flexion_strength"),
        ("spasticity", 150, "spasticity"),
        ("tremor", -1, "tremor_amplitude"),
    ],
)
def test_invalid_values_raise_naming_the_field(loop, key, value, names) -> None:
    status = loop.status()
    with pytest.raises((ValidationError, ExoffcError)) as info:
        BY_KEY[key].command(value, status, local_of(status), RATE)
    assert names in explain(info.value)


def test_a_gain_failing_the_discrete_time_check_is_refused_at_the_loop_rate(loop) -> None:
    """K_dn = 2000 N·s/m: K_dn·T/m = 2 at 1 kHz (refused), 0.2 at 10 kHz (allowed); D_n = 1 µm likewise."""
    status = loop.status()
    local = local_of(status)
    g = gains_of(status)
    with pytest.raises(GainSetNotAllowed):
        check_sampled(g.replace(normal_damping=2000.0), RATE)
    with pytest.raises(GainSetNotAllowed, match="K_dn"):
        BY_KEY["K_dn"].command(2000.0, status, local, RATE)
    assert BY_KEY["K_dn"].command(2000.0, status, local, 10 * RATE).gains.normal_damping == 2000.0
    with pytest.raises(GainSetNotAllowed):
        check_sampled(g.replace(normal_scale=1e-6), RATE)
    with pytest.raises(GainSetNotAllowed, match="K_n"):
        BY_KEY["D_n"].command(0.001, status, local, RATE)
    # The loop would have refused it too: the settings check is the loop's own.
    result = apply(loop, C.SetGains(g.replace(normal_damping=2000.0)))
    assert not result.accepted and "K_dn" in result.reason


# -- the adaptation gain ------------------------------------------------------------------------
def _spd(rng, scale: np.ndarray) -> np.ndarray:
    A = rng.normal(size=(8, 8))
    M = A @ A.T + 8 * np.eye(8)
    return M * np.sqrt(scale)[:, None] * np.sqrt(scale)[None, :]


def test_adaptation_with_is_scale_d_half_p0_d_half(loop) -> None:
    """P = scale · D^½ P₀ D^½ for a full (non-diagonal) P₀: symmetric positive definite; the guards kept. A full P
    takes no box on â (the default set's box is dropped here; with it, the full P is refused)."""
    boxed = loop.status()
    unboxed = gains_of(boxed).adaptation.model_copy(update={"lower_bound": None, "upper_bound": None})
    status = boxed.model_copy(update={"gains": gains_of(boxed).replace(adaptation=unboxed)})
    rng = np.random.default_rng(7)
    P0 = _spd(rng, np.diag(gains_of(status).adaptation.P))
    local = {"base_P": P0.tolist(), "P_scale": 1.0, "P_factors": (1.0,) * 8}
    cases = ((1.0, (1.0,) * 8), (2.5, tuple(rng.uniform(0.1, 10, 8))), (1e-3, tuple(rng.uniform(1e-3, 1e3, 8))))
    for scale, factors in cases:
        ad = adaptation_with(status, local, scale, factors)
        D_half = np.diag(np.sqrt(factors))
        expected = scale * D_half @ P0 @ D_half
        np.testing.assert_allclose(ad.P, expected, rtol=1e-12, atol=0)
        np.testing.assert_allclose(ad.P, ad.P.T, rtol=1e-12, atol=0)
        assert np.min(np.linalg.eigvalsh(ad.P)) > 0
        before = gains_of(status).adaptation
        assert (ad.lower_bound, ad.upper_bound, ad.dead_zone, ad.error_gate, ad.freeze_below_assistance) == (
            before.lower_bound, before.upper_bound, before.dead_zone, before.error_gate, before.freeze_below_assistance
        )  # fmt: skip
    with pytest.raises(ValidationError, match="needs a diagonal gain P"):
        adaptation_with(boxed, local, 1.0, (1.0,) * 8)


@pytest.mark.parametrize(
    ("scale", "factors"),
    [(0.0, (1.0,) * 8), (-1.0, (1.0,) * 8), (math.nan, (1.0,) * 8), (1.0, (1.0,) * 7), (1.0, (1.0,) * 7 + (0.0,)),
     (1.0, (1.0,) * 7 + (math.inf,))],
)  # fmt: skip
def test_adaptation_with_refuses_bad_scales_and_factors(loop, scale, factors) -> None:
    status = loop.status()
    with pytest.raises(InvalidParameter):
        adaptation_with(status, local_of(status), scale, factors)


def test_p_scale_and_factor_edits_compose(loop) -> None:
    """A factor edit keeps the current scale; a scale edit keeps the current factors; both accepted by the loop."""
    status = loop.status()
    local = local_of(status)
    P0 = np.asarray(local["base_P"])
    local = {**local, "P_scale": 2.0}
    cmd = BY_KEY["P_factor_3"].command(4.0, status, local, RATE)
    d = np.ones(8)
    d[2] = 4.0
    np.testing.assert_allclose(cmd.gains.adaptation.P, 2.0 * np.sqrt(np.outer(d, d)) * P0, rtol=1e-12)
    assert apply(loop, cmd).accepted
    local = {**local, "P_factors": tuple(d)}
    cmd = BY_KEY["P_scale"].command(0.5, loop.status(), local, RATE)
    np.testing.assert_allclose(cmd.gains.adaptation.P, 0.5 * np.sqrt(np.outer(d, d)) * P0, rtol=1e-12)
    # The field gains are untouched by an adaptation edit.
    assert cmd.gains.model_dump(exclude={"adaptation"}) == gains_of(status).model_dump(exclude={"adaptation"})
    assert apply(loop, cmd).accepted
    np.testing.assert_allclose(gains_of(loop.status()).adaptation.P, 0.5 * np.sqrt(np.outer(d, d)) * P0, rtol=1e-12)


# -- the simulated patient ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("key", "value", "field", "expected"),
    [
        ("effort", 40, "effort", 0.4),
        ("knee_strength", 30, "knee_flexion_strength", 0.3),
        ("hip_strength", 75, "hip_flexion_strength", 0.75),
        ("spasticity", 2.0, "spasticity", (2.0, 2.0)),
        ("tremor", 1.5, "tremor_amplitude", 1.5),
    ],
)
def test_patient_settings_change_one_field(loop, key, value, field, expected) -> None:
    status = loop.status()
    cmd = BY_KEY[key].command(value, status, local_of(status), RATE)
    assert isinstance(cmd, C.SetPatient)
    before = PatientModel.model_validate(status.patient)
    got = getattr(cmd.patient, field)
    assert got == (pytest.approx(expected, rel=1e-12) if not isinstance(expected, tuple) else expected)
    assert cmd.patient.model_dump(exclude={field}) == before.model_dump(exclude={field})
    result = apply(loop, cmd)
    assert result.accepted, result.reason
    assert BY_KEY[key].read(loop.status(), {}) == pytest.approx(value, rel=1e-12)


def test_patient_settings_refused_without_a_simulated_patient(loop) -> None:
    status = loop.status().model_copy(update={"patient": None})
    for key in ("effort", "knee_strength", "hip_strength", "spasticity", "tremor"):
        with pytest.raises(InvalidParameter, match="simulated leg only"):
            BY_KEY[key].command(10, status, {}, RATE)
        assert BY_KEY[key].read(status, {}) == 0.0


# -- timing -------------------------------------------------------------------------------------
def test_timing_and_cadence_in_steps_per_minute(loop) -> None:
    """Timing: natural starts at the shown 42 steps/min (a 2.857 s cycle); the cadence slider then sets it in
    steps/min; back to constant speed drops it. At constant speed the cadence is refused, naming what to do."""
    status = loop.status()
    local = local_of(status)
    assert BY_KEY["timing"].read(status, local) == TIMING_LABELS["constant"]
    assert BY_KEY["cadence"].read(status, local) == 42.0
    with pytest.raises(InvalidParameter, match="set Timing to natural"):
        BY_KEY["cadence"].command(60.0, status, local, RATE)
    assert apply(loop, BY_KEY["timing"].command(TIMING_LABELS["natural"], status, local, RATE)).accepted
    refused = apply(loop, BY_KEY["timing"].command(TIMING_LABELS["constant"], loop.status(), local, RATE))
    assert not refused.accepted and "timing is still ramping to natural" in refused.reason
    loop.run_for(1.1)  # the blend of the two fields (a timing change: no gain set lies between)
    status = loop.status()
    assert status.gains.cadence == pytest.approx(42.0 / 120.0)
    assert status.gains.cycle_time(1.0) == pytest.approx(2.857142857)
    assert BY_KEY["timing"].read(status, local) == TIMING_LABELS["natural"]
    assert apply(loop, BY_KEY["cadence"].command(60.0, status, local, RATE)).accepted
    loop.run_for(1.1)
    status = loop.status()
    assert status.gains.cadence == pytest.approx(0.5) and BY_KEY["cadence"].read(status, local) == 60.0
    for bad, names in ((200.0, "Cadence"), (float("nan"), "Cadence"), ("fast", "Cadence")):
        with pytest.raises(InvalidParameter, match=names):
            BY_KEY["cadence"].command(bad, status, local, RATE)
    with pytest.raises(InvalidParameter, match="timing"):
        BY_KEY["timing"].command("brisk", status, local, RATE)
    # The round trip in natural timing: the shown cadence, sent back, changes nothing.
    before = settled(status)
    assert apply(loop, BY_KEY["cadence"].command(BY_KEY["cadence"].read(status, local), status, local, RATE)).accepted
    assert_same(before, settled(loop.status()))
    assert apply(loop, BY_KEY["timing"].command(TIMING_LABELS["constant"], status, local, RATE)).accepted
    assert loop.status().gains.cadence is None


def test_the_cadence_control_tops_at_the_whole_steps_per_minute_the_path_was_made_for() -> None:
    """The slider's top: the whole steps/min within the path's highest cadence (the whole step's 51.3 → 51), the
    control's own 180 on a path without a limit of its own, and never below the control's bottom."""
    assert cadence_top(None) == 180.0
    assert cadence_top(51.3 / 120.0) == 51.0
    assert cadence_top(51.0 / 120.0) == 51.0
    assert cadence_top(5.0 / 120.0) == 12.0 and cadence_top(500.0 / 120.0) == 180.0


def test_constant_speed_and_a_cadence_above_its_highest_are_refused_on_the_whole_step_with_the_reason() -> None:
    """The natural preset's path (the whole-step reference) is made for natural timing up to 51.3 steps/min: the
    Timing control's constant speed and the Cadence control's 60 steps/min are refused by the loop, which says why
    and keeps walking at its cadence; 50 steps/min is taken."""
    loop = build_loop(LoopConfig(gains=FieldGains.natural(), path=PathChoice(reference="whole_step"),
                                 history_seconds=2.0), clock=FakeClock())  # fmt: skip
    try:
        status = loop.status()
        refused = apply(loop, BY_KEY["timing"].command(TIMING_LABELS["constant"], status, local_of(status), RATE))
        assert not refused.accepted and "made for natural timing" in refused.reason
        assert loop.status().gains == FieldGains.natural()
        faster = apply(loop, BY_KEY["cadence"].command(60.0, status, local_of(status), RATE))
        assert not faster.accepted and "above the 51.3 steps/min this reference was made for" in faster.reason
        assert loop.status().gains == FieldGains.natural()
        assert apply(loop, BY_KEY["cadence"].command(50.0, status, local_of(status), RATE)).accepted
        loop.run_for(1.1)
        assert loop.status().gains.cadence == pytest.approx(50.0 / 120.0)
    finally:
        loop.close()


def test_forgetting_rate_sets_the_gravity_estimates_and_keeps_the_inertial_ones(loop) -> None:
    status = loop.status()
    local = local_of(status)
    assert BY_KEY["forgetting"].read(status, local) == pytest.approx(0.1)  # the default set's
    cmd = BY_KEY["forgetting"].command(0.25, status, local, RATE)
    assert cmd.gains.adaptation.forgetting_rate == (0.0, 0.0, 0.0, 0.0, 0.25, 0.25, 0.25, 0.25)
    assert cmd.gains.replace(adaptation=status.gains.adaptation) == status.gains  # nothing else changes
    assert apply(loop, cmd).accepted
    assert BY_KEY["forgetting"].read(loop.status(), local) == pytest.approx(0.25)
    for bad in (-0.1, 1.5, "fast"):
        with pytest.raises(InvalidParameter, match="Forgetting rate"):
            BY_KEY["forgetting"].command(bad, loop.status(), local, RATE)


def test_entrainment_is_a_patient_setting_in_its_own_unit(loop) -> None:
    status = loop.status()
    cmd = BY_KEY["entrainment"].command(0.5, status, local_of(status), RATE)
    assert isinstance(cmd, C.SetPatient) and cmd.patient.entrainment == 0.5
    assert apply(loop, cmd).accepted
    assert BY_KEY["entrainment"].read(loop.status(), {}) == pytest.approx(0.5)


# -- progressive assistance and catch cycles ----------------------------------------------------
def test_progression_and_catch_settings_in_gui_units_reach_the_loop(loop) -> None:
    """mm, %, points and whole cycles in the GUI; SI fractions in the loop's settings, which StartProgression and
    StartCatchCycles then use."""
    status = loop.status()
    local = local_of(status)
    shown = {k: BY_KEY[k].read(status, local) for k in ("progression_rms", "progression_peak", "progression_floor",
                                                         "progression_step", "progression_n", "catch_level",
                                                         "catch_abort", "catch_every")}  # fmt: skip
    assert shown == {"progression_rms": 4.0, "progression_peak": 10.0, "progression_floor": 20.0,
                     "progression_step": 5.0, "progression_n": 5, "catch_level": 30.0, "catch_abort": 15.0,
                     "catch_every": 10}  # fmt: skip
    for key, value in (("progression_rms", 3.0), ("progression_floor", 35.0), ("progression_m", 3),
                       ("catch_level", 40.0), ("catch_every", 6)):  # fmt: skip
        status = loop.status()
        result = apply(loop, BY_KEY[key].command(value, status, local, RATE))
        assert result.accepted, result.reason
    status = loop.status()
    p, c = status.progression_settings, status.catch_settings
    assert (p.rms_target, p.floor, p.cycles_off_target) == (pytest.approx(0.003), pytest.approx(0.35), 3)
    assert (c.level, c.every) == (pytest.approx(0.4), 6)
    assert status.progression is None and status.catch is None, "settings alone turn nothing on"
    assert apply(loop, BY_KEY["progression"].command(True, status, local, RATE)).accepted
    assert apply(loop, BY_KEY["catch"].command(True, status, local, RATE)).accepted
    status = loop.status()
    assert status.progression.settings == p and status.catch.settings == c
    assert BY_KEY["progression"].read(status, local) is True and BY_KEY["catch"].read(status, local) is True
    assert apply(loop, BY_KEY["progression_pause"].command(True, status, local, RATE)).accepted
    assert loop.status().progression.paused and BY_KEY["progression_pause"].read(loop.status(), local) is True
    assert apply(loop, BY_KEY["progression"].command(False, status, local, RATE)).accepted
    assert apply(loop, BY_KEY["catch"].command(False, status, local, RATE)).accepted
    assert loop.status().progression is None and loop.status().catch is None


@pytest.mark.parametrize(
    ("key", "value", "names"),
    [
        ("progression_floor", 120.0, ("floor",)),
        ("progression_ceiling", 10.0, ("floor", "ceiling")),  # below the 20 % floor
        ("progression_n", 2.5, ("N", "whole")),
        ("progression_rms", float("nan"), ("RMS target", "finite")),
        ("catch_every", 3, ("every",)),
        ("catch_abort", -1.0, ("abort_d",)),
    ],
)
def test_bad_progression_and_catch_values_are_refused_naming_the_field(loop, key, value, names) -> None:
    status = loop.status()
    with pytest.raises((ValidationError, InvalidParameter)) as info:
        BY_KEY[key].command(value, status, local_of(status), RATE)
    message = explain(info.value)
    assert all(n in message for n in names), message


def test_pause_is_refused_while_progressive_assistance_is_off(loop) -> None:
    status = loop.status()
    with pytest.raises(InvalidParameter, match="not on"):
        BY_KEY["progression_pause"].command(True, status, local_of(status), RATE)
