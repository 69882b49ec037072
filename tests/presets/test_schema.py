"""Patient presets (schema v2): round trip, every validation rule, migration, learned context, paths, shipped files."""

from __future__ import annotations

import copy
import csv
import datetime as dt
import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from pydantic import BaseModel, ValidationError

from exoffc_core.control.gains import AdaptationGains, FieldGains
from exoffc_core.control.progression import ProgressionSettings
from exoffc_core.hardware.device_limits import DEVICE_RANGE_DEG, DEVICE_TORQUE_LIMIT
from exoffc_core.model.anthropometry import Anthropometry
from exoffc_core.model.gait_data import normative_table
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.kinematics import inverse_kinematics
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.presets.schema import (
    MAX_FILE_BYTES,
    SCHEMA_VERSION,
    LearnedCompensation,
    Preset,
    PresetError,
    PresetLimits,
    differences,
    dump_preset,
    migrate,
    parse_preset,
    path_hash,
)
from exoffc_core.presets.session_goal import SessionGoal
from exoffc_core.presets.store import PresetStore
from exoffc_core.runtime.catch_cycles import CatchSettings
from exoffc_core.sim.patient import PatientModel

SHIPPED = Path(__file__).resolve().parents[2] / "presets"
UTC = dt.UTC
L1, L2 = 0.494, 0.405
"""The paper's Table 1 leg [m]."""


def body() -> Anthropometry:
    return Anthropometry(body_mass=82.0, height=1.68, sex="female", exo_thigh_mass=2.5,
                         exo_shank_mass=1.5, exo_com_fraction=0.4)  # fmt: skip


def full_preset() -> Preset:
    """A preset with every field (nested ones too) set away from its default."""
    leg = body().leg_params()
    gains = FieldGains(
        name="tuned-for-p7", tunnel_half_width=0.03, tangential_push=40.0, tangential_damping=80.0,
        normal_damping=150.0, normal_scale=0.0003, normal_exponent=3, curvature_cap=40.0, cadence=0.45,
        adaptation=AdaptationGains.scaled(0.02, 8.0, box=2.0, dead_zone=0.004, error_gate=0.05,
                                          freeze_below_assistance=0.3,
                                          forgetting_rate=(0.0, 0.0, 0.0, 0.0, 0.2, 0.2, 0.1, 0.1),
                                          forgetting_target=(0.1, 0.0, 0.0, 0.5, 2.0, -1.0, -1.0, 20.0),
                                          forgetting_on_hardware=True),
        study="continuous",
    )  # fmt: skip
    learned = LearnedCompensation(
        a_hat=(0.9, 0.21, 0.13, 1.7, 9.5, 2.4, 4.1, 40.2), thigh_length=leg.thigh_length,
        shank_length=leg.shank_length, path_id="normative:Slow:hip_flexion:x0.9", path_hash="0123456789abcdef" * 4,
        gains=gains, learned_at=dt.datetime(2026, 3, 4, 5, 6, 7, tzinfo=UTC), learning_time_s=321.5,
        final_rms_d_m=0.0042,
    )  # fmt: skip
    patient = PatientModel(
        effort=0.4, cycle_time=1.8, pd_stiffness=7.0, pd_damping=0.8, knee_flexion_strength=0.6,
        hip_flexion_strength=0.7, spasticity=(1.5, 2.5), spasticity_threshold=0.8, tremor_amplitude=1.2,
        tremor_frequency=6.0, torque_noise=0.3, passive_damping=0.4, sensor_noise=0.001, encoder_counts=4096,
        anthropometry=body(), seed=42, entrainment=0.7,
    )  # fmt: skip
    return Preset(
        patient_id="P-007_b", display_name="Patientin Zoë — 膝 ✓", leg_side="left", thigh_length=leg.thigh_length,
        shank_length=leg.shank_length,
        path=PathChoice(speed_group="Slow", thigh_convention="hip_flexion", scaling=0.9, custom_file="my_gait.csv",
                        reference="whole_step"),
        gains=gains, assistance=0.6, compensation=0.35, learned=learned,
        safety=PresetLimits(q1_range_deg=(95.0, 250.0), q2_range_deg=(5.0, 100.0), torque_limit_Nm=(60.0, 45.0)),
        progression=ProgressionSettings(rms_target=0.003, peak_target=0.008, cycles_on_target=6, cycles_off_target=3,
                                        step=0.1, floor=0.3, ceiling=0.9, safety_peak=0.025, settle_cycles=3,
                                        settle_after_up=8, retry_after=5, on_hardware=True),
        catch_cycles=CatchSettings(every=8, level=0.2, abort_d=0.012, min_ramp_seconds=1.5, on_hardware=True),
        session_goal=SessionGoal(kind="time", steps=250, time_s=900.0),
        simulated_patient=patient, notes='Ünïcødé notes: "quoted", tab\tand\nnewline — 足 ✓',
        created=dt.datetime(2025, 1, 2, 3, 4, 5, tzinfo=UTC), modified=dt.datetime(2026, 2, 3, 4, 5, 6, tzinfo=UTC),
    )  # fmt: skip


