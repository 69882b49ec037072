"""The dashboard on a device over UDP, in a real browser, as a new user drives it.

One device emulator (``exoffc emulate --port P``, a real process; faults are typed on its stdin),
one dashboard in this process (its loop in a process of its own, as ``exoffc serve`` runs it),
started on the simulated leg, and two browser pages (Debian's Chromium, headless). The tests run
in order: pick Hardware, type the address, Connect, see the link, Arm, torque; a NaN from the
device latches a fault shown in red with its cause, torque zero; Reset fault, Arm, torque back;
STOP from the second page holds until Reset fault; killing the emulator shows the watchdog.
The last test runs ``exoffc serve --hardware`` itself.
"""

from __future__ import annotations

import os
import re
import select
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import Page, expect, sync_playwright
from playwright.sync_api import TimeoutError as PlaywrightTimeout
from test_dashboard_browser import (
    ARGS,
    CHROMIUM,
    FRAME_HZ,
    SCENE_HZ,
    SCREENSHOTS,
    SHIPPED,
    click_tab,
    gui_input,
    open_page,
    press,
    wait_until,
)

from exoffc_app.logic.source_switch import ADDRESS_LABEL
from exoffc_app.server import Dashboard
from exoffc_core.presets.store import PresetStore
from exoffc_core.realtime import DEVICE_PRIORITY
from exoffc_core.runtime.process import LoopConfig, ProcessClient
from exoffc_core.runtime.telemetry import column

pytestmark = [pytest.mark.browser, pytest.mark.realtime]

ROOT = Path(__file__).resolve().parents[2]
LISTENING = re.compile(r"exoffc emulator listening on udp://([0-9.]+):(\d+)")


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_line(proc: subprocess.Popen, pattern: re.Pattern, timeout: float = 30.0) -> re.Match:
    """The first line of ``proc``'s stdout matching ``pattern`` (fails on exit or timeout)."""
    deadline, seen = time.monotonic() + timeout, []
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()  # type: ignore[union-attr]
            if not line and proc.poll() is not None:
                break
            seen.append(line)
            if m := pattern.search(line):
                return m
    raise AssertionError(f"no line matching {pattern.pattern!r} (exit {proc.poll()}); got {seen!r}")


# Lockstep: Chromium's software rendering, the dashboard, the loop and the emulator share two
# cores here, and a free-running device's 10 ms host watchdog trips on the scheduler's pauses. A
# lockstep device moves only with commands, so the watchdog counts ticks; free-running is what
# tests/runtime/test_loop_hardware.py drives, fault by fault, without a browser. The emulator runs at
# real-time priority (below the loop's): a device has a processor of its own, this one shares two cores.
EMULATOR_ARGS = ("--lockstep", "--command-timeout", "1.0", "--realtime-priority", str(DEVICE_PRIORITY))


def start_emulator(port: int) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "exoffc_app.main", "emulate", "--port", str(port), *EMULATOR_ARGS],
                            cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)  # fmt: skip
    m = read_line(proc, LISTENING)
    assert int(m.group(2)) == port
    return proc


