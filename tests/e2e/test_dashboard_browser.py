"""The dashboard in a real browser: Debian's Chromium, headless, driven by Playwright.

One session for the module: the control loop in its own process (``ProcessClient``, as
``exoffc serve`` runs it), the viser dashboard in this process on a free loopback port, and two
browser pages: the first to connect holds control, the second watches. The tests run in order
and each says what it checks. A screenshot of the first page is saved under ``build/screenshots``.
"""

from __future__ import annotations

import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import Page, expect, sync_playwright

from exoffc_app.server import Dashboard
from exoffc_core.presets.store import PresetStore
from exoffc_core.runtime.process import LoopConfig, ProcessClient
from exoffc_core.runtime.telemetry import FLAG_STOP, column

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--webgl-antialiasing-mode=none"]  # fmt: skip
"""Chromium's switches for these tests: headless, software rendering, nothing fetched from outside, and
WebGL without multisampling (a third of each frame's cost in software: 232 → 158 ms, measured)."""
SCREENSHOTS = Path(__file__).resolve().parents[2] / "build" / "screenshots"
SHIPPED = Path(__file__).resolve().parents[2] / "presets"
FRAME_HZ, SCENE_HZ = 10.0, 2.0
"""The dashboard's rates in these tests: the pages' text and plots at their usual rates (``REFRESH_HZ``),
the 3D scene at 2 Hz. Each page renders in software (SwiftShader) on the same two cores as the loop, and
viser renders continuously for 0.25 s after each change of the scene: at 10 Hz that is without pause,
and every action of a test then waited 0.1-0.3 s for the page; at 2 Hz, under 10 ms (median)."""
LABELS = (
    "Speed factor [× real time]", "Mode", "Field assistance level [%]", "Model compensation level [%]",
    "Timing", "Cadence [steps/min]", "Tunnel half-width D_t [cm]", "Tangential push K_ft [N]",
    "Tangential damping K_dt [N·s/m]",
    "Normal damping K_dn [N·s/m]", "Normal scale D_n [mm]", "Normal exponent n [odd]",
    "Adaptation gain scale [×]", "Freeze adaptation", "Patient effort [%]", "Knee flexion strength [%]",
    "Push size [N]",
)  # fmt: skip

pytestmark = pytest.mark.browser
TAB_OF = {
    "Speed factor [× real time]": "Session", "Mode": "Session", "Adaptation gain scale [×]": "Adaptation",
    "Freeze adaptation": "Adaptation", "Patient effort [%]": "Patient", "Knee flexion strength [%]": "Patient",
    "Push size [N]": "Patient",
}  # fmt: skip