def shipped_dict(name: str = "default") -> dict:
    return json.loads((SHIPPED / f"{name}.json").read_text())


def refused(data: dict | str | bytes, *words: str) -> str:
    """Parse ``data`` (a dict is dumped to JSON), expect PresetError, and check that its message names ``words``."""
    text = json.dumps(data) if isinstance(data, dict) else data
    with pytest.raises(PresetError) as info:
        parse_preset(text)
    message = str(info.value)
    for word in words:
        assert word in message, f"{word!r} not in {message!r}"
    return message


def with_(path: str, value: object, base: dict | None = None) -> dict:
    """A copy of ``base`` (the shipped default) with the dotted field ``path`` set to ``value``."""
    data = copy.deepcopy(base if base is not None else shipped_dict())
    *parents, leaf = path.split(".")
    node = data
    for key in parents:
        node = node[key]
    node[leaf] = value
    return data


def field_text(name: str, token: str) -> str:
    """The shipped default's file text with the scalar field ``name`` replaced by the raw JSON ``token``."""
    text = (SHIPPED / "default.json").read_text()
    old = f'"{name}": {json.dumps(shipped_dict()[name])}'
    assert text.count(old) == 1
    return text.replace(old, f'"{name}": {token}')


# -- round trip -------------------------------------------------------------------------------


def _assert_non_default(model: BaseModel, where: str) -> None:
    for name, info in type(model).model_fields.items():
        if name == "schema_version":
            continue
        value = getattr(model, name)
        if not info.is_required():
            assert value != info.get_default(call_default_factory=True), f"{where}.{name} is at its default"
        if isinstance(value, BaseModel):
            _assert_non_default(value, f"{where}.{name}")


def test_full_preset_sets_every_field_away_from_its_default():
    """The round-trip preset really exercises every field (nested models included)."""
    _assert_non_default(full_preset(), "preset")


def test_round_trip_of_every_field():
    """dump_preset → parse_preset gives back an equal preset; dumping again gives the same text."""
    p = full_preset()
    text = dump_preset(p)
    back = parse_preset(text)
    assert back == p
    assert differences(p, back) == []
    assert dump_preset(back) == text
    assert back.notes == p.notes and back.display_name == p.display_name
    assert back.learned is not None and back.learned.learned_at.tzinfo is not None


def test_dumped_text_is_strict_json():
    """The file text has no NaN/Infinity tokens and reads back under a parser that refuses them."""
    text = dump_preset(full_preset())
    assert "NaN" not in text and "Infinity" not in text
    data = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in the dumped text"))
    assert data["schema_version"] == SCHEMA_VERSION
    assert text.endswith("\n")


def test_parse_accepts_bytes_as_well_as_text():
    """The store hands over raw bytes; those parse the same as the text."""
    text = dump_preset(full_preset())
    assert parse_preset(text.encode()) == parse_preset(text)


