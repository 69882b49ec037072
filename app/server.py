"""The dashboard: a viser server in this process, the control loop in its own, a frame thread between.

The frame thread reads the loop's telemetry at ``frame_hz`` (30 Hz) and moves the shared scene at
``scene_hz`` (the frame rate unless lowered, and at once when the loop's state changes);
at the lower rates of ``REFRESH_HZ``, whatever the scene rate, it refreshes the loop status, the
status text, the figures at a glance and estimates (5 Hz, and at once when the loop's state changes; the
completed cycles are fetched at that rate too), the plots (5 Hz), the per-cycle metrics and trends and the link
status (1 Hz) of every connected browser, and it publishes the patient's screen's state every frame
(``patient_page``). With no browser connected it draws nothing and only keeps the loop status fresh (5 Hz), and
the patient's screen's state while one is open. It never writes to the loop: edits go through ``Session``; a
switch of source (simulated leg or a device over UDP) rebuilds the session.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from pathlib import Path
from typing import Literal

import numpy as np
import viser

from exoffc_app import viser_wakeup
from exoffc_app.logic.goal_state import GoalState
from exoffc_app.logic.loop_processes import LoopProcesses
from exoffc_app.logic.preset_session import PresetSession
from exoffc_app.logic.session import LoopClient, Session
from exoffc_app.logic.session_record import DEFAULT_MARKS, SessionRecord
from exoffc_app.logic.source_switch import SourceSwitch
from exoffc_app.logic.study_replay import StudyReplay
from exoffc_app.panels.client_panel import ClientPanel
from exoffc_app.panels.hardware_panel import HardwarePanel
from exoffc_app.panels.preset_panel import PresetPanel
from exoffc_app.panels.session_panel import SessionPanel
from exoffc_app.panels.study_panel import StudyPanel
from exoffc_app.patient_page import PatientPage
from exoffc_app.rates import FRAME_HZ, REFRESH_HZ
from exoffc_app.views.camera import DEFAULT_FOV, DEFAULT_WINDOW, framing, leg_box
from exoffc_app.views.cycle_trends import CycleTrends
from exoffc_app.views.exoskeleton import pelvis_box
from exoffc_app.views.glance import Glance, glance, glance_html
from exoffc_app.views.plots import PlotsPanel, last_cycle_angles, metrics_markdown, time_series
from exoffc_app.views.scene import SceneView
from exoffc_app.views.status_text import PathTiming
from exoffc_core.control.law import CONTROL_MODES, adaptation_held
from exoffc_core.errors import ExoffcError, InvalidParameter
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.leg_model import LegParams, parameter_vector
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.model.reference_demand import ReferenceTorques, reference_torques
from exoffc_core.presets.schema import (
    Preset,
)
from exoffc_core.presets.store import PresetStore
from exoffc_core.runtime.event_journal import JournalPage
from exoffc_core.runtime.process import LoopConfig
from exoffc_core.runtime.status import LoopStatus, PathStatus
from exoffc_core.runtime.telemetry import (
    FLAG_DISARMED,
    FLAG_FAULT,
    FLAG_PAUSED,
    FLAG_RAMPING,
    FLAG_SATURATED,
    FLAG_STOP,
    Telemetry,
    column,
)

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Browser:
    """One connected browser's panels: its controls, plots, metrics and the Presets, Hardware and Studies tabs.

    Built in viser's connect callback; after that only the frame thread writes their handles.
    """

    panel: ClientPanel
    plots: PlotsPanel
    metrics: viser.GuiMarkdownHandle
    trends: CycleTrends
    presets: PresetPanel
    hardware: HardwarePanel
    studies: StudyPanel
    record: SessionPanel


class Dashboard:
    """The viser dashboard of one loop client.

    Args:
        client: The loop client (``ProcessClient`` in ``exoffc serve``).
        host: Address to bind (127.0.0.1 unless the operator asked otherwise).
        port: Port (0: any free port; read ``port`` after).
        speed_group: Normative speed group of the loop's path (for the scene and the gait plot).
        frame_hz: Rate of the frame thread [Hz]: the highest rate anything in the pages is updated at.
        scene_hz: Rate the 3D scene moves at [Hz] (default: ``frame_hz``). A computer without a graphics
            card renders the scene in software, and each change of it costs the browser a quarter of a
            second of frames (viser's settle window): there a lower rate keeps the page responsive.
        studies_dir: Where the Studies tab looks for studies (``exoffc sweep --out``; default: the current directory).
        patient_port: Port of the patient's screen (``patient_page``; 0: any free port; "next": the dashboard's
            port + 1; None: no patient's screen). A port that is taken raises ``ExoffcError``.
        sessions_dir: Where sessions are recorded (``session_folders``; None: not recorded).
        marks: The labels of the one-click marks.
        recorder_options: Passed to each session's ``Recorder`` (``min_free_bytes`` ...).
    """

    def __init__(self, client: LoopClient, host: str = "127.0.0.1", port: int = 8080,
                 speed_group: str = "Free", frame_hz: float = FRAME_HZ, rate_hz: float = 1000.0,
                 store: PresetStore | None = None, preset_name: str = "default", preset: Preset | None = None,
                 studies_dir: str | Path | None = None, scene_hz: float | None = None,
                 patient_port: int | Literal["next"] | None = 0, sessions_dir: str | Path | None = None,
                 marks: tuple[str, ...] = DEFAULT_MARKS, recorder_options: dict | None = None) -> None:  # fmt: skip
        scene_hz = frame_hz if scene_hz is None else scene_hz
        if not (np.isfinite(frame_hz) and frame_hz > 0.0 and np.isfinite(scene_hz) and 0.0 < scene_hz <= frame_hz):
            raise InvalidParameter(f"scene rate {scene_hz} Hz: it must be > 0 and at most the frame rate {frame_hz} Hz")
        self.client, self.frame_hz, self.rate_hz, self.speed_group = client, frame_hz, rate_hz, speed_group
        self.scene_hz = scene_hz
        self._every = {name: max(1, round(frame_hz / hz)) for name, hz in {**REFRESH_HZ, "scene": scene_hz}.items()}
        """Frames between refreshes of each kind (``REFRESH_HZ``, and the scene at ``scene_hz``)."""
        self._shown_flags: int | None = None
        self._scene_flags: int | None = None
        self._trace_frame = -(10**9)
        """The frame the foot's trace was last read at."""
        self.store = store if store is not None else PresetStore()
        preset = preset if preset is not None else self.store.load(preset_name)
        self.loops = LoopProcesses()
        """The loop processes this dashboard starts when it rebuilds the session: closed with it."""
        self._swap = threading.RLock()
        viser_wakeup.install()  # before the server builds its message buffers (a lost wakeup froze pages)
        self.server = viser.ViserServer(host=host, port=port, label="exoffc", verbose=False)
        # A public share tunnel through an outside service would expose a dashboard with no login.
        self.server.request_share_url = lambda *a, **k: None  # type: ignore[method-assign]  # viser has no switch for the share tunnel: this method is replaced on purpose
        self.server.gui.configure_theme(
            titlebar_content=None, control_width="large", show_share_button=False,
            dark_mode=False, brand_color=(40, 90, 160),
        )  # fmt: skip
        self.session = Session(client, rate_hz)
        self.config: LoopConfig | None = getattr(client, "config", None)
        """The configuration of the running loop (None: a client that does not say; no source switch)."""
        self.path = _loop_path(self.session.status.path, (preset.path, PathChoice(speed_group=speed_group)))
        self.scene = self._scene()
        position, look_at = self.camera_for(*DEFAULT_WINDOW, DEFAULT_FOV)
        self.server.initial_camera.position, self.server.initial_camera.look_at = position, look_at
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self._path_timing: tuple[object, PathTiming] = (None, PathTiming())
        self._reference_demand: tuple[object, ReferenceTorques | None] = (None, None)
        self.goal = GoalState(self.session, preset.session_goal)
        """The session goal (steps or time): the screens' alone, saved with the preset."""
        self.presets = PresetSession(self.session, self.store, preset_name, preset, self._restart_on_same_source,
                                     self.goal, on_loaded=self._preset_loaded)  # fmt: skip
        self.record = SessionRecord(self.session, None if sessions_dir is None else Path(sessions_dir),
                                    lambda: {"name": self.presets.name, "patient_id": self.presets.saved.patient_id,
                                             "leg_side": self.presets.leg_side}, marks,
                                    **(recorder_options or {}))  # fmt: skip
        """The session's recording, notes and marks (``logic.session_record``)."""
        self.record.file_left_behind()  # the sessions a dashboard killed before it could end them: reports, index
        self.source = SourceSwitch(self.session, lambda: self.config, self.restart)
        self.studies = StudyReplay(self.session, Path.cwd() if studies_dir is None else studies_dir, self.restart,
                                   lambda: self.config)  # fmt: skip
        self.browsers: dict[int, Browser] = {}
        """Every connected browser's panels, by viser client id."""
        self._clients_lock = threading.Lock()
        self._cycles: list = []
        self._marks: list[float] = []
        """The loop times [s] of the session's notes and marks (the distance plot shows them)."""
        self._events_next = 0
        self.frames = 0
        """Frames drawn since the start (the benchmark reads it); none while no browser is connected."""
        self._idle = 0
        self._stop = threading.Event()
        self.patient = self._patient_page(host, patient_port)
        """The patient's screen (read-only, its own port); None when not served."""
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._thread = threading.Thread(target=self._frames, name="exoffc-dashboard-frames", daemon=True)
        self._thread.start()
        self.record.begin("the dashboard started")

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.port}/"

    def _patient_page(self, host: str, port: int | Literal["next"] | None) -> PatientPage | None:
        if port is None:
            return None
        number = self.port + 1 if port == "next" else port
        try:
            return PatientPage(host, number)
        except OSError as exc:
            self.server.stop()
            raise ExoffcError(f"the patient's screen cannot listen on {host}:{number}: {exc.strerror or exc}") from None

    def _scene(self) -> SceneView:
        limit = self.session.status.safety.limits.torque_limit
        return SceneView(self.server, self.path, (float(limit[0]), float(limit[1])))

    def camera_for(self, width_px: int, height_px: int, fov: float) -> tuple[np.ndarray, np.ndarray]:
        """(position, look-at) that frame the leg, its path and the pelvis in a window's free part (``camera``)."""
        centre, size = pelvis_box(self.path.l1)
        return framing(width_px, height_px, fov, leg_box(self.scene.drawing.points, centre[2] + size[2] / 2))

    # -- browsers ------------------------------------------------------------------------------
    def _connect(self, client: viser.ClientHandle) -> None:
        self.session.connect(client.client_id)
        try:  # the leg in the part of this browser's window the panel leaves free
            cam = client.camera
            position, look_at = self.camera_for(cam.image_width, cam.image_height, cam.fov)
            with client.atomic():
                cam.position, cam.look_at = position, look_at
        except Exception:  # a camera that has not reported its size: the server's initial camera holds
            log.exception("could not frame the camera of browser %d", client.client_id)
        panel = ClientPanel(client, self.session, lambda: self.path_timing, self.goal, self.patient_url,
                            lambda: self.reference_demand)  # fmt: skip
        with panel.tabs["Plots"]:
            plots = PlotsPanel(client.gui, self.speed_group)
        with panel.tabs["Metrics"]:
            trends = CycleTrends(client.gui)
            metrics = client.gui.add_markdown(metrics_markdown(self._cycles))
        with panel.tabs["Session"]:
            record = SessionPanel(client, self.record)
        with panel.tabs["Presets"]:
            presets = PresetPanel(client, self.presets, self.record.sessions_of)
        with panel.tabs["Hardware"]:
            hardware = HardwarePanel(client, self.session, self.source)
        with panel.tabs["Studies"]:
            studies = StudyPanel(client, self.studies)
        with self._clients_lock:
            self.browsers[client.client_id] = Browser(panel, plots, metrics, trends, presets, hardware, studies,
                                                      record)  # fmt: skip
        log.info("browser %d connected (%d now)", client.client_id, len(self.browsers))

    def _disconnect(self, client: viser.ClientHandle) -> None:
        self.session.disconnect(client.client_id)
        with self._clients_lock:
            self.browsers.pop(client.client_id, None)

    # -- the frame thread ----------------------------------------------------------------------
    def _frames(self) -> None:
        period = 1.0 / self.frame_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self.frame()
            except Exception:
                log.exception("dashboard frame failed")
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:
                next_t = time.monotonic()
            self._stop.wait(max(0.0, delay))

    @property
    def path_timing(self) -> PathTiming:
        """The loop's path's speed profile range, min and max of g(σ) [m per cycle] (``GaitPath.speed_shape_spline``),
        and the highest cadence it was made for (``GaitPath.highest_cadence``)."""
        path = self.path
        if self._path_timing[0] is not path:
            g = path.speed_shape_spline(np.linspace(0.0, path.length, 512, endpoint=False))
            self._path_timing = (path, PathTiming((float(g.min()), float(g.max())), path.highest_cadence))
        return self._path_timing[1]

    @property
    def reference_demand(self) -> ReferenceTorques | None:
        """The loop's path's reference torques (``model.reference_demand``) for the Table 1 leg's masses on the
        path's own thigh and shank lengths: what walking it at a cadence asks (None when they cannot be made)."""
        path = self.path
        if self._reference_demand[0] is not path:
            try:
                a = parameter_vector(LegParams(thigh_length=path.l1, shank_length=path.l2))
                self._reference_demand = (path, reference_torques(path, a))
            except (ExoffcError, ValueError):
                log.exception("no reference torques for the path %s", path.source)
                self._reference_demand = (path, None)
        return self._reference_demand[1]

    def restart(self, config: LoopConfig, begin_session: bool = True) -> None:
        """Rebuild the session for ``config`` (another leg, path, limits or source): a new loop process, a new scene.
        The session under way ends (its recording finished before its loop goes); a new one begins unless
        ``begin_session`` is False (a preset's load begins it, under the preset's name).

        Raises ``ExoffcError`` (``LinkError`` when the device does not answer) with the running session untouched.
        """
        new = self.loops.start(config)
        self.record.rebuilding()
        with self._swap:
            old, self.client = self.client, new
            self.config = config
            self.session.client = new
            self.session.refresh()
            p = self.session.status.path
            self.path = _loop_path(p, (config.path_choice(),))
            self.scene = self._scene()
            self._cycles = []
            self._marks, self._events_next = [], 0
        self.loops.retire(old)
        if begin_session:
            self.record.begin("the loop was rebuilt")
        source = getattr(config, "hardware", None) or "simulated leg"
        log.info("session rebuilt (l1 %.3f m, l2 %.3f m, %s)", p.l1_m, p.l2_m, source)

    def _restart_on_same_source(self, config: LoopConfig) -> None:
        """A rebuild for a preset (another leg or path) stays on the device the session drives."""
        current = getattr(self.config, "hardware", None)
        self.restart(config if current is None else dataclasses.replace(config, hardware=current), begin_session=False)

    def _preset_loaded(self, name: str, renamed: bool) -> None:
        """A preset of another name, or any preset after a rebuild, begins a session (``session_record``)."""
        if renamed or not self.record.running:
            self.record.begin(f"preset {name!r} loaded")

    def frame(self) -> None:
        """One frame: the scene every time; status, plots and metrics every few frames."""
        with self._swap:
            self._frame()

    def _frame(self) -> None:
        with self._clients_lock:
            watched = bool(self.browsers)
        if not watched:  # nobody to draw for: the status stays fresh (5 Hz) for the next browser, nothing else runs
            self._idle += 1
            if self._idle % self._every["status"] == 0:
                self.session.refresh()
            if self.patient is not None and self.patient.watched:  # but a patient's screen has its state
                t = self.client.latest()
                if t is not None:
                    self._publish(t, cycles_due=self._idle % self._every["text"] == 0)
            return
        t = self.client.latest()
        if t is None:
            return
        k = self.frames
        self.frames += 1
        every = self._every
        # The scene at its own rate, but a change of state (a fault's colour) at once.
        if k % every["scene"] == 0 or int(t.flags) != self._scene_flags:
            self._scene_flags = int(t.flags)
            trace = None
            if k - self._trace_frame >= every["trace"]:
                self._trace_frame = k
                cycle_time = min(self.session.status.gains.cycle_time(self.path.length), 20.0)
                h = self.client.history(min(cycle_time, 10.0), stride=10)
                trace = column(h, "foot") if len(h) else None
            self.scene.update(t, trace)
        if k % every["status"] == 0:
            self.session.refresh()
        with self._clients_lock:
            browsers = list(self.browsers.values())
        plots = [b.plots for b in browsers]
        # The text at its own rate (each update re-lays out every page), but a change of state at once.
        text_due = k % every["text"] == 0 or int(t.flags) != self._shown_flags
        at_a_glance = self._publish(t, cycles_due=text_due)
        if text_due:
            self._shown_flags = int(t.flags)
            banner, estimates = banner_text(t, self.session.status), estimates_text(t)
            glance_text = glance_html(at_a_glance)
        for b in browsers:
            if b.panel.id not in self.browsers:
                continue  # gone since the copy above (its connection is closed)
            b.panel.sync()
            if text_due:
                b.panel.show(banner, estimates, glance_text)
            for tab in (b.presets, b.hardware, b.studies, b.record):
                if tab.dirty:  # a callback acted in this tab: show its outcome now, not at the next 1 Hz refresh
                    tab.refresh()
        if k % every["plots"] == every["plots"] // 2 and plots:
            by_window: dict[float, dict] = {}
            for b in browsers:
                if b.panel.id not in self.browsers:
                    continue  # gone since the copy above
                plot = b.plots
                w = plot.window_s
                if w not in by_window:
                    h = self.client.history(w, stride=max(1, int(w * self.rate_hz / 600)))
                    by_window[w] = time_series(h, 1.0 / self.rate_hz, w, self._marks)
                plot.show(by_window[w], w)
        if k % every["tabs"] == every["tabs"] // 2:
            self._read_marks()
            text = metrics_markdown(self._cycles)
            target = self.session.status.progression_settings.rms_target
            angles = (
                last_cycle_angles(self.client.history(8.0, stride=4), plots[0].grid, self.speed_group)
                if plots
                else None
            )
            for b in browsers:
                if b.panel.id not in self.browsers:
                    continue  # gone since the copy above (its connection is closed: nothing would be delivered)
                if b.metrics.content != text:
                    b.metrics.content = text
                b.plots.show_gait(angles, len(self._cycles))
                b.trends.show(self._cycles, target)
                b.panel.show_cycles(self._cycles)
                b.presets.refresh()
                b.record.refresh()
                b.hardware.refresh()
                b.studies.refresh()

    def _read_marks(self) -> None:
        """The notes and marks the loop logged since the last look (its event journal)."""
        page = self.client.query("events", self._events_next)
        if isinstance(page, JournalPage):
            self._marks += [e["t"] for e in page.events if e["kind"] == "Note" and e["detail"].get("accepted")]
            self._events_next = page.next

    def _publish(self, t: Telemetry, cycles_due: bool) -> Glance:
        """The session at a glance for snapshot ``t`` (the completed cycles fetched first when ``cycles_due``),
        published to the patient's screen."""
        if cycles_due:
            new = self.client.query("cycles", len(self._cycles))
            if new:
                self._cycles.extend(new)  # type: ignore[arg-type]  # the answer to the cycles query is a list of CycleMetrics
        g = glance(t, self._cycles, self.session.status.progression_settings.rms_target, self.goal.goal,
                   1.0 / self.rate_hz)  # fmt: skip
        if self.patient is not None:
            self.patient.publish(g.for_patient())
        return g

    @property
    def patient_url(self) -> str | None:
        """The patient's screen's address (None: not served)."""
        return None if self.patient is None else self.patient.url

    def close(self) -> None:
        """Stop the frame thread, the viser server and the patient's page (the loop client is the caller's to close)."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.record.close()
        self.server.stop()
        if self.patient is not None:
            self.patient.close()
        self.loops.close()


def _loop_path(loop_path: PathStatus, choices: tuple[PathChoice, ...]) -> GaitPath:
    """The loop's path rebuilt here for drawing: the first choice whose path is the loop's (by length)."""
    for choice in choices:
        path = build_path(choice, loop_path.l1_m, loop_path.l2_m)
        if abs(path.length - loop_path.length_m) < 1e-9:
            return path
    raise ExoffcError(f"cannot draw the loop's path ({loop_path.source}): none of {choices} gives it")


def banner_text(t: Telemetry, status: LoopStatus) -> str:
    """The status line every browser shows above its tabs."""
    flags = int(t.flags)
    if flags & FLAG_STOP:
        state = f"⛔ **STOPPED (latched)**: {status.fault or 'STOP'}. Reset fault, then Arm."
    elif flags & FLAG_FAULT:
        state = f"⚠️ **FAULT**: {status.fault}. Reset fault, then Arm."
    elif flags & FLAG_PAUSED:
        state = "⏸ **PAUSED**"
    elif flags & FLAG_DISARMED:
        state = "**DISARMED**: press Arm"
    else:
        state = "▶ **RUNNING**"
    extra = []
    if flags & FLAG_SATURATED:
        extra.append("torque limited")
    if flags & FLAG_RAMPING:
        extra.append("ramping")
    held = adaptation_held(status.gains, float(t.assistance), float(t.compensation))
    if CONTROL_MODES[int(t.mode)] == "adaptive" and held is not None:
        extra.append(held)
    d = f"{t.d * 1e3:+.1f} mm" if np.isfinite(t.d) else "—"
    return (
        f"{state}{' · ' + ', '.join(extra) if extra else ''}\n\nd now {d} · tunnel ±{t.tunnel_half_width * 100:.1f} cm"
    )


def estimates_text(t: Telemetry) -> str:
    """The 8 estimates beside the simulated truth (when there is one)."""
    a, truth = t.a_hat, t.a_true
    has_truth = np.all(np.isfinite(truth))
    head = "| | â | true a (simulated) |\n|---|---|---|" if has_truth else "| | â |\n|---|---|"
    rows = [
        f"| a{i + 1} | {a[i]:.4g} | {truth[i]:.4g} |" if has_truth else f"| a{i + 1} | {a[i]:.4g} |" for i in range(8)
    ]
    return head + "\n" + "\n".join(rows)