def stop_process(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    store_dir = tmp_path_factory.mktemp("presets")
    for f in SHIPPED.glob("*.json"):
        shutil.copy(f, store_dir / f.name)
    port = free_port(socket.SOCK_DGRAM)
    emulator = start_emulator(port)
    client = ProcessClient(LoopConfig(history_seconds=10.0))
    dashboard = Dashboard(client, host="127.0.0.1", port=0, store=PresetStore(store_dir),
                          frame_hz=FRAME_HZ, scene_hz=SCENE_HZ)  # fmt: skip
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            try:
                yield {"dashboard": dashboard, "browser": browser, "pages": {}, "emulator": emulator, "udp": port,
                       "client": client}  # fmt: skip
            finally:
                browser.close()
    finally:
        dashboard.close()
        client.close()
        stop_process(emulator)


def emulator_says(rig, line: str) -> None:
    """A fault command on the emulator's stdin; it acknowledges each with a line "ok ..." (or "error ...")."""
    rig["emulator"].stdin.write(line + "\n")
    rig["emulator"].stdin.flush()
    ack = read_line(rig["emulator"], re.compile(r"^(ok|error)\b"), timeout=10.0)
    assert ack.group(1) == "ok", f"the emulator refused {line!r}: {ack.string!r}"


def status(rig) -> dict:
    """The loop status as the dashboard last read it (5 Hz; what the pages show)."""
    session = rig["dashboard"].session
    session.refresh()
    return session.status


def torque_now(rig) -> np.ndarray:
    return np.asarray(rig["dashboard"].client.latest().tau)


def zero_torque_for(rig, seconds: float) -> None:
    """Every tick since the fault latched, and for ``seconds`` more, sent zero torque."""
    time.sleep(seconds)
    h = rig["dashboard"].client.history(10.0)
    latched = column(h, "latched") != 0
    # This fault's rows are the last run of latched ones: an earlier test's fault, reset and re-armed since,
    # can still be in the window (seen in CI: the STOP test's, a few seconds before the watchdog's).
    free = np.flatnonzero(~latched)
    since = int(free[-1]) + 1 if len(free) else 0
    assert latched[-1] and len(latched) - since > 5, "the fault holds"
    assert np.all(column(h, "tau")[since:] == 0.0), "zero torque since the fault latched"


def connect(page: Page, source: str, address: str = "") -> None:
    click_tab(page, "Hardware")
    combo = page.get_by_label("Source", exact=True)
    for _ in range(3):  # a click on a loaded machine may not open the list: open it again
        if combo.input_value() == source:
            break
        combo.click(no_wait_after=True)
        try:
            page.get_by_role("option", name=source).click(no_wait_after=True, timeout=10_000)
        except PlaywrightTimeout:
            continue
    expect(combo).to_have_value(source, timeout=10_000)
    if address:
        box = gui_input(page, ADDRESS_LABEL)
        box.click()
        box.press("Control+a")
        box.fill(address)
        box.press("Tab")
        expect(box).to_have_value(address)
    page.get_by_role("button", name="Connect").click(no_wait_after=True)


def link_rate_hz(page: Page) -> float:
    cell = page.locator("table", has_text="rate [Hz]").locator("td").first
    text = cell.inner_text(timeout=2_000).strip()
    return float(text) if re.fullmatch(r"[0-9.]+", text) else 0.0


def banner(page: Page):
    return page.get_by_text("FAULT LATCHED").first


def arm_and_see_torque(rig, page: Page, after: str) -> None:
    """Press Arm; torque must follow (the failure says which fault stopped it, and how loaded the machine is)."""
    page.get_by_role("button", name="Arm", exact=True).click()

    def torque_or_fault():
        if np.any(torque_now(rig) != 0.0):
            return True
        st = status(rig)
        if st.fault:
            raise AssertionError(f"no torque {after}: {st.fault} (load average {os.getloadavg()})")
        return False

    try:
        wait_until(torque_or_fault, f"torque {after}", 10.0)
    except AssertionError as exc:
        st = status(rig)
        raise AssertionError(f"{exc}; armed {st.armed}, arm_block {st.safety.arm_block!r}, "
                             f"page: {page.locator('body').inner_text()[:1200]!r}") from None  # fmt: skip


# -- the tests, in order --------------------------------------------------------------------------
def test_a_bad_address_and_an_absent_device_are_refused_and_the_simulation_runs_on(rig) -> None:
    page = open_page(rig, "holder")
    connect(page, "Hardware (UDP)", "127.0.0.1:70000")
    expect(page.get_by_text("Connect refused").first).to_be_visible(timeout=10_000)
    expect(page.get_by_text("port must be a whole number in 1–65535").first).to_be_visible()
    closed = free_port(socket.SOCK_DGRAM)  # nothing listens there
    connect(page, "Hardware (UDP)", f"127.0.0.1:{closed}")
    expect(page.get_by_text("Connect failed").first).to_be_visible(timeout=60_000)
    expect(page.get_by_text(f"could not connect to udp://127.0.0.1:{closed}").first).to_be_visible()
    expect(page.get_by_text("Still on the simulated leg").first).to_be_visible()
    st = status(rig)
    assert st.source == "simulated" and rig["dashboard"].config.hardware is None
    t0 = rig["dashboard"].client.latest().t
    wait_until(lambda: rig["dashboard"].client.latest().t > t0 + 0.3, "the simulation still running", 10.0)


def test_connect_to_the_emulator_shows_the_link_then_arm_gives_torque(rig) -> None:
    page = rig["pages"]["holder"]
    connect(page, "Hardware (UDP)", f"127.0.0.1:{rig['udp']}")
    expect(page.get_by_text(f"connected to udp://127.0.0.1:{rig['udp']}").first).to_be_visible(timeout=60_000)
    assert status(rig).source == "hardware"
    expect(page.get_by_text("connected", exact=True).first).to_be_visible(timeout=10_000)
    wait_until(lambda: link_rate_hz(page) > 0.0, "a link rate > 0 in the page", 10.0)
    body = page.locator("body").inner_text()
    assert "lockstep" in body or "free-running" in body, "the link mode"
    for part in ("latency mean / p99 [ms]", "jitter [ms]", "Rejected frames by reason", "joint order",
                 "offsets [deg]", "torque [N·m]", "Device status"):  # fmt: skip
        assert part in body, part
    assert np.all(torque_now(rig) == 0.0), "hardware starts disarmed"
    if banner(page).is_visible():  # a fault while connecting (the watchdog, on a loaded machine): as a user would
        page.get_by_role("button", name="Reset fault").click()
        expect(banner(page)).to_be_hidden(timeout=10_000)
    arm_and_see_torque(rig, page, "after Arm")
    expect(page.get_by_role("button", name="Disarm", exact=True)).to_be_visible(timeout=10_000)
    # Armed on hardware the source cannot change: disarm first.
    st = status(rig)
    assert st.armed, f"disarmed since Arm by {st.fault} (load average {os.getloadavg()})"
    connect(page, "Simulated leg")
    expect(page.get_by_text("Disarm first").first).to_be_visible(timeout=10_000)
    assert status(rig).source == "hardware"


def test_a_nan_from_the_device_latches_a_fault_shown_in_red_and_zero_torque(rig) -> None:
    page = rig["pages"]["holder"]
    emulator_says(rig, "nan=true")
    expect(banner(page)).to_be_visible(timeout=10_000)
    expect(page.get_by_text("NONFINITE_STATE").first).to_be_visible(timeout=10_000)
    expect(page.get_by_text("then Arm").first).to_be_visible()
    assert np.all(torque_now(rig) == 0.0)
    zero_torque_for(rig, 0.5)
    click_tab(page, "Hardware")
    expect(page.locator("table", has_text="cause").get_by_text("NONFINITE_STATE").first).to_be_visible(timeout=10_000)
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOTS / "hardware_fault.png"))
    emulator_says(rig, "clear")
    time.sleep(0.3)
    page.get_by_role("button", name="Reset fault").click()
    expect(banner(page)).to_be_hidden(timeout=10_000)
    assert np.all(torque_now(rig) == 0.0), "reset does not re-arm"
    arm_and_see_torque(rig, page, "after Reset fault and Arm")