def test_simulated_patient_lengths_equal_the_leg_params_lengths():
    """A preset with a simulated patient of a given body measures that body's l1, l2."""
    p = full_preset()
    leg = p.simulated_patient.leg_params()
    assert p.thigh_length == pytest.approx(leg.thigh_length, abs=1e-9)
    assert p.shank_length == pytest.approx(leg.shank_length, abs=1e-9)
    assert abs(p.thigh_length - L1) > 0.01  # not the Table 1 leg by accident


def test_differences_names_dotted_fields():
    """differences lists (dotted field, a, b) for each leaf that differs."""
    a = Preset(patient_id="x", display_name="X")
    b = a.model_copy(update={"assistance": 0.5, "gains": a.gains.replace(tangential_push=60.0)})
    found = {f: (x, y) for f, x, y in differences(a, b)}
    assert found == {"assistance": (1.0, 0.5), "gains.tangential_push": (50.0, 60.0)}


# -- validation: each rule --------------------------------------------------------------------


def test_the_shipped_default_is_valid_as_the_base_of_the_rule_tests():
    """The base every rule test modifies parses as it is."""
    assert parse_preset(json.dumps(shipped_dict())).patient_id == "default"


@pytest.mark.parametrize("path", ["foo", "gains.foo", "gains.adaptation.foo", "path.foo", "safety.foo"])
def test_unknown_keys_are_refused_naming_the_field(path):
    """An unknown key, at the top or nested, is refused and named with its dotted path."""
    refused(with_(path, 1), path, "Extra inputs")


def test_unknown_key_in_the_learned_and_patient_blocks_is_refused():
    """Nested unknown keys inside learned and simulated_patient.anthropometry are named too."""
    data = json.loads(dump_preset(full_preset()))
    refused(with_("learned.foo", 1, data), "learned.foo")
    refused(with_("simulated_patient.anthropometry.foo", 1, data), "simulated_patient.anthropometry.foo")


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_nan_and_infinity_tokens_are_refused(token):
    """json allows NaN/Infinity tokens; a preset refuses them, saying why."""
    message = refused(field_text("thigh_length", token))
    assert token in message or "finite" in message


@pytest.mark.parametrize("token", ["NaN", "Infinity"])
def test_nan_and_infinity_are_refused_naming_the_field(token):
    """The issue: NaN or infinite numbers are rejected with a message naming the field."""
    refused(field_text("thigh_length", token), "thigh_length")


def test_an_overflowing_number_is_refused_naming_the_field():
    """1e999 reads as inf in Python's json (no NaN token): validation still refuses it, by field."""
    refused(field_text("thigh_length", "1e999"), "thigh_length", "finite")
    refused(field_text("assistance", "-1e999"), "assistance", "finite")


@pytest.mark.parametrize("pid", ["", "a b", "x" * 33, "Zoë", "../x", "ab\n", "a.b"])
def test_patient_id_pattern(pid):
    """patient_id is 1–32 of [A-Za-z0-9_-] (pseudonymous, no names or paths)."""
    refused(with_("patient_id", pid), "patient_id")


@pytest.mark.parametrize("pid", ["a", "P-007_b", "X" * 32])
def test_patient_id_pattern_accepts_plain_ids(pid):
    """Plain ids within the pattern pass."""
    assert parse_preset(json.dumps(with_("patient_id", pid))).patient_id == pid


@pytest.mark.parametrize("field", ["thigh_length", "shank_length"])
@pytest.mark.parametrize("value", [0.2, 0.7, 0.1, 1.5, -0.4])
def test_lengths_out_of_range(field, value):
    """l1, l2 lie in (0.2, 0.7) m."""
    refused(with_(field, value), field)


def test_lengths_inside_range_pass():
    """Just inside the bounds is fine."""
    p = parse_preset(json.dumps(with_("shank_length", 0.6999, with_("thigh_length", 0.2001))))
    assert (p.thigh_length, p.shank_length) == (0.2001, 0.6999)


