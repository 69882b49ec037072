"""The dashboard: a viser server in this process, the control loop in its own, a frame thread between.

The frame thread reads the loop's telemetry at ``frame_hz`` (30 Hz) and moves the shared scene at
``scene_hz`` (the frame rate unless lowered, and at once when the loop's state changes);
at the lower rates of ``REFRESH_HZ``, whatever the scene rate, it refreshes the loop status, the
status text and estimates (5 Hz, and at once when the loop's state changes), the plots (5 Hz), the
per-cycle metrics and the link status (1 Hz) of every connected browser. With no browser connected it
draws nothing and only keeps the loop status fresh (5 Hz). It never writes to the loop: edits go through
``Session``; a switch of source (simulated leg or a device over UDP) rebuilds the session.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from pathlib import Path

import numpy as np
import viser

from exoffc_app import viser_wakeup
from exoffc_app.logic.loop_processes import LoopProcesses
from exoffc_app.logic.preset_session import PresetSession
from exoffc_app.logic.session import LoopClient, Session
from exoffc_app.logic.source_switch import SourceSwitch
from exoffc_app.logic.study_replay import StudyReplay
from exoffc_app.panels.client_panel import ClientPanel
from exoffc_app.panels.hardware_panel import HardwarePanel
from exoffc_app.panels.preset_panel import PresetPanel
from exoffc_app.panels.study_panel import StudyPanel
from exoffc_app.rates import FRAME_HZ, REFRESH_HZ
from exoffc_app.views.plots import PlotsPanel, last_cycle_angles, metrics_markdown, time_series
from exoffc_app.views.scene import SceneView
from exoffc_core.control.law import CONTROL_MODES, adaptation_held
from exoffc_core.errors import ExoffcError, InvalidParameter
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.path_choice import PathChoice, build_path
from exoffc_core.presets.schema import (
    Preset,
)
from exoffc_core.presets.store import PresetStore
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

CAMERA_POSITION = (0.12, -1.7, -0.45)
CAMERA_LOOK_AT = (0.12, 0.0, -0.45)
"""The camera on −y looking along +y: the sagittal plane faces it, walking goes to the right."""


@dataclasses.dataclass(frozen=True)
class Browser:
    """One connected browser's panels: its controls, plots, metrics and the Presets, Hardware and Studies tabs.

    Built in viser's connect callback; after that only the frame thread writes their handles.
    """

    panel: ClientPanel
    plots: PlotsPanel
    metrics: viser.GuiMarkdownHandle
    presets: PresetPanel
    hardware: HardwarePanel
    studies: StudyPanel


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
    """

    def __init__(self, client: LoopClient, host: str = "127.0.0.1", port: int = 8080,
                 speed_group: str = "Free", frame_hz: float = FRAME_HZ, rate_hz: float = 1000.0,
                 store: PresetStore | None = None, preset_name: str = "default", preset: Preset | None = None,
                 studies_dir: str | Path | None = None, scene_hz: float | None = None) -> None:  # fmt: skip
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
        self.server.initial_camera.position = CAMERA_POSITION
        self.server.initial_camera.look_at = CAMERA_LOOK_AT
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self.session = Session(client, rate_hz)
        self.config: LoopConfig | None = getattr(client, "config", None)
        """The configuration of the running loop (None: a client that does not say; no source switch)."""
        self.path = _loop_path(self.session.status.path, (preset.path, PathChoice(speed_group=speed_group)))
        self.scene = SceneView(self.server, self.path)
        self._shape_range: tuple[object, tuple[float, float]] = (None, (math.nan, math.nan))
        self.presets = PresetSession(self.session, self.store, preset_name, preset, self._restart_on_same_source)
        self.source = SourceSwitch(self.session, lambda: self.config, self.restart)
        self.studies = StudyReplay(self.session, Path.cwd() if studies_dir is None else studies_dir, self.restart,
                                   lambda: self.config)  # fmt: skip
        self.browsers: dict[int, Browser] = {}
        """Every connected browser's panels, by viser client id."""
        self._clients_lock = threading.Lock()
        self._cycles: list = []
        self.frames = 0
        """Frames drawn since the start (the benchmark reads it); none while no browser is connected."""
        self._idle = 0
        self._stop = threading.Event()
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._thread = threading.Thread(target=self._frames, name="exoffc-dashboard-frames", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.port}/"

    # -- browsers ------------------------------------------------------------------------------
    def _connect(self, client: viser.ClientHandle) -> None:
        self.session.connect(client.client_id)
        panel = ClientPanel(client, self.session, lambda: self.shape_range)
        with panel.tabs["Plots"]:
            plots = PlotsPanel(client.gui, self.speed_group)
        with panel.tabs["Metrics"]:
            metrics = client.gui.add_markdown(metrics_markdown(self._cycles))
        with panel.tabs["Presets"]:
            presets = PresetPanel(client, self.presets)
        with panel.tabs["Hardware"]:
            hardware = HardwarePanel(client, self.session, self.source)
        with panel.tabs["Studies"]:
            studies = StudyPanel(client, self.studies)
        with self._clients_lock:
            self.browsers[client.client_id] = Browser(panel, plots, metrics, presets, hardware, studies)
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
    def shape_range(self) -> tuple[float, float]:
        """Min and max of the loop's path's speed profile shape g(σ) [m per cycle] (``GaitPath.speed_shape_spline``)."""
        path = self.path
        if self._shape_range[0] is not path:
            g = path.speed_shape_spline(np.linspace(0.0, path.length, 512, endpoint=False))
            self._shape_range = (path, (float(g.min()), float(g.max())))
        return self._shape_range[1]

    def restart(self, config: LoopConfig) -> None:
        """Rebuild the session for ``config`` (another leg, path, limits or source): a new loop process, a new scene.

        Raises ``ExoffcError`` (``LinkError`` when the device does not answer) with the running session untouched.
        """
        new = self.loops.start(config)
        with self._swap:
            old, self.client = self.client, new
            self.config = config
            self.session.client = new
            self.session.refresh()
            p = self.session.status.path
            self.path = _loop_path(p, (config.path_choice(),))
            self.scene = SceneView(self.server, self.path)
            self._cycles = []
        self.loops.retire(old)
        source = getattr(config, "hardware", None) or "simulated leg"
        log.info("session rebuilt (l1 %.3f m, l2 %.3f m, %s)", p.l1_m, p.l2_m, source)

    def _restart_on_same_source(self, config: LoopConfig) -> None:
        """A rebuild for a preset (another leg or path) stays on the device the session drives."""
        current = getattr(self.config, "hardware", None)
        self.restart(config if current is None else dataclasses.replace(config, hardware=current))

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
        if text_due:
            self._shown_flags = int(t.flags)
            banner, estimates = banner_text(t, self.session.status), estimates_text(t)
        for b in browsers:
            if b.panel.id not in self.browsers:
                continue  # gone since the copy above (its connection is closed)
            b.panel.sync()
            if text_due:
                b.panel.show(banner, estimates)
            for tab in (b.presets, b.hardware, b.studies):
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
                    by_window[w] = time_series(h, 1.0 / self.rate_hz, w)
                plot.show(by_window[w], w)
        if k % every["tabs"] == every["tabs"] // 2:
            new = self.client.query("cycles", len(self._cycles))
            if new:
                self._cycles.extend(new)  # type: ignore[arg-type]  # the answer to the cycles query is a list of CycleMetrics
            text = metrics_markdown(self._cycles)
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
                b.panel.show_cycles(self._cycles)
                b.presets.refresh()
                b.hardware.refresh()
                b.studies.refresh()

    def close(self) -> None:
        """Stop the frame thread and the viser server (the loop client is the caller's to close)."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.server.stop()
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
        f"{state}{' · ' + ', '.join(extra) if extra else ''}\n\n"
        f"Session time **{t.t:.1f} s** · d {d} · tunnel ±{t.tunnel_half_width * 100:.1f} cm · "
        f"field {100 * t.assistance:.0f} % · compensation {100 * t.compensation:.0f} %"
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
