"""The clinician's screen and the patient's, in a real browser (Debian's Chromium, headless, through Playwright).

One session for the module: the loop in its own process (``ProcessClient``, as ``exoffc serve`` runs it), the
dashboard in this one with its patient's screen, a clinician's page at the issue's window (1500 × 950) and a
patient's page at 1920 × 1080. The tests run in order:
- the at-a-glance figures equal the loop's (paused, so nothing moves between the two readings), and the last
  cycle's RMS tile changes colour as the target is moved across it; a session goal shows its progress;
- the distance plot's y range holds its data and stays within 5× its peak while the tunnel is wider;
- the camera frames the leg left of the panel (the page's own camera, projected in the page);
- the patient's page shows the deviation and the steps, has no control, and shows a STOP pressed in the
  clinician's page at once;
- a note and a mark taken in the page are in the recording and in the report of the session ended there (recorded
  by default; the report downloads);
- a screenshot of every tab and of the patient's page (``EXOFFC_SCREENSHOTS``: where; default build/screenshots;
  ``scripts/screenshots`` writes docs/screenshots).
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

import ezc3d
import pytest
from playwright.sync_api import Page, expect, sync_playwright
from test_dashboard_browser import ARGS, CHROMIUM, click_tab, press, settle, type_into, wait_until

from exoffc_app.server import Dashboard
from exoffc_app.views.plots import D_SCALE_FLOOR_MM, D_TITLE
from exoffc_core.records.session_folders import read_index
from exoffc_core.runtime.process import LoopConfig, ProcessClient
from exoffc_core.runtime.recording_file import load_recording

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[2]
CLINICIAN_WINDOW = {"width": 1500, "height": 950}
PATIENT_WINDOW = {"width": 1920, "height": 1080}
TABS = ("Session", "Assistance", "Adaptation", "Patient", "Progression", "Plots", "Metrics", "Presets", "Hardware",
        "Studies")  # fmt: skip
STOP_SHOWN_WITHIN_S = 2.0
"""A STOP reaches the patient's page within a dashboard frame (0.1 s here) and a poll (0.1 s); this bound leaves
room for a page rendering in software on two loaded cores."""


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    client = ProcessClient(LoopConfig(history_seconds=20.0))
    sessions = tmp_path_factory.mktemp("sessions")
    dashboard = Dashboard(client, host="127.0.0.1", port=0, frame_hz=10.0, scene_hz=2.0, patient_port=0,
                          sessions_dir=sessions)  # fmt: skip
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            yield {"client": client, "dashboard": dashboard, "browser": browser, "pages": {}, "sessions": sessions}
        finally:
            browser.close()
            dashboard.close()
            client.close()


def clinician(rig) -> Page:
    if "clinician" not in rig["pages"]:
        page = rig["browser"].new_context(viewport=CLINICIAN_WINDOW).new_page()
        page.goto(rig["dashboard"].url)
        page.wait_for_function("() => !document.body.innerText.includes('Connecting...')", timeout=60_000)
        expect(page.get_by_role("button", name="STOP")).to_be_visible(timeout=60_000)
        settle(page)
        rig["pages"]["clinician"] = page
    return rig["pages"]["clinician"]


def status(rig):
    return rig["client"].query("status")


def glance_value(page: Page, key: str) -> str:
    """The big figure of the at-a-glance tile ``key`` (its text before the unit)."""
    return page.locator(f"[data-glance='{key}'] > div").nth(1).evaluate("e => e.firstChild.textContent.trim()")


def panel_text(page: Page, text: str):
    """A markdown paragraph of the panel holding ``text`` (not a notification that repeats it)."""
    return page.locator("p", has_text=text).first


def rms_figure(page: Page):
    """The last cycle's RMS |d| figure (its colour is the verdict's)."""
    return page.locator("[data-glance='rms'] > div").nth(1)


# -- the tests, in order ----------------------------------------------------------------------------------------


def test_the_glance_figures_equal_the_loops_and_the_rms_tile_follows_the_target(rig) -> None:
    page = clinician(rig)
    wait_until(lambda: status(rig).cycles_completed >= 3, "three completed gait cycles", 60.0)
    press(page, "Pause")
    wait_until(lambda: status(rig).paused, "paused", 30.0)
    cycles = rig["client"].query("cycles", 0)
    steps, cadence = 2 * len(cycles), 120.0 / cycles[-1].duration
    assert len(cycles) == status(rig).cycles_completed
    # The page's figures: each refreshed within a text frame (0.2 s) of the loop's; paused, they must be equal.
    wait_until(lambda: glance_value(page, "steps") == str(steps), f"{steps} steps in the page", 10.0)
    assert glance_value(page, "cadence") == f"{cadence:.0f}"
    t = rig["client"].latest().tick / 1000.0  # the loop's clock (ticks at 1 kHz); paused, it runs on
    seconds = float(page.locator("[data-glance='time']").get_attribute("data-seconds"))
    # Shown to 0.1 s (``views.glance``): rounded, it may read up to 0.05 s past the loop's clock read after it.
    assert t - 1.0 <= seconds <= t + 0.05, "the session time of a text frame (0.2 s) ago, or less"
    assert glance_value(page, "rms") == f"{1e3 * cycles[-1].rms_abs_d:.1f}"
    assert glance_value(page, "field") == "100" and glance_value(page, "compensation") == "100"
    # The target across the last cycle's RMS: red above, green below it again.
    rms_mm = 1e3 * cycles[-1].rms_abs_d
    click_tab(page, "Progression")
    for target, verdict, colour in ((rms_mm / 2.0, "off", "rgb(176, 0, 32)"), (rms_mm * 2.0, "on", "rgb(27, 127, 59)")):
        type_into(page, "Target: RMS |d| per cycle [mm]", f"{target:.2f}")
        expect(page.locator("[data-glance='verdict']")).to_have_attribute("data-verdict", verdict, timeout=10_000)
        expect(rms_figure(page)).to_have_css("color", colour, timeout=10_000)  # red off target, green on it
    type_into(page, "Target: RMS |d| per cycle [mm]", "4")
    wait_until(lambda: status(rig).progression_settings.rms_target == pytest.approx(0.004), "the target back", 30.0)
    # A goal of 1000 steps: its progress is the steps so far.
    click_tab(page, "Session")
    page.get_by_label("Session goal").click()
    page.get_by_role("option", name="steps").click()
    type_into(page, "Goal: steps [steps]", "1000")
    goal = page.locator("[data-glance='goal']")
    expect(goal).to_have_attribute("data-progress", f"{100.0 * steps / 1000:.1f}", timeout=10_000)
    assert "Goal 1000 steps" in goal.inner_text()
    press(page, "Start")
    wait_until(lambda: not status(rig).paused, "running again", 30.0)


DISTANCE_PLOT = """() => { const r = window.__viserTestpoints?.uplots ?? {};
  for (const k in r) { const c = r[k].chart; const title = c.root.querySelector('.u-title')?.textContent ?? '';
    if (title.startsWith('Distance d')) return { title, min: c.scales.y.min, max: c.scales.y.max,
      d: Array.from(c.data[1]), w: Array.from(c.data[2]), m: Array.from(c.data[4] ?? []) }; }
  return null; }"""
"""The distance plot as the page's chart holds it: its title, y range, d and +D_t series [mm], and the notes' and
marks' points (null where none)."""