@pytest.mark.parametrize("field", ["assistance", "compensation"])
@pytest.mark.parametrize("value", [1.01, -0.01, 100])
def test_levels_outside_zero_to_one(field, value):
    """assistance and compensation are fractions in [0, 1] (not percent)."""
    refused(with_(field, value), field)


def test_a_file_without_a_session_goal_loads_with_none_and_a_bad_goal_is_refused_naming_it():
    data = shipped_dict()
    data.pop("session_goal", None)
    assert parse_preset(json.dumps(data)).session_goal == SessionGoal()
    refused(with_("session_goal", {"kind": "laps"}), "session_goal.kind")
    refused(with_("session_goal", {"kind": "steps", "steps": 0}), "session_goal.steps")
    refused(with_("session_goal", {"kind": "time", "time_s": 1e9}), "session_goal.time_s")
    refused(with_("session_goal", {"kind": "time", "minutes": 20}), "session_goal.minutes")


def test_a_file_without_a_leg_side_reads_as_the_right_leg_and_a_bad_side_is_refused_naming_it():
    data = shipped_dict()
    data.pop("leg_side", None)
    assert parse_preset(json.dumps(data)).leg_side == "right"
    assert parse_preset(json.dumps({**data, "leg_side": "left"})).leg_side == "left"
    refused(with_("leg_side", "both"), "leg_side")
    refused(with_("leg_side", "Left"), "leg_side")


def test_path_choice_rules():
    """speed_group among the known groups, scaling in [0.5, 1.5], thigh_convention literal."""
    refused(with_("path.speed_group", "Jogging"), "path.speed_group")
    refused(with_("path.scaling", 0.49), "path.scaling")
    refused(with_("path.scaling", 1.51), "path.scaling")
    refused(with_("path.thigh_convention", "hip"), "path.thigh_convention")
    refused(with_("path.custom_file", "x" * 256), "path.custom_file")


def test_gains_rules_are_applied_inside_a_preset():
    """The gain set's own rules hold in a preset, named by their dotted path."""
    refused(with_("gains.normal_exponent", 2), "gains.normal_exponent", "odd")
    refused(with_("gains.tangential_damping", 0.0), "gains.tangential_damping")
    refused(with_("gains.adaptation.dead_zone", 2.0), "gains.adaptation.dead_zone")


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("q1_range_deg", [80.0, 200.0], ["q1_range_deg", "outside the device"]),
        ("q1_range_deg", [100.0, 280.0], ["q1_range_deg", "outside the device"]),
        ("q2_range_deg", [-1.0, 100.0], ["q2_range_deg", "outside the device"]),
        ("q2_range_deg", [0.0, 121.0], ["q2_range_deg", "outside the device"]),
        ("q1_range_deg", [150.0, 150.0], ["q1_range_deg", "lower end"]),
        ("q2_range_deg", [100.0, 10.0], ["q2_range_deg", "lower end"]),
        ("torque_limit_Nm", [101.0, 50.0], ["torque_limit_Nm", "hip"]),
        ("torque_limit_Nm", [50.0, 100.5], ["torque_limit_Nm", "knee"]),
        ("torque_limit_Nm", [0.0, 50.0], ["torque_limit_Nm", "hip"]),
        ("torque_limit_Nm", [50.0, -5.0], ["torque_limit_Nm", "knee"]),
    ],
)
def test_safety_limits_lie_inside_the_device(field, value, words):
    """Ranges inside the device's range with lo < hi; torques in (0, device limit]."""
    refused(with_(f"safety.{field}", value), "safety", *words)


def test_safety_limits_at_the_device_edges_pass():
    """The device's own range and torque are the widest a preset may ask for."""
    s = PresetLimits(q1_range_deg=DEVICE_RANGE_DEG[0], q2_range_deg=DEVICE_RANGE_DEG[1],
                     torque_limit_Nm=DEVICE_TORQUE_LIMIT)  # fmt: skip
    assert s.torque_limit_Nm == DEVICE_TORQUE_LIMIT
    default = PresetLimits()
    for (lo, hi), (dlo, dhi) in zip((default.q1_range_deg, default.q2_range_deg), DEVICE_RANGE_DEG):
        assert dlo <= lo < hi <= dhi