def test_stop_from_a_second_page_holds_on_hardware_until_reset(rig) -> None:
    holder = rig["pages"]["holder"]
    viewer = open_page(rig, "viewer")
    expect(viewer.get_by_text("Read-only").first).to_be_visible(timeout=10_000)
    press(viewer, "STOP")
    wait_until(lambda: status(rig).stop_latched, "STOP in the loop", 10.0)
    for page in (holder, viewer):
        expect(banner(page)).to_be_visible(timeout=10_000)
        expect(page.get_by_text("STOPPED (latched)").first).to_be_visible(timeout=10_000)
    zero_torque_for(rig, 1.0)
    assert status(rig).source == "hardware"
    holder.get_by_role("button", name="Reset fault").click()
    wait_until(lambda: not status(rig).stop_latched, "STOP cleared")
    arm_and_see_torque(rig, holder, "after STOP, Reset fault and Arm")
    expect(banner(viewer)).to_be_hidden(timeout=10_000)
    viewer.context.close()  # one page renders from here on (two cores)


def test_a_dead_emulator_trips_the_watchdog_shown_in_the_page(rig) -> None:
    page = rig["pages"]["holder"]
    rig["emulator"].kill()
    rig["emulator"].wait(10.0)
    expect(banner(page)).to_be_visible(timeout=10_000)
    expect(page.get_by_text("WATCHDOG").first).to_be_visible(timeout=10_000)
    zero_torque_for(rig, 0.5)
    click_tab(page, "Hardware")
    expect(page.get_by_text("STALE").first).to_be_visible(timeout=10_000)


def test_exoffc_serve_hardware_starts_on_the_device_or_says_why_not(rig, tmp_path) -> None:
    udp = free_port(socket.SOCK_DGRAM)
    command = [sys.executable, "-m", "exoffc_app.main", "serve", "--port", "0", "--hardware", f"127.0.0.1:{udp}"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    absent = subprocess.run(command, check=False, cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert absent.returncode == 1
    assert f"udp://127.0.0.1:{udp}" in absent.stderr and "error" in absent.stderr, absent.stderr
    emulator = start_emulator(udp)
    serve = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        read_line(serve, re.compile(r"exoffc serve: starting the control loop"), timeout=60.0)
        ready = read_line(serve, re.compile(r"exoffc serve: control loop ready in ([0-9.]+) s"), timeout=120.0)
        assert float(ready.group(1)) > 0.0
        read_line(serve, re.compile(r"exoffc dashboard: http://127\.0\.0\.1:\d+/"), timeout=120.0)
    finally:
        serve.terminate()
        serve.wait(20.0)
        stop_process(emulator)
    assert serve.returncode == 0