def check_distance_scale(plot: dict) -> None:
    peak = max(abs(v) for v in plot["d"])
    tunnel = max(plot["w"])
    assert plot["min"] <= min(plot["d"]) and max(plot["d"]) <= plot["max"], "the y range holds the data"
    half = plot["max"]
    assert plot["min"] == pytest.approx(-half)
    if tunnel > half:  # the tunnel's lines are beyond the range: the scale is the data's, the title says so
        assert half <= max(5.0 * peak, D_SCALE_FLOOR_MM) * 1.001, "a wider tunnel does not flatten the data"
        assert f"tunnel ±{tunnel:.0f} mm is off this scale" in plot["title"]
    else:
        assert plot["title"] == D_TITLE and half <= max(5.0 * peak, D_SCALE_FLOOR_MM) * 1.001


def test_the_distance_plot_is_scaled_to_its_data_with_the_tunnel_when_in_range(rig) -> None:
    page = clinician(rig)
    click_tab(page, "Plots")
    time.sleep(11.0)  # a whole 10 s window of walking since the start above
    plot = wait_until(lambda: page.evaluate(DISTANCE_PLOT), "the distance plot", 30.0)
    check_distance_scale(plot)
    assert max(abs(v) for v in plot["d"]) > 0.5, "the leg walks: a deviation of a few millimetres"
    assert "off this scale" in plot["title"], "the default ±50 mm tunnel is far beyond a few millimetres"
    click_tab(page, "Assistance")
    type_into(page, "Tunnel half-width D_t [cm]", "1")
    wait_until(lambda: rig["client"].latest().tunnel_half_width == pytest.approx(0.01), "D_t 1 cm in force", 15.0)
    click_tab(page, "Plots")
    time.sleep(11.0)
    narrow = page.evaluate(DISTANCE_PLOT)
    check_distance_scale(narrow)
    click_tab(page, "Assistance")
    type_into(page, "Tunnel half-width D_t [cm]", "5")
    wait_until(lambda: status(rig).gains.tunnel_half_width == pytest.approx(0.05), "D_t back at 5 cm", 30.0)