def test_learned_a_hat_needs_eight_finite_numbers():
    """a_hat of the wrong length, or with an infinite entry, is refused naming learned.a_hat."""
    data = json.loads(dump_preset(full_preset()))
    refused(with_("learned.a_hat", [1.0] * 7, data), "learned.a_hat")
    refused(with_("learned.a_hat", [1.0] * 9, data), "learned.a_hat")
    text = dump_preset(full_preset()).replace('"a_hat": [\n      0.9,', '"a_hat": [\n      1e999,')
    assert "1e999" in text
    refused(text, "learned.a_hat")


def test_learned_a_hat_nan_refused_by_the_model():
    """Built in code (not from a file), a NaN in â is refused too, naming a_hat."""
    ok = full_preset().learned.model_dump()
    with pytest.raises(ValidationError, match="a_hat"):
        LearnedCompensation.model_validate({**ok, "a_hat": (math.nan,) + ok["a_hat"][1:]})


@pytest.mark.parametrize("h", ["0123456789ABCDEF" * 4, "a" * 63, "a" * 65, "g" * 64, "a" * 64 + "\n", ""])
def test_learned_path_hash_format(h):
    """path_hash is 64 lower-case hex digits, nothing around them."""
    data = json.loads(dump_preset(full_preset()))
    refused(with_("learned.path_hash", h, data), "learned.path_hash")


def test_learned_context_ranges():
    """The learned block's lengths, time and RMS have ranges of their own."""
    data = json.loads(dump_preset(full_preset()))
    refused(with_("learned.thigh_length", 0.9, data), "learned.thigh_length")
    refused(with_("learned.learning_time_s", -1.0, data), "learned.learning_time_s")
    refused(with_("learned.final_rms_d_m", 1.5, data), "learned.final_rms_d_m")


@pytest.mark.parametrize("field", ["thigh_length", "shank_length"])
def test_lengths_must_match_the_simulated_patient(field):
    """With a simulated patient, l1 and l2 are that patient's (a mismatch names the field)."""
    data = json.loads(dump_preset(full_preset()))
    refused(with_(field, data[field] + 0.01, data), field, "simulated patient")


def test_simulated_patient_without_anthropometry_means_the_table1_leg():
    """A patient of the default body has the Table 1 leg: the default lengths match, others do not."""
    base = with_("simulated_patient", PatientModel().model_dump(mode="json"))
    assert parse_preset(json.dumps(base)).simulated_patient == PatientModel()
    refused(with_("thigh_length", 0.45, base), "thigh_length")


@pytest.mark.parametrize("version", [3, 0, "2", None])
def test_unknown_schema_version_is_refused(version):
    """Versions other than 1 and 2 (or a string) are not known."""
    refused(with_("schema_version", version), "not known")


def test_missing_schema_version_is_refused():
    """A file without a schema_version is of no known version."""
    data = shipped_dict()
    del data["schema_version"]
    refused(data, "not known")


def test_boolean_schema_version_is_refused():
    """schema_version true is not version 1."""
    refused(with_("schema_version", True), "not known")


def test_unknown_version_error_names_the_source():
    """Like every other parse error, the unknown-version error names the file it came from."""
    with pytest.raises(PresetError, match="patient-x.json"):
        parse_preset(json.dumps(with_("schema_version", 3)), "patient-x.json")


def test_too_large_text_is_refused_before_parsing():
    """More than MAX_FILE_BYTES is refused as too large, even if it is a valid preset padded with spaces."""
    refused("x" * (MAX_FILE_BYTES + 1), "larger than")
    padded = (SHIPPED / "default.json").read_text() + " " * MAX_FILE_BYTES
    refused(padded, "larger than")
    refused(padded.encode(), "larger than")


