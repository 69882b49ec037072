"""The dashboard's status texts (``exoffc_app.views.status_text``), from fake loop statuses: the link status, the
fault banner and the fault log show what the loop status says, in the dashboard's units."""

from __future__ import annotations

from stand_ins import edit, fake_status

from exoffc_app.views.status_text import (
    PathTiming,
    arm_note,
    fault_banner_html,
    fault_is_latched,
    fault_log_markdown,
    first_latching_event,
    link_markdown,
    timing_text,
)
from exoffc_core.control.gains import FieldGains
from exoffc_core.model.leg_model import LegParams, parameter_vector
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.model.reference_demand import reference_torques

SIM_STATUS = fake_status()
LINK = {
    "address": "127.0.0.1:9000", "mode": "lockstep", "session_id": 4242, "stale": False, "age_ms": 0.84,
    "quality": {"rate_hz": 998.6, "loss_pct": 0.25, "latency_ms": 0.31, "latency_p99_ms": 1.27, "jitter_ms": 0.08,
                "sent": 5000, "accepted": 4987},
    "counters": {"sent": 5000, "accepted": 4987, "bad_crc": 3, "duplicate": 2, "out_of_order": 1},
    "device": {"rate_hz": 1000.0, "joint_order": ["hip", "knee"], "signs": [1, -1], "offsets_deg": [180.0, 0.5],
               "q_min_deg": [120.0, 0.0], "q_max_deg": [200.0, 95.0], "torque_limit_Nm": [40.0, 30.0],
               "state_gap_ms": 100.0, "command_timeout_ms": 20.0},
    "gaps": {"over_ms": 10.0, "window_s": 60.0, "count": 3, "longest_ms": 13.14, "last_ms": 11.0, "last_ago_s": 4.2,
             "longest_ever_ms": 27.5},
    "status_bits": ["ENABLED", "CALIBRATED"], "fault_bits": [],
}  # fmt: skip
HW_STATUS = fake_status(source="hardware", armed=False, link=LINK)


def event(time: float, cause: str, joint: str | None, value: float, limit: float | None, quantity: str) -> dict:
    return {"time": time, "cause": cause, "joint": joint, "value": value, "limit": limit, "quantity": quantity,
            "text": f"t={time:.6f} s {joint + ' ' if joint else ''}{cause}: {quantity} = {value:.6g}"}  # fmt: skip


# -- texts ----------------------------------------------------------------------------------------
def test_link_status_shows_quality_counters_and_the_device() -> None:
    text = link_markdown(HW_STATUS)
    for part in ("udp://127.0.0.1:9000", "lockstep", "4242", "connected", "0.8 ms", "998.6", "0.25", "0.31 / 1.27",
                 "0.08", "5000 / 4987", "bad_crc 3", "duplicate 2", "out_of_order 1", "joint order hip, knee",
                 "signs +1, -1", "offsets [deg] 180.0, 0.5", "hip [120.0, 200.0]", "knee [0.0, 95.0]",
                 "torque [N·m] 40.0, 30.0", "ENABLED, CALIBRATED", "device faults: none",
                 "State gaps over 10 ms in the last 60 s: **3** · longest 13.1 ms · last 4 s ago",
                 "longest since the link opened 27.5 ms", "declares state gaps up to **100 ms**",
                 "its own watchdog 20 ms"):  # fmt: skip
        assert part in text, part
    assert "sent 5000" not in text, "sent and accepted are not rejection reasons"


def test_link_status_when_stale_or_without_figures_or_simulated() -> None:
    stale = {**LINK, "stale": True, "age_ms": None, "quality": {k: None for k in LINK["quality"]}, "counters": {}}
    text = link_markdown(edit(HW_STATUS, link=stale))
    assert "STALE" in text and "— ms" in text and "| — | — | — / — | — | — / — |" in text
    assert "Rejected frames by reason: none" in text
    assert link_markdown(SIM_STATUS) == "Simulated leg: no link."


def test_the_banner_names_the_first_latching_event_and_says_reset_then_arm() -> None:
    log = [event(1.0, "TORQUE_LIMIT", "hip", 55.0, 40.0, "tau_cmd [N·m]"),
           event(2.0, "NONFINITE_STATE", "hip", float("nan"), None, "q or qd"),
           event(2.0, "DEVICE_FAULT", None, 1.0, None, "device_fault"),
           event(2.5, "WATCHDOG", None, 0.031, 0.02, "t - last_valid_state_t [s]")]  # fmt: skip
    status = edit(HW_STATUS, fault=log[1]["text"], fault_log=log,
              safety={"latched": "NONFINITE_STATE|DEVICE_FAULT|WATCHDOG", "faults_now": "NONE",
                         "arm_block": "a fault is latched"})  # fmt: skip
    assert first_latching_event(status) is log[1]
    banner = fault_banner_html(status)
    assert "NONFINITE_STATE · hip: q or qd = nan" in banner
    assert "Reset fault</b>, then <b>Arm" in banner and "#b00020" in banner
    assert "NONFINITE_STATE | DEVICE_FAULT | WATCHDOG" in banner
    assert fault_is_latched(status) and arm_note(status) == "Disarmed: torque is zero.", "the banner says why"


def test_a_device_fault_in_the_banner_names_the_device_fault_bits() -> None:
    log = [event(3.0, "DEVICE_FAULT", None, 1.0, None, "device_fault")]
    link = {**LINK, "fault_bits": ["ENCODER"]}
    status = edit(HW_STATUS, link=link, fault_log=log, safety={"latched": "DEVICE_FAULT", "arm_block": ""})
    assert "DEVICE_FAULT: device_fault = 1 (device reports ENCODER)" in fault_banner_html(status)