CAMERA_PIXELS = """(names) => { const m = window.__viserMutable; const cam = m.camera; const out = {};
  cam.updateMatrixWorld(); const v = cam.matrixWorldInverse.elements, p = cam.projectionMatrix.elements;
  const canvas = document.querySelector('canvas').getBoundingClientRect();
  for (const n of names) { const o = m.nodeRefFromName[n]; if (!o) continue; o.updateMatrixWorld();
    const w = o.matrixWorld.elements; const x = w[12], y = w[13], z = w[14];
    const e = [0, 1, 2, 3].map(i => v[i] * x + v[4 + i] * y + v[8 + i] * z + v[12 + i]);
    const c = [0, 1, 3].map(i => p[i] * e[0] + p[4 + i] * e[1] + p[8 + i] * e[2] + p[12 + i] * e[3]);
    out[n] = [canvas.left + (c[0] / c[2] + 1) / 2 * canvas.width, canvas.top + (1 - c[1] / c[2]) / 2 * canvas.height]; }
  return out; }"""
"""Where the page's camera draws each named node's origin [CSS px]."""


def test_the_camera_frames_the_leg_left_of_the_panel(rig) -> None:
    page = clinician(rig)
    nodes = page.evaluate("() => Object.keys(window.__viserMutable.nodeRefFromName)")
    for name in ("/leg/thigh/cuff", "/leg/shank/cuff", "/leg/thigh/link", "/leg/shank/link", "/exo/hip", "/exo/knee",
                 "/exo/hip_torque", "/exo/knee_torque", "/pelvis", "/ground"):  # fmt: skip
        assert name in nodes, f"the exoskeleton's {name} is in the page's scene"
    expect(page.get_by_text("Actuators").first).to_be_visible()  # the legend of their size and colour
    panel_left = page.get_by_role("button", name="STOP").bounding_box()["x"]
    names = ["/leg/foot", "/leg/knee", "/exo/hip", "/pelvis"]
    seen = []
    for _ in range(8):  # the foot round its path
        seen.append(page.evaluate(CAMERA_PIXELS, names))
        time.sleep(0.4)
    for pixels in seen:
        assert set(pixels) == set(names)
        for name, (x, y) in pixels.items():
            assert 0.0 <= x < panel_left - 10.0, f"{name} drawn at x = {x:.0f} px, under the panel (from {panel_left})"
            assert 0.0 <= y <= CLINICIAN_WINDOW["height"], f"{name} drawn at y = {y:.0f} px, outside the window"