@pytest.mark.parametrize("text, kind", [("[1, 2]", "list"), ("null", "NoneType"), ('"x"', "str"), ("3", "int")])
def test_non_object_json_is_refused(text, kind):
    """A preset is a JSON object."""
    refused(text, "JSON object", kind)


@pytest.mark.parametrize("text", ["", "{", "{not json}", "\xff\xfe".encode("latin-1"), b"\x00\x01"])
def test_malformed_text_is_refused(text):
    """Text that is not JSON gives a clear PresetError (not a JSONDecodeError)."""
    refused(text, "not valid JSON")


def test_error_names_the_source():
    """The source label leads the message."""
    with pytest.raises(PresetError, match="^my-file: "):
        parse_preset("[]", "my-file")


# -- migration --------------------------------------------------------------------------------


V1 = {
    "schema_version": 1, "patient_id": "old-7", "display_name": "Old layout", "thigh_length": 0.46,
    "shank_length": 0.41, "K_ft": 60.0, "K_dt": 120.0, "K_dn": 150.0, "D_t": 0.04, "D_n": 0.0003, "n": 3,
    "assistance_pct": 70, "notes": "from v1",
}  # fmt: skip


def test_migrate_from_version_1():
    """Flat gains become the gains block, assistance_pct a fraction; no learned block."""
    p = parse_preset(json.dumps(V1))
    assert p.schema_version == 2
    g = p.gains
    assert (g.tangential_push, g.tangential_damping, g.normal_damping) == (60.0, 120.0, 150.0)
    assert (g.tunnel_half_width, g.normal_scale, g.normal_exponent) == (0.04, 0.0003, 3)
    assert p.assistance == pytest.approx(0.7)
    assert p.learned is None
    assert (p.patient_id, p.thigh_length, p.shank_length, p.notes) == ("old-7", 0.46, 0.41, "from v1")
    assert p.safety == PresetLimits()
    assert g.adaptation == FieldGains().adaptation  # v1 had no adaptation: the default one


def test_migrate_returns_a_new_dict():
    """migrate leaves its input alone and writes the current version."""
    before = copy.deepcopy(V1)
    out = migrate(V1)
    assert V1 == before
    assert out["schema_version"] == SCHEMA_VERSION
    assert not {"K_ft", "K_dt", "K_dn", "D_t", "D_n", "n", "assistance_pct"} & set(out)
    v2 = shipped_dict()
    assert migrate(v2) == v2 and migrate(v2) is not v2


def test_migrate_v1_without_assistance_keeps_the_default():
    """A v1 file without assistance_pct gets full assistance and the default gains for missing keys."""
    data = {k: v for k, v in V1.items() if k not in ("assistance_pct", "K_dn")}
    p = parse_preset(json.dumps(data))
    assert p.assistance == 1.0
    assert p.gains.normal_damping == FieldGains().normal_damping
    assert p.gains.tangential_push == 60.0


def test_migrated_v1_is_still_validated():
    """Migration does not bypass validation: an even n or 150 % is refused, naming the v2 field."""
    refused({**V1, "n": 2}, "gains.normal_exponent")
    refused({**V1, "assistance_pct": 150}, "assistance")
    refused({**V1, "K_xx": 1.0}, "K_xx")


def test_migrated_v1_round_trips_as_v2():
    """A migrated preset dumps as version 2 and reads back equal."""
    p = parse_preset(json.dumps(V1))
    text = dump_preset(p)
    assert json.loads(text)["schema_version"] == 2
    assert parse_preset(text) == p


# -- learned compensation ---------------------------------------------------------------------


def learned_on(path: GaitPath, l1: float = L1, l2: float = L2, **change: object) -> LearnedCompensation:
    fields = dict(
        a_hat=(0.5, 0.1, 0.05, 1.0, 5.0, 1.0, 2.0, 20.0), thigh_length=l1, shank_length=l2,
        path_id=PathChoice().path_id, path_hash=path_hash(path), gains=FieldGains(),
        learned_at=dt.datetime(2026, 1, 1, tzinfo=UTC), learning_time_s=60.0, final_rms_d_m=0.003,
    )  # fmt: skip
    return LearnedCompensation(**{**fields, **change})