def test_the_banner_after_a_reset_shows_the_new_latch_not_an_old_one() -> None:
    log = [event(1.0, "WATCHDOG", None, 0.05, 0.02, "t - last_valid_state_t [s]"),
           event(9.0, "ROM_PAST", "knee", 1.7453, 1.6581, "q [rad]"),
           event(9.5, "WATCHDOG", None, 0.021, 0.02, "t - last_valid_state_t [s]")]  # fmt: skip
    status = edit(HW_STATUS, fault_log=log, safety={"latched": "WATCHDOG|ROM_PAST", "arm_block": ""})
    assert first_latching_event(status) is log[1], "each cause's newest event latched it; the earliest of those first"
    assert "ROM_PAST · knee: q = 100 deg (limit 95 deg)" in fault_banner_html(status)
    watchdog = edit(HW_STATUS, fault_log=log[:1], safety={"latched": "WATCHDOG", "arm_block": ""})
    assert "WATCHDOG: t - last_valid_state_t = 50 ms (limit 20 ms)" in fault_banner_html(watchdog)


def test_no_fault_no_banner_and_a_stop_without_a_log_still_shows() -> None:
    assert fault_banner_html(HW_STATUS) == "" and not fault_is_latched(HW_STATUS)
    stop = edit(SIM_STATUS, fault="STOP pressed by client-2", stop_latched=True, armed=False)
    assert "STOP pressed by client-2" in fault_banner_html(stop)
    assert "<script>" not in fault_banner_html(edit(stop, fault="<script>x</script>")), "escaped"


def test_the_fault_log_shows_the_last_ten_newest_first_in_dashboard_units() -> None:
    log = [event(float(i), "TORQUE_LIMIT", "knee", 31.0 + i, 30.0, "tau_cmd [N·m]") for i in range(12)]
    log.append(event(12.0, "VELOCITY", "hip", 10.0, 8.7266, "qd [rad/s]"))
    text = fault_log_markdown(edit(HW_STATUS, fault_log=log), now=14.5)
    rows = [line for line in text.splitlines() if line.startswith("| ") and "time [s]" not in line]
    assert len(rows) == 10
    assert rows[0] == "| 12.000 | 2.5 | VELOCITY | hip | qd = 573 deg/s (limit 500 deg/s) |"
    assert rows[1] == "| 11.000 | 3.5 | TORQUE_LIMIT | knee | tau_cmd [N·m] = 42 (limit 30) |"
    assert "| 12.000 | — | VELOCITY" in fault_log_markdown(edit(HW_STATUS, fault_log=log)), "no clock, no age"
    assert "| 2.000 |" not in text and "| 3.000 |" in text
    assert fault_log_markdown(SIM_STATUS) == "**Fault log**: no faults."


def test_the_arm_note_says_why_arm_is_refused_when_no_fault_says_it() -> None:
    blocked = edit(HW_STATUS, safety={"latched": "NONE", "arm_block": "device limits narrower than the preset's"})
    assert arm_note(blocked) == "Disarmed. **Arm is refused now**: device limits narrower than the preset's"
    assert arm_note(HW_STATUS) == "Disarmed: torque is zero until Arm."
    assert arm_note(edit(HW_STATUS, armed=True)) == "**Armed** on hardware"


def test_timing_text_says_the_speed_or_the_cadence_with_its_cycle_and_speed_range():
    assert timing_text(FieldGains(), PathTiming((0.7, 2.6))) == "Constant speed c = K_ft / K_dt = **0.500 m/s**"
    text = timing_text(FieldGains.natural(60.0), PathTiming((0.7, 2.6)))
    assert "**60 steps/min**" in text and "**2.00 s**" in text and "0.35–1.30 m/s" in text
    assert "made for up to" not in text  # a path without a cadence limit of its own (the rounded reference)
    limited = timing_text(FieldGains.natural(42.0), PathTiming((0.7, 2.6), 51.3 / 120.0))
    assert "this path was made for up to **51.3 steps/min**" in limited


def test_timing_text_says_what_the_cadence_asks_of_the_torque_limit():
    """At 42 steps/min the whole step asks 74 N·m at the hip, within the limit; at 60, 170 N·m, over it, and the
    readout warns (``model.reference_demand``, tested against the path walked in time)."""
    path = build_path(PathChoice(reference="whole_step"), 0.494, 0.405)
    demand = reference_torques(path, parameter_vector(LegParams()))
    within = timing_text(FieldGains.natural(42.0), PathTiming((0.3, 2.8)), demand, (100.0, 100.0))
    assert "asks **74 N·m** at the hip" in within and "reached at **48 steps/min**" in within
    assert "⚠" not in within
    over = timing_text(FieldGains.natural(60.0), PathTiming((0.3, 2.8)), demand, (100.0, 100.0))
    assert over.startswith("Natural timing") and "⚠ The path itself asks **170 N·m**" in over
    assert "the loop limits the torque" in over
    # The limits are per joint: a device whose knee gives 10 N·m reaches it (at 43 steps/min) before the hip's 100.
    weak_knee = timing_text(FieldGains.natural(42.0), PathTiming((0.3, 2.8)), demand, (100.0, 10.0))
    assert "reached at **43 steps/min**" in weak_knee
    # Without the figures (a path they could not be made for) the readout is the timing alone.
    assert "asks" not in timing_text(FieldGains.natural(42.0), PathTiming((0.3, 2.8)), None, (100.0, 100.0))