def test_the_patient_view_shows_deviation_and_steps_has_no_control_and_shows_a_stop_at_once(rig) -> None:
    page = clinician(rig)
    patient = rig["browser"].new_context(viewport=PATIENT_WINDOW).new_page()
    rig["pages"]["patient"] = patient
    patient.goto(rig["dashboard"].patient_url)
    expect(patient.locator("#state")).to_have_attribute("data-state", "RUNNING", timeout=15_000)
    assert patient.evaluate("() => document.querySelectorAll('input, button, select, textarea, form, a').length") == 0
    expect(patient.locator("#deviation")).to_have_text(re.compile(r"^[+−]\d+\.\d mm \(target ±4\.0 mm\)$"))
    assert patient.locator("#marker").evaluate("e => getComputedStyle(e).visibility") == "visible"
    wait_until(lambda: patient.locator("#steps").inner_text() == glance_value(page, "steps"), "the same steps", 5.0)
    assert int(patient.locator("#steps").inner_text()) >= 6
    assert patient.locator("#goal").inner_text().endswith("%"), "the goal set above, as a percentage"
    font_px = patient.locator("#steps").evaluate("e => parseFloat(getComputedStyle(e).fontSize)")
    assert font_px >= 100.0, "readable from two metres at 1920 × 1080"
    press(page, "STOP")
    pressed = time.monotonic()
    wait_until(lambda: patient.locator("#state").get_attribute("data-state").startswith("STOPPED"), "STOP shown",
               STOP_SHOWN_WITHIN_S, every=0.02)  # fmt: skip
    shown_after = time.monotonic() - pressed
    assert shown_after <= STOP_SHOWN_WITHIN_S
    print(f"STOP shown on the patient's page {1e3 * shown_after:.0f} ms after it was pressed")
    expect(patient.locator("#state")).to_have_text("STOPPED")
    press(page, "Reset fault")
    wait_until(lambda: not status(rig).stop_latched, "STOP cleared", 30.0)
    click_tab(page, "Session")
    press(page, "Pause")
    wait_until(lambda: status(rig).paused, "paused", 30.0)
    press(page, "Reset pose")
    wait_until(lambda: status(rig).safety.arm_block == "", "the leg back inside its range", 5.0)
    press(page, "Arm")
    wait_until(lambda: status(rig).armed, "armed", 30.0)
    press(page, "Start")
    expect(patient.locator("#state")).to_have_attribute("data-state", "RUNNING", timeout=15_000)