def test_matches_the_same_context(path):
    """Same l1, l2 and path: nothing differs, â may warm-start."""
    assert learned_on(path).matches(L1, L2, path) == []
    assert learned_on(path).matches(L1 + 1e-7, L2, path) == []


def test_matches_reports_each_difference(path):
    """A different thigh, shank or path is each reported."""
    learned = learned_on(path)
    slow = built("Slow")
    assert [m.split()[0] for m in learned.matches(0.50, L2, path)] == ["thigh"]
    assert [m.split()[0] for m in learned.matches(L1, 0.42, path)] == ["shank"]
    out = learned.matches(L1, L2, slow)
    assert len(out) == 1 and out[0].startswith("path normative:Free")
    assert len(learned.matches(0.50, 0.42, slow)) == 3


def test_within_bounds(path):
    """Estimates outside the adaptation box are listed; no box means nothing is outside."""
    inside = learned_on(path)
    assert inside.within_bounds(FieldGains()) == []
    outside = learned_on(path, a_hat=(5.0, 0.1, 0.05, 1.0, 5.0, 1.0, 2.0, -200.0))
    out = outside.within_bounds(FieldGains())
    assert len(out) == 2 and out[0].startswith("a1 = 5") and out[1].startswith("a8 = -200")
    assert FieldGains.paper().adaptation.lower_bound is None
    assert outside.within_bounds(FieldGains.paper()) == []


# -- paths ------------------------------------------------------------------------------------


@pytest.mark.parametrize("group, l1, l2", [("Free", L1, L2), ("Slow", 0.46, 0.42)])
def test_build_path_at_scaling_one_is_the_normative_path(group, l1, l2):
    """Scaling 1 builds exactly GaitPath.normative for the group and leg."""
    mine = built(group, 1.0, l1, l2)
    ref = GaitPath.normative(l1, l2, speed_group=group)
    np.testing.assert_array_equal(mine.sample(512), ref.sample(512))
    assert mine.length == ref.length
    assert path_hash(mine) == path_hash(ref)


def test_build_path_keeps_the_thigh_convention():
    """hip_flexion builds the hip_flexion normative path, a different one."""
    hip = build_path(PathChoice(thigh_convention="hip_flexion"), L1, L2)
    ref = GaitPath.normative(L1, L2, thigh_convention="hip_flexion")
    np.testing.assert_array_equal(hip.sample(512), ref.sample(512))
    assert path_hash(hip) != path_hash(built())


@functools.cache
def built(group: str = "Free", scaling: float = 1.0, l1: float = L1, l2: float = L2) -> GaitPath:
    """build_path of a normative choice (cached: a build takes about a second)."""
    return build_path(PathChoice(speed_group=group, scaling=scaling), l1, l2)


def _angle_ranges(p: GaitPath) -> np.ndarray:
    q = inverse_kinematics(p.l1, p.l2, p.sample(512))
    q[:, 0] = np.unwrap(q[:, 0])
    return np.ptp(q, axis=0)


def test_scaling_shrinks_and_grows_the_excursion():
    """Scaling 0.8 shrinks both joints' angle ranges and the loop; 1.2 grows them."""
    base, small, big = (built(scaling=s) for s in (1.0, 0.8, 1.2))
    r0, r_small, r_big = _angle_ranges(base), _angle_ranges(small), _angle_ranges(big)
    assert np.all(r_small < 0.95 * r0) and np.all(r_small > 0.7 * r0)
    assert np.all(r_big > 1.05 * r0)
    assert small.length < base.length < big.length
    assert "× 0.8" in small.source


