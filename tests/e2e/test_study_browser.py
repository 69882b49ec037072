"""Replaying a study's patient from the dashboard's Studies tab, in a real browser (Debian's Chromium, headless).

A small study (4 patients × 2 gain sets × 2 s) is written by the sweep into a studies directory;
the dashboard runs in this process on a free loopback port with its loop in a process of its
own (``ProcessClient``, as ``exoffc serve`` runs it), on the default leg. The page picks the
study, a gain set and a patient, reads the row's figures, presses Replay in 3D, and then: the
page says so, the loop runs that patient (its leg lengths, its model, the gain set), the 3D
leg is drawn at the patient's lengths and the scene keeps rendering. (Who may replay is
tested in ``tests/app/test_study_replay.py``; a second page would double this test's time.)
"""

from __future__ import annotations

import shutil

import pytest
from playwright.sync_api import Page, expect, sync_playwright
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
    wait_until,
)

from exoffc_app.server import Dashboard
from exoffc_core.control.gains import FieldGains
from exoffc_core.presets.store import PresetStore
from exoffc_core.runtime.process import LoopConfig, ProcessClient
from exoffc_core.studies.population import PopulationSpec, sample_patient
from exoffc_core.studies.report import read_rows, summarize, write_study
from exoffc_core.studies.runner import run_sweep
from exoffc_core.studies.sweep import SweepSpec, gain_grid

pytestmark = pytest.mark.browser

STUDY, GAIN_SET, PATIENT = "alpha", "default: K_ft=30", 3


def type_into(page: Page, label: str, text: str) -> None:
    box = gui_input(page, label)
    box.fill(text)  # focuses and replaces (fewer pointer moves: each costs ~0.4 s in software rendering)
    box.press("Enter")


def pick(page: Page, label: str, option: str) -> None:
    combo = page.get_by_label(label, exact=True)
    if combo.input_value() != option:
        combo.click(no_wait_after=True)
        page.get_by_role("option", name=option, exact=True).click(no_wait_after=True)
    expect(combo).to_have_value(option, timeout=10_000)


def frames_rendered(page: Page) -> int:
    return page.evaluate("() => window.__viserTestpoints?.rendererInfo?.render?.frame ?? 0")


def drawn_height(page: Page, node: str) -> float | None:
    """The height of the cylinder drawn for ``node`` in the page [m] (viser scales a unit cylinder along its axis)."""
    return page.evaluate(
        """(name) => { let out = null; const ref = window.__viserMutable.nodeRefFromName[name];
             ref?.traverse(c => { if (out === null && c.geometry?.parameters?.height !== undefined)
               out = c.geometry.parameters.height * c.scale.y; }); return out; }""",
        node,
    )


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    studies = tmp_path_factory.mktemp("studies")
    spec = SweepSpec(population=PopulationSpec(size=4, seed=3),
                     gain_sets=gain_grid(FieldGains(), {"K_ft": [20.0, 30.0]}), duration=2.0, window=1.0)  # fmt: skip
    rows = run_sweep(spec, workers=1)
    write_study(studies / STUDY, spec, rows, summarize(spec, rows))
    store_dir = tmp_path_factory.mktemp("presets")
    for f in SHIPPED.glob("*.json"):
        shutil.copy(f, store_dir / f.name)
    client = ProcessClient(LoopConfig(history_seconds=20.0))
    dashboard = Dashboard(client, host="127.0.0.1", port=0, store=PresetStore(store_dir), studies_dir=studies,
                          frame_hz=FRAME_HZ, scene_hz=SCENE_HZ)  # fmt: skip
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            yield {"client": client, "dashboard": dashboard, "browser": browser, "pages": {}, "spec": spec,
                   "studies": studies}  # fmt: skip
        finally:
            browser.close()
            dashboard.close()
            client.close()


def test_a_patient_picked_in_the_studies_tab_is_replayed_in_the_3d_view(session) -> None:
    dashboard: Dashboard = session["dashboard"]
    spec: SweepSpec = session["spec"]
    row = next(r for r in read_rows(session["studies"] / STUDY / "rows.csv")
               if r["gain_set"] == GAIN_SET and r["patient"] == str(PATIENT))  # fmt: skip
    patient = sample_patient(spec.population, PATIENT)
    before = dashboard.client.query("status").path
    assert abs(before.l1_m - float(row["thigh_length_m"])) > 0.01, "the study's patient has another leg"

    page = open_page(session, "holder")
    wait_until(lambda: frames_rendered(page) > 0, "WebGL frames")
    click_tab(page, "Studies")
    pick(page, "Study", STUDY)
    pick(page, "Gain set", GAIN_SET)
    type_into(page, "Patient number", str(PATIENT))
    rms = f"RMS |d| {float(row['rms_abs_d_mm']):.1f} mm after convergence"
    expect(page.get_by_text(f"Patient {PATIENT} of {STUDY} under {GAIN_SET}").first).to_be_visible(timeout=10_000)
    expect(page.get_by_text(rms).first).to_be_visible(timeout=10_000)
    expect(page.get_by_text(f"thigh {float(row['thigh_length_m']):.3f} m").first).to_be_visible()

    old = dashboard.client
    page.get_by_role("button", name="Replay in 3D").click(no_wait_after=True)
    wait_until(lambda: dashboard.client is not old, "the session rebuilt", 30.0)
    expect(page.get_by_text(f"replaying patient {PATIENT} of '{STUDY}' under '{GAIN_SET}'").first).to_be_visible(
        timeout=30_000
    )
    expect(page.get_by_text(rms).first).to_be_visible()

    # The loop runs that patient, under that gain set, walking.
    status = dashboard.client.query("status")
    assert status.path.l1_m == pytest.approx(float(row["thigh_length_m"]), abs=5e-5)
    assert status.path.l2_m == pytest.approx(float(row["shank_length_m"]), abs=5e-5)
    assert status.patient == patient.model
    assert status.gains == spec.gain_sets[1].gains
    assert status.armed and not status.paused and status.source == "simulated"
    t0 = dashboard.client.latest().t
    wait_until(lambda: dashboard.client.latest().t > t0 + 0.5, "the replayed leg walking", 10.0)

    # The 3D view draws the patient's leg and keeps rendering.
    wait_until(lambda: abs((drawn_height(page, "/leg/thigh") or 0.0) - status.path.l1_m) < 1e-6,
               "the thigh drawn at the patient's length", 15.0)  # fmt: skip
    assert drawn_height(page, "/leg/shank") == pytest.approx(status.path.l2_m, abs=1e-6)
    frames = frames_rendered(page)
    wait_until(lambda: frames_rendered(page) > frames + 5, "WebGL frames after the replay", 15.0)
    assert page.evaluate("() => window.__viserTestpoints.rendererInfo.render.calls") > 0
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENSHOTS / "study_replay.png"))