def test_a_note_and_a_mark_taken_in_the_page_are_in_the_recording_and_the_report_of_the_session_ended_there(rig):
    """Recorded by default since the dashboard started; the note and the mark reach the loop's event log with the
    page's sender; "End session" finishes the files, writes the report and the browser downloads it, showing the
    note and the mark; the session is in the preset's index with its figures."""
    page = clinician(rig)
    click_tab(page, "Session")
    expect(panel_text(page, "● Recording to")).to_be_visible(timeout=20_000)
    folder = rig["dashboard"].record.folder
    type_into(page, "Note", "left strap loosened")
    press(page, "Add note")
    press(page, "fatigue")
    wait_until(lambda: len([e for e in rig["client"].query("events", 0).events if e["kind"] == "Note"]) == 2,
               "the note and the mark in the loop's event log", 30.0)  # fmt: skip
    click_tab(page, "Plots")  # both on the distance plot's time axis, at the top of its range
    page.get_by_label("Plot window [s]").click()
    page.get_by_role("option", name="60", exact=True).click()

    def marks(plot: dict | None) -> list[float]:
        return [v for v in (plot or {}).get("m", []) if v is not None and v == v]

    wait_until(lambda: len(marks(page.evaluate(DISTANCE_PLOT))) == 2, "the note and the mark on the distance plot",
               30.0)  # fmt: skip
    plot = page.evaluate(DISTANCE_PLOT)
    # near the top of the range (0.85 of the half-range the same refresh set; the scale may be a refresh newer)
    assert all(0.5 * plot["max"] < v <= plot["max"] for v in marks(plot)), (marks(plot), plot["max"])
    click_tab(page, "Session")
    with page.expect_download(timeout=120_000) as download:
        press(page, "End session")
    report = Path(download.value.path()).read_text()
    assert download.value.suggested_filename == f"exoffc-default-{folder.name}-report.html"
    for text in ("Session report", "left strap loosened", "[fatigue]", "Notes and marks", "Per-cycle trends"):
        assert text in report, text
    assert report == (folder / "session-report.html").read_text()
    expect(panel_text(page, "No session under way: press New session.")).to_be_visible(timeout=20_000)
    got = load_recording(folder)
    assert got.finished and got.meta["dropped_rows"] == 0 and len(got.rows) > 10_000
    notes = [e["detail"]["command"] for e in got.events if e["kind"] == "Note"]
    assert [(n["text"], n["label"]) for n in notes] == [("left strap loosened", ""), ("", "fatigue"),
                                                         ("session ended", "session end")]  # fmt: skip
    assert {n["sender"] for n in notes} == {f"client-{rig['dashboard'].session.holder}"}
    (entry,) = read_index(rig["sessions"], "default")
    assert entry["recorded"] and entry["folder"] == folder.name and entry["figures"]["cycles"] >= 3
    with page.expect_download(timeout=120_000) as download:  # the gait lab's export of it
        press(page, "C3D")
    assert download.value.suggested_filename == f"exoffc-default-{folder.name}.c3d"
    c3d_copy = rig["sessions"] / "downloaded.c3d"
    download.value.save_as(c3d_copy)
    c3d = ezc3d.c3d(str(c3d_copy))
    assert c3d["data"]["points"].shape[2] == len(got.rows) // 10
    assert c3d["parameters"]["POINT"]["LABELS"]["value"][0] == "RHIP"
    click_tab(page, "Presets")  # the patient's progress: this session filed
    expect(panel_text(page, "Sessions of default (1 filed")).to_be_visible(timeout=20_000)
    click_tab(page, "Session")
    press(page, "New session")  # recorded again, for the screenshots
    expect(panel_text(page, "● Recording to")).to_be_visible(timeout=20_000)
    assert rig["dashboard"].record.folder != folder


def test_screenshots_of_every_tab_and_of_the_patients_screen(rig) -> None:
    out = Path(os.environ.get("EXOFFC_SCREENSHOTS") or ROOT / "build" / "screenshots")
    out.mkdir(parents=True, exist_ok=True)
    page = clinician(rig)
    notice = page.get_by_role("alert").filter(has_text="Software WebGL").get_by_role("button")
    if notice.count():  # headless Chromium renders in software: the page's notice would cover the scene
        notice.first.dispatch_event("click")
    time.sleep(3.0)
    for tab in TABS:
        click_tab(page, tab)
        if tab != "Session":  # the first tab with the figures at a glance; the others scrolled to their content
            page.get_by_role("tab", name=tab).evaluate("e => e.scrollIntoView({block: 'start'})")
        time.sleep(1.5)  # its plots drawn
        path = out / f"tab-{tab.lower()}.png"
        page.screenshot(path=str(path))
        assert path.stat().st_size > 20_000
    path = out / "patient-screen.png"
    rig["pages"]["patient"].screenshot(path=str(path))
    assert path.stat().st_size > 20_000