def test_build_path_of_a_custom_file(tmp_path, path):
    """custom_file builds the path from the user's CSV, as GaitPath.from_csv does."""
    table = normative_table("Free")
    csv_path = tmp_path / "gait.csv"
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["cycle_pct", "hip_flexion_deg", "knee_flexion_deg"])
        w.writerows(zip(table["cycle_pct"], table["hip_flexion_deg"], table["knee_flexion_deg"]))
    choice = PathChoice(custom_file=str(csv_path))
    built = build_path(choice, L1, L2)
    np.testing.assert_array_equal(built.sample(256), GaitPath.from_csv(csv_path, L1, L2).sample(256))
    assert choice.path_id == str(csv_path)
    assert path_hash(built) != path_hash(path)  # hip flexion, not thigh-vs-vertical: another path


def test_path_hash_is_stable_and_tells_paths_apart(path):
    """The same choice hashes the same every time (a fresh build too); groups, legs and scalings hash differently."""
    h = path_hash(built())
    assert len(h) == 64 and all(c in "0123456789abcdef" for c in h)
    fresh = build_path(PathChoice(), L1, L2)  # not the cached object: built again from the gait data
    assert fresh is not built() and path_hash(fresh) == h
    assert path is not built() and path_hash(path) == h  # the session's GaitPath.normative(), built apart
    assert len({h, path_hash(built("Slow")), path_hash(built("Fast"))}) == 3
    assert path_hash(built("Slow", 1.0, 0.46, 0.42)) != path_hash(built("Slow"))
    assert path_hash(built(scaling=0.8)) != h


def test_path_id_reads_the_choice():
    """path_id names the group, convention and scaling."""
    assert PathChoice(speed_group="Slow", scaling=0.8).path_id == "normative:Slow:thigh_vs_vertical:x0.8"


# -- shipped presets --------------------------------------------------------------------------


SHIPPED_NAMES = sorted(p.stem for p in SHIPPED.glob("*.json"))


def test_the_expected_presets_are_shipped():
    """default, the two paper presets and the examples are shipped."""
    assert {"default", "paper-fig5", "paper-fig6"} <= set(SHIPPED_NAMES)
    assert PresetStore(SHIPPED).names() == SHIPPED_NAMES


@pytest.mark.parametrize("name", SHIPPED_NAMES)
def test_shipped_presets_load_and_are_in_canonical_form(name):
    """Each shipped file loads, is version 2, and is exactly what dump_preset writes for it."""
    text = (SHIPPED / f"{name}.json").read_text()
    p = parse_preset(text, name)
    assert json.loads(text)["schema_version"] == SCHEMA_VERSION
    assert dump_preset(p) == text
    if p.simulated_patient is not None:
        leg = p.simulated_patient.leg_params()
        assert abs(p.thigh_length - leg.thigh_length) <= 1e-6


@pytest.mark.parametrize("name", ["default", "natural", "paper-fig6", "paper-fig5", "paper"])
def test_gain_set_names_and_preset_names_mean_the_same(name):
    """A preset named like a core gain set carries exactly that set (``paper`` is ``paper-fig6``)."""
    assert PresetStore(SHIPPED).load(name).gains == FieldGains.named(name)


def test_paper_is_paper_fig6():
    """The core's ``paper`` set equals the paper-fig6 preset's gains, and the store resolves the alias."""
    store = PresetStore(SHIPPED)
    assert FieldGains.named("paper") == store.load("paper-fig6").gains
    assert store.load("paper") == store.load("paper-fig6")
    assert "paper" not in store.names()


def test_a_file_written_before_forgetting_and_entrainment_loads_as_it_ran():
    """Version-2 files from before the adaptation's forgetting and the patient's entrainment: no forgetting (Eq. 33,
    as they ran), and the patient at the default coupling."""
    data = json.loads((SHIPPED / "example-patient-a.json").read_text())
    for key in ("forgetting_rate", "forgetting_target", "forgetting_on_hardware"):
        del data["gains"]["adaptation"][key]
    del data["simulated_patient"]["entrainment"]
    p = parse_preset(json.dumps(data), "old")
    assert not p.gains.adaptation.forgets and not p.gains.adaptation.forgetting_on_hardware
    assert p.simulated_patient is not None and p.simulated_patient.entrainment == PatientModel().entrainment
