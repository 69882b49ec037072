"""Why a link fault latched on a device, in words a clinician can act on.

A lost link (WATCHDOG) and a device that reports its own watchdog (DEVICE_FAULT with
COMMAND_TIMEOUT) are told apart from a stalled host: the text gives the age that tripped beside the
device's declared gap, the gaps the device's state stream had over the last minute and the loop's
own stalls (``gaps.GapRecord`` summaries of ``HardwareLink.gaps`` and ``LoopTiming.stalls``).
"""

from __future__ import annotations

from exoffc_core.safety.supervise import Fault, FaultEvent


def _gaps(summary: dict | None, what: str) -> str:
    if not summary:
        return ""
    n, over = summary["count"], summary["over_ms"]
    if n == 0:
        return f"{what}: no gap over {over:.0f} ms in the last {summary['window_s']:.0f} s"
    return (f"{what}: {n} gap{'s' if n != 1 else ''} over {over:.0f} ms in the last {summary['window_s']:.0f} s, "
            f"the longest {summary['longest_ms']:.0f} ms")  # fmt: skip


def link_fault_text(event: FaultEvent | None, link: dict | None, stalls: dict | None, tick_gap: float,
                    host_stalled: bool) -> str:  # fmt: skip
    """The explanation to add to a latched fault on a device plant ("" when there is none to give).

    Args:
        event: The first latching fault's event.
        link: ``HardwareLink.link_status()`` (its ``gaps`` and ``device`` entries are read).
        stalls: ``LoopTiming.stalls.summary(now)``: the loop's own late ticks.
        tick_gap: [s] wall time between the start of the tick that latched it and the tick before.
        host_stalled: That tick was a LOOP_STALL (the loop's decision).
    """
    if event is None or link is None:
        return ""
    device = link.get("device") or {}
    parts: list[str] = []
    if event.cause == Fault.WATCHDOG:
        parts.append(f"no state from the device for {event.value * 1e3:.0f} ms: the link counts as lost after "
                     f"{(event.limit or 0.0) * 1e3:.0f} ms (the device declares gaps up to "
                     f"{device.get('state_gap_ms', 0.0):.0f} ms)")  # fmt: skip
        parts.append(_gaps(link.get("gaps"), "its states"))
    elif event.cause == Fault.DEVICE_FAULT:
        bits = link.get("fault_bits") or []
        if not bits:
            return ""
        said = f"the device reports {', '.join(bits)}"
        if "COMMAND_TIMEOUT" in bits:
            said += (f" (its own watchdog: no command from this host for {device.get('command_timeout_ms', 0.0):.0f}"
                     " ms)")  # fmt: skip
        parts.append(said)
    else:
        return ""
    parts.append(_gaps(stalls, "this loop's own ticks"))
    if host_stalled:
        parts.append(f"this tick came {tick_gap * 1e3:.0f} ms after the last one: the host itself had stalled")
    return "; ".join(p for p in parts if p)


__all__ = ["link_fault_text"]