def wait_until(predicate, what: str, timeout: float = 20.0, every: float = 0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    store_dir = tmp_path_factory.mktemp("presets")
    for f in SHIPPED.glob("*.json"):
        shutil.copy(f, store_dir / f.name)
    client = ProcessClient(LoopConfig(history_seconds=20.0))
    dashboard = Dashboard(client, host="127.0.0.1", port=0, store=PresetStore(store_dir),
                          frame_hz=FRAME_HZ, scene_hz=SCENE_HZ)  # fmt: skip
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            yield {"client": client, "dashboard": dashboard, "browser": browser, "pages": {}}
        finally:
            browser.close()
            dashboard.close()
            client.close()


def settle(page: Page, quiet: float = 5.0, timeout: float = 120.0) -> None:
    """Wait until the page has built its scene: SwiftShader compiles each of three.js's shader programs
    on the page's own thread, so a page stalls for seconds (about 6 s here) when a batch of scene
    objects arrives, a few seconds after the panel is up. Settled: the program count has not changed
    for ``quiet`` seconds and the page answers within 3 s (two cores: the loop, the browser and the test share them)."""
    probe = "() => window.__viserTestpoints?.rendererInfo?.programs?.length ?? -1"
    deadline = time.monotonic() + timeout
    last, since = None, time.monotonic()
    while time.monotonic() < deadline:
        t0 = time.monotonic()
        programs = page.evaluate(probe)
        answered = time.monotonic() - t0
        if programs != last:
            last, since = programs, time.monotonic()
        elif programs > 0 and answered < 3.0 and time.monotonic() - since >= quiet:
            return
        time.sleep(0.25)
    raise AssertionError(f"the page did not settle within {timeout} s (shader programs: {last})")


def open_page(session, name: str) -> Page:
    page = session["browser"].new_context(viewport={"width": 1280, "height": 800}).new_page()
    page.goto(f"http://127.0.0.1:{session['dashboard'].port}/")
    page.wait_for_function("() => !document.body.innerText.includes('Connecting...')", timeout=60_000)
    expect(page.get_by_role("button", name="STOP")).to_be_visible(timeout=60_000)
    settle(page)
    session["pages"][name] = page
    return page


def click_tab(page: Page, name: str) -> None:
    # viser's dock tabs are draggable; a synthetic pointer sequence selects one without a drag.
    tab = page.get_by_role("tab", name=name)
    for event in ("pointerdown", "mousedown", "pointerup", "mouseup", "click"):
        tab.dispatch_event(event)
    expect(tab).to_have_attribute("aria-selected", "true", timeout=10_000)


def press(page: Page, name: str) -> None:
    """Press a button by the events a click fires, sent in the page. A second page on these two cores
    can take over 30 s to acknowledge a click's input events (Playwright's ``click`` waits for that),
    while the page itself handles them at once."""
    button = page.get_by_role("button", name=name, exact=True)
    expect(button).to_be_enabled(timeout=30_000)
    for event in ("pointerdown", "mousedown", "pointerup", "mouseup", "click"):
        # Each event finds the button again; a page just opened beside another took over 30 s (CI).
        button.dispatch_event(event, timeout=90_000)


def gui_label(page: Page, label: str):
    return page.locator("label", has_text=re.compile(rf"^\s*{re.escape(label)}\s*$")).first


def gui_input(page: Page, label: str):
    """The <input> in the same GUI row as ``label``."""
    return (
        gui_label(page, label)
        .locator("xpath=ancestor::div[contains(@class, 'Flex-root')][1]")
        .locator("input:not([type='hidden'])")
        .first
    )


def type_into(page: Page, label: str, text: str) -> None:
    box = gui_input(page, label)
    box.click()
    box.press("Control+a")
    box.fill(text)
    box.press("Enter")


def status(session) -> dict:
    return session["client"].query("status")  # type: ignore[return-value]


def session_time(page: Page) -> float:
    """The session time the figures at a glance show [s] (the loop's clock: pauses included)."""
    seconds = page.locator("[data-glance='time']").get_attribute("data-seconds", timeout=10_000)
    assert seconds, "the figures at a glance show the session time"
    return float(seconds)


# -- the tests, in order ----------------------------------------------------------------------


def test_page_loads_scene_renders_and_controls_exist(session) -> None:
    page = open_page(session, "holder")
    draw_calls = wait_until(
        lambda: page.evaluate("() => window.__viserTestpoints?.rendererInfo?.render?.calls ?? 0"), "WebGL draw calls"
    )
    assert draw_calls > 0
    nodes = page.evaluate("() => Object.keys(window.__viserMutable.nodeRefFromName)")
    for name in ("/leg/thigh", "/leg/shank", "/leg/foot", "/path", "/tunnel/band", "/tunnel/inner", "/tunnel/outer",
                 "/closest_point", "/forces/F_t", "/forces/F_n", "/forces/F", "/trace"):  # fmt: skip
        assert name in nodes, f"scene node {name} exists in the page"
    assert page.get_by_text("You hold control").is_visible()
    for tab in ("Session", "Assistance", "Adaptation", "Patient"):
        click_tab(page, tab)
        for label in (x for x in LABELS if TAB_OF.get(x, "Assistance") == tab):
            expect(gui_label(page, label)).to_be_visible(timeout=10_000)
    click_tab(page, "Assistance")
    expect(page.get_by_text("Constant speed c = K_ft / K_dt")).to_be_visible()
    click_tab(page, "Plots")
    wait_until(
        lambda: page.evaluate("() => Object.keys(window.__viserTestpoints?.uplots ?? {}).length") >= 5, "5 plots"
    )
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    click_tab(page, "Assistance")
    page.screenshot(path=str(SCREENSHOTS / "dashboard.png"))


def test_tunnel_half_width_typed_in_the_browser_reaches_the_loop_and_the_scene(session) -> None:
    page = session["pages"]["holder"]
    click_tab(page, "Assistance")
    type_into(page, "Tunnel half-width D_t [cm]", "2.5")
    wait_until(lambda: status(session).gains.tunnel_half_width == pytest.approx(0.025), "D_t in the loop")
    # The field reaches the new width over its 1 s ramp; the drawn tunnel follows what the field uses.
    wait_until(lambda: session["client"].latest().tunnel_half_width == pytest.approx(0.025), "D_t in force", 10.0)
    path = session["dashboard"].path

    def band_at_new_width():
        v = page.evaluate(
            """() => { let out = null; window.__viserMutable.nodeRefFromName['/tunnel/band'].traverse(c => {
                 if (!out && c.geometry?.attributes?.position) out = Array.from(c.geometry.attributes.position.array);
               });
               return out; }"""
        )
        planar = np.asarray(v, dtype=float).reshape(-1, 3)[:, [0, 2]]  # the sagittal plane is world x–z
        inner, outer = planar[0::2], planar[1::2]
        offset_in = np.linalg.norm(inner - drawing.points, axis=1)
        offset_out = np.linalg.norm(outer - drawing.points, axis=1)
        full_in, full_out = drawing.reach[:, 0] >= 0.025, drawing.reach[:, 1] >= 0.025
        done = np.all(np.abs(offset_in[full_in] - 0.025) <= 0.001) and np.all(
            np.abs(offset_out[full_out] - 0.025) <= 0.001
        )
        return done and (inner, outer, full_in, full_out)

    drawing = session["dashboard"].scene.drawing
    inner, outer, full_in, full_out = wait_until(band_at_new_width, "the drawn tunnel at ±2.5 cm", 10.0)
    # The walls as the path's own projection sees them: d = +D_t inside the loop, −D_t outside, to 1 mm,
    # except where the region |d| ≤ D_t ends sooner (inside the 2 cm turns): there no wall point is beyond D_t.
    d_in = np.array([path.project(p).d for p in inner])
    d_out = np.array([path.project(p).d for p in outer])
    np.testing.assert_allclose(d_in[full_in], 0.025, atol=0.001)
    np.testing.assert_allclose(d_out[full_out], -0.025, atol=0.001)
    assert np.all(np.abs(np.concatenate([d_in, d_out])) <= 0.026)
    # By arc length (the drawn points crowd into the turns), most of the inner wall is at the full width
    # (95 % on the default path) and all of the outer.
    run = np.linalg.norm(np.roll(drawing.points, -1, axis=0) - drawing.points, axis=1)
    assert run[full_in].sum() > 0.9 * run.sum() and full_out.all()


def test_pause_holds_the_leg_and_start_resumes_while_the_session_time_runs_on(session) -> None:
    """Paused, the simulated leg stands still (its own time holds) and no step is counted; the session time at a
    glance is the session's clock and runs on (a pause is part of the session); Start walks again."""
    page = session["pages"]["holder"]
    client = session["client"]
    click_tab(page, "Session")
    page.get_by_role("button", name="Pause").click()
    wait_until(lambda: status(session).paused, "paused in the loop")
    expect(page.get_by_text("PAUSED", exact=False).first).to_be_visible(timeout=10_000)
    t1, plant_t1, cycles = session_time(page), client.latest().t, status(session).cycles_completed
    time.sleep(1.5)
    assert client.latest().t == plant_t1 and status(session).cycles_completed == cycles, "paused: the leg holds"
    wait_until(lambda: session_time(page) > t1 + 0.5, "the session time running on while paused", 10.0)
    page.get_by_role("button", name="Start").click()
    wait_until(lambda: client.latest().t > plant_t1 + 0.5, "the leg walking again", 10.0)


def test_an_invalid_value_is_refused_and_the_previous_value_restored(session) -> None:
    page = session["pages"]["holder"]
    click_tab(page, "Assistance")
    before = status(session).gains.tangential_damping
    type_into(page, "Tangential damping K_dt [N·s/m]", "0")
    expect(page.get_by_text("Refused").first).to_be_visible(timeout=10_000)
    expect(gui_input(page, "Tangential damping K_dt [N·s/m]")).to_have_value(
        re.compile(rf"^{before:g}(\.0*)?$"), timeout=10_000
    )
    assert status(session).gains.tangential_damping == before


def test_natural_timing_chosen_in_the_browser_reaches_the_loop_and_the_readout(session) -> None:
    page = session["pages"]["holder"]
    click_tab(page, "Assistance")
    combo = page.get_by_label("Timing")
    combo.click(no_wait_after=True)
    page.get_by_role("option", name="natural (cadence)").click(no_wait_after=True)
    wait_until(lambda: status(session).gains.cadence == pytest.approx(42.0 / 120.0), "natural timing in the loop")
    expect(page.get_by_text("Natural timing: 42 steps/min", exact=False)).to_be_visible(timeout=10_000)
    expect(page.get_by_text("gait cycle 2.86 s", exact=False)).to_be_visible(timeout=10_000)
    # What the cadence asks of the rounded reference, walked exactly by the Table 1 leg (model.reference_demand):
    # 27 N·m at the hip, within the 100 N·m limits up to 70 steps/min.
    expect(page.get_by_text("The path itself asks 27 N·m at the hip", exact=False)).to_be_visible(timeout=10_000)
    expect(page.get_by_text("are reached at 70 steps/min", exact=False)).to_be_visible(timeout=10_000)
    time.sleep(1.2)  # the two fields' blend (1 s) ends before the next change
    combo.click(no_wait_after=True)
    page.get_by_role("option", name="constant speed (K_ft / K_dt)").click(no_wait_after=True)
    wait_until(lambda: status(session).gains.cadence is None, "constant speed again in the loop")
    expect(page.get_by_text("Constant speed c = K_ft / K_dt")).to_be_visible(timeout=10_000)
    time.sleep(1.2)


FIELD_LEVEL_SERIES = """() => { const r = window.__viserTestpoints?.uplots ?? {};
  for (const k in r) { const c = r[k].chart;
    if (c.series.some(s => s.label === "field level [%]")) return Array.from(c.data[1]); }
  return null; }"""
"""The assistance trajectory's field-level series as the page's chart holds it (None before it is drawn)."""


def test_progressive_assistance_turned_on_in_the_browser_runs_and_shows_its_trajectory(session) -> None:
    """A target typed in the Progression tab reaches the loop's settings; ticking the box starts progressive
    assistance with them, the tab says so, and the assistance trajectory holds the session's cycles."""
    page = session["pages"]["holder"]
    click_tab(page, "Progression")
    wait_until(lambda: "Progressive assistance: off." in page.locator("body").inner_text(), "the tab says off")
    type_into(page, "Target: RMS |d| per cycle [mm]", "3")
    wait_until(lambda: status(session).progression_settings.rms_target == pytest.approx(0.003), "the target")
    gui_input(page, "Progressive assistance").click()
    wait_until(lambda: status(session).progression is not None, "progressive assistance on in the loop")
    assert status(session).progression.settings.rms_target == pytest.approx(0.003)
    wait_until(lambda: "Progressive assistance on: field level 100 %" in page.locator("body").inner_text(),
               "the tab says on, at the level in force", 15.0)  # fmt: skip
    levels = wait_until(lambda: (v := page.evaluate(FIELD_LEVEL_SERIES)) and v[-1] > 0 and v, "the trajectory", 15.0)
    assert 99.0 < levels[-1] <= 100.0 + 1e-3, levels[-5:]
    gui_input(page, "Progressive assistance").click()
    wait_until(lambda: status(session).progression is None, "progressive assistance off again")
    type_into(page, "Target: RMS |d| per cycle [mm]", "4")
    wait_until(lambda: status(session).progression_settings.rms_target == pytest.approx(0.004), "the target back")
    # Catch cycles, one in 4: on from the same tab, the tab says so, the field's level ramps down toward 30 % within
    # a cycle or two; off again in mid-ramp, and the level is back at 100 %.
    type_into(page, "Catch one cycle in K [cycles]", "4")
    wait_until(lambda: status(session).catch_settings.every == 4, "K = 4 in the loop")
    gui_input(page, "Catch cycles").click()
    wait_until(lambda: status(session).catch is not None, "catch cycles on in the loop")
    wait_until(lambda: "Catch cycles on: one cycle in 4 at 30 % field" in page.locator("body").inner_text(),
               "the tab says catch cycles are on", 15.0)  # fmt: skip
    wait_until(lambda: session["client"].latest().assistance < 0.9, "the level ramping down to the catch's", 30.0)
    assert status(session).assistance == 1.0, "the session's level is the one the catch returns to"
    gui_input(page, "Catch cycles").click()
    wait_until(lambda: status(session).catch is None, "catch cycles off again")
    wait_until(lambda: session["client"].latest().assistance == 1.0, "the field level back at 100 %", 10.0)
    type_into(page, "Catch one cycle in K [cycles]", "10")
    wait_until(lambda: status(session).catch_settings.every == 10, "K back at 10")


def test_a_second_browser_sees_the_same_state_and_cannot_change_gains(session) -> None:
    holder = session["pages"]["holder"]
    viewer = open_page(session, "viewer")
    expect(viewer.get_by_text("Read-only").first).to_be_visible(timeout=10_000)
    click_tab(viewer, "Assistance")
    box = gui_input(viewer, "Tunnel half-width D_t [cm]")
    expect(box).to_have_value(re.compile(r"^2\.5"), timeout=10_000)
    expect(box).to_be_disabled()
    # An attempt anyway (the input re-enabled by hand in the page): the edit reaches the server, which
    # refuses it and says so in this page; the page shows the loop's value again; nothing changes anywhere.
    box.evaluate("e => { e.disabled = false; e.removeAttribute('disabled'); }")
    box.fill("4")
    box.press("Enter")
    expect(viewer.get_by_text("read-only: take control to change settings").first).to_be_visible(timeout=10_000)
    expect(box).to_have_value(re.compile(r"^2\.5"), timeout=10_000)
    deadline = time.monotonic() + 2.0  # well past the loop's answer to any command (milliseconds)
    while time.monotonic() < deadline:
        assert status(session).gains.tunnel_half_width == pytest.approx(0.025), "the loop's value is unchanged"
        time.sleep(0.1)
    click_tab(holder, "Assistance")
    expect(gui_input(holder, "Tunnel half-width D_t [cm]")).to_have_value(re.compile(r"^2\.5"))


def test_stop_from_the_viewer_zeroes_torque_and_latches_until_reset_and_arm(session) -> None:
    holder, viewer = session["pages"]["holder"], session["pages"]["viewer"]
    client = session["client"]
    viewer.get_by_role("button", name="STOP").click()
    t = wait_until(lambda: (x := client.latest()).flag(FLAG_STOP) and x, "STOP in the loop", 5.0)
    assert np.all(t.tau == 0.0) and np.all(t.tau_cmd == 0.0)
    for page in (holder, viewer):
        expect(page.get_by_text("STOPPED (latched)").first).to_be_visible(timeout=10_000)
    time.sleep(1.0)
    assert np.all(column(client.history(0.8), "tau") == 0.0), "still zero over the last 0.8 s: latched"
    assert status(session).fault.startswith("STOP pressed by client-")
    # Only the holder can reset and arm; then torque comes back.
    click_tab(holder, "Session")
    holder.get_by_role("button", name="Reset fault").click()
    wait_until(lambda: not status(session).stop_latched, "STOP cleared")
    assert np.all(client.latest().tau == 0.0), "cleared but not armed: still no torque"
    # The unpowered simulated leg has swung since STOP (it may hang past the knee's range, where
    # Arm is refused): hold it (Pause), put it back at the start pose, arm, then start again.
    holder.get_by_role("button", name="Pause").click()
    wait_until(lambda: status(session).paused, "paused")
    holder.get_by_role("button", name="Reset pose").click()
    wait_until(lambda: status(session).safety.arm_block == "", "the leg back inside its range", 5.0)
    holder.get_by_role("button", name="Arm").click()
    wait_until(lambda: status(session).armed, "armed")
    holder.get_by_role("button", name="Start", exact=True).click()
    st = status(session)
    wait_until(
        lambda: np.any(client.latest().tau != 0.0),
        f"torque after Arm (status then: paused {st.paused}, "
        f"armed {st.armed}, fault {st.fault}, safety {st.safety.latched})",
        10.0,
    )


def test_the_viewer_takes_control_explicitly(session) -> None:
    holder, viewer = session["pages"]["holder"], session["pages"]["viewer"]
    viewer.get_by_role("button", name="Take control").click()
    expect(viewer.get_by_text("You hold control").first).to_be_visible(timeout=10_000)
    expect(holder.get_by_text("Read-only").first).to_be_visible(timeout=10_000)
    click_tab(viewer, "Assistance")
    type_into(viewer, "Tunnel half-width D_t [cm]", "3")
    wait_until(lambda: status(session).gains.tunnel_half_width == pytest.approx(0.03), "D_t from the new holder")
    transfers = session["dashboard"].session.transfers
    assert [t.how for t in transfers][-1] == "taken"


def test_a_preset_saved_in_the_browser_loads_back_after_a_reload(session) -> None:
    """Save as, change a gain, reload the page, load the preset: the saved values are back, in the loop and the page."""
    page = session["pages"]["viewer"]  # holds control since the previous test
    session["pages"].pop("holder").context.close()  # one page renders from here on (two cores)
    store: PresetStore = session["dashboard"].store
    click_tab(page, "Presets")
    side = page.get_by_label("Leg the device drives")
    side.click(no_wait_after=True)
    page.get_by_role("option", name="left").click(no_wait_after=True)
    wait_until(lambda: session["dashboard"].presets.leg_side == "left", "the left leg in the live preset")
    expect(page.get_by_text("leg_side: saved right, live left")).to_be_visible(timeout=10_000)
    type_into(page, "New preset name", "browser-test")
    page.get_by_role("button", name="Save as").click()
    saved = wait_until(lambda: "browser-test" in store.names() and store.load("browser-test"), "the saved file")
    assert saved.gains.tunnel_half_width == pytest.approx(0.03)
    assert saved.leg_side == "left", "the side chosen in the browser is saved with the preset"
    assert saved.learned is not None and len(saved.learned.a_hat) == 8, "the learned â is stored with it"
    click_tab(page, "Assistance")
    type_into(page, "Tunnel half-width D_t [cm]", "4")
    wait_until(lambda: status(session).gains.tunnel_half_width == pytest.approx(0.04), "D_t 4 cm")
    click_tab(page, "Presets")
    expect(page.get_by_text("Live settings differ").first).to_be_visible(timeout=10_000)
    page.reload()
    page.wait_for_function("() => !document.body.innerText.includes('Connecting...')", timeout=60_000)
    settle(page)
    expect(page.get_by_text("You hold control").first).to_be_visible(timeout=30_000)
    click_tab(page, "Presets")
    combo = page.get_by_label("Patient preset")
    if combo.input_value() != "browser-test":
        combo.click(no_wait_after=True)
        page.get_by_role("option", name="browser-test").click(no_wait_after=True)
    expect(combo).to_have_value("browser-test", timeout=10_000)
    page.get_by_role("button", name="Load preset").click(no_wait_after=True)
    wait_until(lambda: status(session).gains.tunnel_half_width == pytest.approx(0.03), "the preset's D_t in the loop")
    expect(page.get_by_label("Leg the device drives")).to_have_value("left", timeout=10_000)
    click_tab(page, "Assistance")
    expect(gui_input(page, "Tunnel half-width D_t [cm]")).to_have_value(re.compile(r"^3(\.0*)?$"), timeout=10_000)
    assert [e["who"] for e in store.history("browser-test")][0].startswith("client-")


def cadence_slider_top(page: Page) -> str | None:
    """The Cadence slider's top as the page's slider says it (aria-valuemax)."""
    sid = gui_label(page, "Cadence [steps/min]").get_attribute("for")
    return page.locator(f'[id="{sid}"] [role="slider"]').get_attribute("aria-valuemax")


def test_the_natural_preset_loaded_in_the_browser_tops_the_cadence_at_its_path_s_highest(session) -> None:
    """Paused, the shipped natural preset loads (its whole-step path: the session is rebuilt): the timing readout
    says the path was made for up to 51.3 steps/min and the Cadence slider stops at 51, where on the rounded
    reference it went to 180 (``GaitPath.highest_cadence``; a faster cadence would be refused by the loop)."""
    page = session["pages"]["viewer"]  # holds control (the preset test before)
    dashboard = session["dashboard"]
    click_tab(page, "Assistance")
    assert cadence_slider_top(page) == "180"
    click_tab(page, "Session")
    page.get_by_role("button", name="Pause").click()
    wait_until(lambda: dashboard.session.status.paused, "paused in the loop")
    click_tab(page, "Presets")
    combo = page.get_by_label("Patient preset")
    combo.click(no_wait_after=True)
    page.get_by_role("option", name="natural", exact=True).click(no_wait_after=True)
    expect(combo).to_have_value("natural", timeout=10_000)
    page.get_by_role("button", name="Load preset").click(no_wait_after=True)
    wait_until(
        lambda: "(whole step)" in dashboard.session.status.path.source, "the whole step in the rebuilt loop", 60.0
    )
    click_tab(page, "Assistance")
    expect(page.get_by_text("this path was made for up to 51.3 steps/min", exact=False)).to_be_visible(timeout=30_000)
    wait_until(lambda: cadence_slider_top(page) == "51", "the Cadence slider topped at 51 steps/min", 30.0)
