"""A loop status (``ControlLoop.status()``) as the dashboard's texts: the link, the source line, the fault
banner and log, why Arm would be refused. Pure functions of the status, in the dashboard's units."""

from __future__ import annotations

import dataclasses
import html
import math

from exoffc_app.logic.source_switch import SourceSwitch
from exoffc_core.control.gains import FieldGains, steps_per_minute
from exoffc_core.model.reference_demand import ReferenceTorques
from exoffc_core.runtime.status import LoopStatus

LOG_ROWS = 10


def _num(x: object, fmt: str = ".1f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    try:
        return format(x, fmt)
    except (TypeError, ValueError):
        return str(x)


def _pair(x: object, fmt: str = ".1f") -> str:
    if x is None:
        return "—"
    if isinstance(x, (list, tuple)):
        return ", ".join(_num(v, fmt) for v in x)
    return _num(x, fmt)


def _names(bits: object) -> str:
    return ", ".join(str(b) for b in bits) if isinstance(bits, (list, tuple)) and bits else "none"


NOT_REJECTIONS = ("sent", "accepted", "hello", "config_repeat", "seq_gap", "reply_timeout")
"""Link counters that are not rejected frames (sent, accepted, the session's set-up, gaps)."""
MISSING = ("seq_gap", "reply_timeout")
"""Device frames that never arrived (gaps in its sequence) and replies that came too late."""


def gaps_line(link: dict) -> str:
    """The gaps in the device's state stream over the last minute (a late state gets zero torque, STALE)."""
    g = link.get("gaps") or {}
    if not g:
        return "State gaps: —"
    n = int(g.get("count") or 0)
    head = f"State gaps over {_num(g.get('over_ms'), '.0f')} ms in the last {_num(g.get('window_s'), '.0f')} s: **{n}**"
    if n:
        head += f" · longest {_num(g.get('longest_ms'), '.1f')} ms · last {_num(g.get('last_ago_s'), '.0f')} s ago"
    return head + f" · longest since the link opened {_num(g.get('longest_ever_ms'), '.1f')} ms"


def link_markdown(status: LoopStatus) -> str:
    """The link status of a hardware session (1 Hz); a one-liner for the simulated leg."""
    link = status.link
    if not status.on_hardware or link is None:
        return "Simulated leg: no link." if not status.on_hardware else "**Hardware**: no link status yet."
    q = link.get("quality") or {}
    dev = link.get("device") or {}
    health = "⚠️ **STALE** (no valid state frame within the timeout)" if link.get("stale") else "● **connected**"
    counts = link.get("counters") or {}
    rejected = " · ".join(f"{k} {v}" for k, v in sorted(counts.items()) if k not in NOT_REJECTIONS and v) or "none"
    missing = " · ".join(f"{k} {counts[k]}" for k in MISSING if counts.get(k)) or "none"
    lo, hi = dev.get("q_min_deg"), dev.get("q_max_deg")
    joints = list(dev.get("joint_order") or ("hip", "knee"))
    rom = "; ".join(
        f"{j} [{_num(lo[i] if lo else None)}, {_num(hi[i] if hi else None)}]" for i, j in enumerate(joints[:2])
    )
    return "\n".join([
        f"**Hardware** udp://{link.get('address')} · {link.get('mode', '—')} · session {link.get('session_id', '—')}",
        "",
        f"{health} · last valid state **{_num(link.get('age_ms'))} ms** ago",
        "",
        "| rate [Hz] | loss [%] | latency mean / p99 [ms] | jitter [ms] | sent / accepted |",
        "|---|---|---|---|---|",
        (f"| {_num(q.get('rate_hz'))} | {_num(q.get('loss_pct'), '.2f')} | {_num(q.get('latency_ms'), '.2f')} / "
         f"{_num(q.get('latency_p99_ms'), '.2f')} | {_num(q.get('jitter_ms'), '.2f')} | "
         f"{_num(q.get('sent'), 'd')} / {_num(q.get('accepted'), 'd')} |"),
        "",
        f"Rejected frames by reason: {rejected}",
        "",
        f"Missing and late: {missing}",
        "",
        gaps_line(link),
        "",
        (f"**Device**: rate {_num(dev.get('rate_hz'), '.0f')} Hz · joint order {', '.join(joints)} · "
         f"signs {_pair(dev.get('signs'), '+.0f')} · offsets [deg] {_pair(dev.get('offsets_deg'))}"),
        "",
        f"Device limits: range [deg] {rom} · torque [N·m] {_pair(dev.get('torque_limit_Nm'))}",
        "",
        (f"Device timing: declares state gaps up to **{_num(dev.get('state_gap_ms'), '.0f')} ms** (the link is lost "
         f"after that) · its own watchdog {_num(dev.get('command_timeout_ms'), '.0f')} ms"),
        "",
        f"Device status: {_names(link.get('status_bits'))} · device faults: {_names(link.get('fault_bits'))}",
    ])  # fmt: skip


def source_markdown(status: LoopStatus, switch: SourceSwitch | None) -> str:
    now = (
        "**Source now**: "
        f"{switch.describe() if switch else ('hardware' if status.on_hardware else 'the simulated leg')}"
    )
    if switch is not None and switch.busy:
        now += " · switching…"
    last = switch.last if switch is not None else None
    if last is None:
        return now
    return f"{now}\n\n{'✓' if last.ok else '❌ **Connect failed**:'} {last.message}"


def latched_names(status: LoopStatus) -> list[str]:
    latched = status.safety.latched
    return [n for n in str(latched).split("|") if n and n != "NONE"]


def first_latching_event(status: LoopStatus) -> dict | None:
    """The fault log event that latched the fault holding now (the earliest of the latched causes).

    A latched cause raises no new event until reset, so each cause's newest event is the one that
    latched it; the first of those is the cause of the stop.
    """
    names = set(latched_names(status))
    newest: dict[str, tuple[int, dict]] = {}
    for i, e in enumerate(status.fault_log):
        if e.get("cause") in names:
            newest[e["cause"]] = (i, e)
    if not newest:
        return None
    return min(newest.values(), key=lambda ie: (ie[1].get("time", 0.0), ie[0]))[1]


def _value(e: dict) -> str:
    """An event's value and limit in the dashboard's units (degrees, milliseconds)."""
    quantity, v, lim = str(e.get("quantity", "")), e.get("value"), e.get("limit")
    scale, unit, name = 1.0, "", quantity
    if "[rad/s]" in quantity:
        scale, unit, name = math.degrees(1.0), " deg/s", quantity.replace(" [rad/s]", "")
    elif "[rad]" in quantity:
        scale, unit, name = math.degrees(1.0), " deg", quantity.replace(" [rad]", "")
    elif quantity.endswith("[s]"):
        scale, unit, name = 1e3, " ms", quantity.replace(" [s]", "")

    def f(x):  # NaN is shown as "nan": it is what the sensor said
        return "—" if x is None else format(float(x) * scale, ".4g")

    return f"{name} = {f(v)}{unit}" + ("" if lim is None else f" (limit {f(lim)}{unit})")


def fault_is_latched(status: LoopStatus) -> bool:
    return bool(latched_names(status) or status.stop_latched or status.fault)


def fault_banner_html(status: LoopStatus) -> str:
    """Red banner of the latched fault (empty when none): its cause, then what to do."""
    if not fault_is_latched(status):
        return ""
    e = first_latching_event(status)
    if e is not None:
        joint = f" · {e['joint']}" if e.get("joint") else ""
        cause = f"{e.get('cause')}{joint}: {_value(e)}"
        device_bits = (status.link or {}).get("fault_bits") or []
        if str(e.get("cause", "")).startswith("DEVICE_") and device_bits:
            cause += f" (device reports {', '.join(map(str, device_bits))})"
    else:
        cause = str(status.fault or "|".join(latched_names(status)) or "fault")
    lines = [f"⛔ FAULT LATCHED — {html.escape(cause)}"]
    text = status.fault
    if text and e is not None and text != e.get("text"):  # the loop's own words, when they say more
        lines.append(f"<span style='font-weight:400'>{html.escape(str(text))}</span>")
    if len(latched_names(status)) > 1:
        lines.append(f"<span style='font-weight:400'>latched: {html.escape(' | '.join(latched_names(status)))}</span>")
    lines.append("Torque is zero. Remove the cause, press <b>Reset fault</b>, then <b>Arm</b>.")
    return (
        "<div style='color:#b00020;background:#fdecee;border:2px solid #b00020;border-radius:6px;"
        "padding:6px 10px;font-weight:600;font-size:0.9em'>" + "<br>".join(lines) + "</div>"
    )


def arm_note(status: LoopStatus) -> str:
    """Armed or not, and why Arm would be refused now (a latched fault is the banner's to say)."""
    block = status.safety.arm_block
    if status.armed:
        return "**Armed** on " + ("hardware" if status.on_hardware else "the simulated leg")
    if fault_is_latched(status):
        return "Disarmed: torque is zero."
    return f"Disarmed. **Arm is refused now**: {block}" if block else "Disarmed: torque is zero until Arm."


def fault_log_markdown(status: LoopStatus, rows: int = LOG_ROWS, now: float | None = None) -> str:
    """The last ``rows`` fault events, newest first; with ``now`` (the loop's clock [s]), how long ago."""
    events = list(status.fault_log)[-rows:]
    if not events:
        return "**Fault log**: no faults."
    lines = ["**Fault log** (newest first)", "", "| time [s] | ago [s] | cause | joint | value (limit) |",
             "|---|---|---|---|---|"]  # fmt: skip
    for e in reversed(events):
        t = e.get("time")
        ago = None if now is None or t is None or not 0.0 <= now - t < 1e6 else now - t
        joint = e.get("joint") or "—"
        lines.append(f"| {_num(t, '.3f')} | {_num(ago, '.1f')} | {e.get('cause')} | {joint} | {_value(e)} |")
    return "\n".join(lines)


@dataclasses.dataclass(frozen=True)
class PathTiming:
    """What the loop's path says about its timing: the range of its speed profile's shape g(σ) [m per cycle] (the
    natural timing's speed range is the cadence times it) and the highest cadence it was made for [cycles/s]
    (``GaitPath.highest_cadence``; None: no limit of its own)."""

    shape_range: tuple[float, float] = (math.nan, math.nan)
    highest_cadence: float | None = None


def timing_text(gains: FieldGains, timing: PathTiming, demand: ReferenceTorques | None = None,
                torque_limit: tuple[float, float] | None = None) -> str:  # fmt: skip
    """The field's timing for the Assistance tab: the constant free speed, or the cadence with its cycle time, the
    speed range c(σ) = f g(σ) spans and the highest cadence the path was made for (``timing``), and with ``demand``
    (the path's reference torques for a nominal leg) and the ``torque_limit`` (hip, knee) what that cadence asks."""
    if gains.cadence is None:
        return f"Constant speed c = K_ft / K_dt = **{gains.free_speed:.3f} m/s**"
    lo, hi = (gains.cadence * g for g in timing.shape_range)
    text = (f"Natural timing: **{gains.steps_per_min:.0f} steps/min**, gait cycle **{1.0 / gains.cadence:.2f} s**; "
            f"the field's speed c(σ) {_num(lo, '.2f')}–{_num(hi, '.2f')} m/s (K_ft not used)")  # fmt: skip
    if timing.highest_cadence is not None:
        text += f"; this path was made for up to **{steps_per_minute(timing.highest_cadence):.1f} steps/min**"
    if demand is None or torque_limit is None:
        return text
    hip, knee = demand.peak(gains.cadence)
    highest = steps_per_minute(demand.highest_cadence(torque_limit))
    over = hip > torque_limit[0] or knee > torque_limit[1]
    asks = (f"The path itself asks **{hip:.0f} N·m** at the hip and {knee:.0f} N·m at the knee at this cadence "
            f"(walked exactly, a Table 1 leg); the torque limits ({torque_limit[0]:g}, {torque_limit[1]:g} N·m) are "
            f"reached at **{highest:.0f} steps/min**")  # fmt: skip
    if over:
        asks = f"⚠ {asks}: above it the loop limits the torque at the tight turn and tracks worse"
    return f"{text}\n\n{asks}."
