"""The shared 3D scene (``server.scene``): the leg in its tunnel, updated from telemetry at the frame rate.

Nodes are made once and then moved by assigning props (re-adding a node would break its handle).
Names, for tests and for the browser's scene tree: /leg/thigh, /leg/shank, /leg/hip, /leg/knee,
/leg/foot, /path, /tunnel/band, /tunnel/inner, /tunnel/outer, /closest_point, /forces/F_t,
/forces/F_n, /forces/F, /trace, /ghost/thigh, /ghost/shank, /status_label; the robot
(``views.exoskeleton``): /leg/thigh/cuff, /leg/shank/cuff, /leg/thigh/link, /leg/shank/link (children of the
segments, so they move with them), /exo/hip, /exo/knee (the actuators), /exo/hip_torque, /exo/knee_torque
(their torque), /pelvis, /ground.
"""

from __future__ import annotations

import numpy as np
import viser

from exoffc_app.views.exoskeleton import (
    ACTUATOR_LENGTH,
    ACTUATOR_RADIUS,
    CUFF_COLOR,
    EXO_SIDE_Y,
    GROUND_COLOR,
    IDLE_COLOR,
    LINK_COLOR,
    PELVIS_COLOR,
    actuator_look,
    ground_line,
    pelvis_box,
)
from exoffc_app.views.geometry import (
    ARROW_COLORS,
    PathDrawing,
    desired_pose,
    fading_trace,
    force_arrows,
    leg_points,
    polyline_segments,
    segment_pose,
    to_world,
    tunnel_band,
    tunnel_walls,
)
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.runtime.telemetry import FLAG_DISARMED, FLAG_FAULT, FLAG_PAUSED, FLAG_STOP, Telemetry, column

LEG_COLOR = (90, 110, 140)
FAULT_COLOR = (220, 40, 40)
PAUSE_COLOR = (200, 160, 40)
SEGMENT_RADIUS = 0.03


class SceneView:
    """Builds the scene for one leg and path, and moves it to each telemetry snapshot."""

    def __init__(self, server: viser.ViserServer, path: GaitPath,
                 torque_limit: tuple[float, float] = (100.0, 100.0)) -> None:  # fmt: skip
        # ``torque_limit``: |τ| [N·m] at which each actuator is drawn full (red, largest).
        self.server, self.path, self.torque_limit = server, path, torque_limit
        self.drawing = PathDrawing.of(path)
        self.half_width: float | None = None
        sc = server.scene
        sc.set_up_direction("+z")
        # No shadows: in this side view they add little, and a computer without a graphics card (a clinic's
        # PC, a headless test browser) renders in software, where the shadow pass cost over half of each
        # frame (5.4 → 12 frames/s in headless Chromium, measured with this scene).
        sc.configure_default_lights(True, cast_shadow=False)
        sc.add_grid("/grid", width=2.0, height=2.0, plane="xz", position=(0.2, 0.05, -0.6), cell_size=0.1)
        self.path_lines = sc.add_line_segments(
            "/path", polyline_segments(self.drawing.points, closed=True), (20, 150, 60), thickness=0.004
        )
        verts, faces = tunnel_band(self.drawing, 0.05)
        self.band = sc.add_mesh_simple("/tunnel/band", verts, faces, color=(120, 200, 140), opacity=0.25, side="double")
        inner, outer = tunnel_walls(self.drawing, 0.05)
        self.inner = sc.add_line_segments(
            "/tunnel/inner", polyline_segments(inner, True), (60, 140, 90), thickness=0.002
        )
        self.outer = sc.add_line_segments(
            "/tunnel/outer", polyline_segments(outer, True), (60, 140, 90), thickness=0.002
        )
        l1, l2 = path.l1, path.l2
        self.thigh = sc.add_cylinder("/leg/thigh", radius=SEGMENT_RADIUS, height=l1, color=LEG_COLOR)
        self.shank = sc.add_cylinder("/leg/shank", radius=SEGMENT_RADIUS * 0.85, height=l2, color=LEG_COLOR)
        self.hip = sc.add_icosphere("/leg/hip", radius=0.045, color=(60, 60, 70))
        self.knee = sc.add_icosphere("/leg/knee", radius=0.04, color=(60, 60, 70))
        self.foot = sc.add_icosphere("/leg/foot", radius=0.035, color=(30, 30, 30))
        self.closest = sc.add_icosphere("/closest_point", radius=0.012, color=(230, 30, 30))
        self._build_robot(l1, l2)
        self.ghost = [
            sc.add_cylinder("/ghost/thigh", radius=SEGMENT_RADIUS * 0.7, height=l1, color=(150, 150, 150), opacity=0.3),
            sc.add_cylinder("/ghost/shank", radius=SEGMENT_RADIUS * 0.6, height=l2, color=(150, 150, 150), opacity=0.3),
        ]
        # The arrows hang from a frame moved to the foot each frame (a plain pose update reaches the
        # browser every frame; rebuilding batched arrows from new points lags behind in software rendering).
        self.forces = sc.add_frame("/forces", show_axes=False)
        self.arrows = {
            name: sc.add_arrows(f"/forces/{name}", np.zeros((1, 2, 3)), np.array([color], dtype=np.uint8),
                                shaft_radius=0.006, head_radius=0.014, head_length=0.03, visible=False)
            for name, color in ARROW_COLORS.items()
        }  # fmt: skip
        self.trace = sc.add_line_segments("/trace", np.zeros((1, 2, 3)), (20, 20, 20), thickness=0.003, visible=False)
        self.label = sc.add_label("/status_label", "", position=(0.0, 0.0, 0.18))
        self.set_tunnel(0.05)

    def _build_robot(self, l1: float, l2: float) -> None:
        """The exoskeleton: cuffs and links on the segments, actuators at hip and knee, the pelvis, the ground."""
        sc = self.server.scene
        side = (0.0, EXO_SIDE_Y, 0.0)
        for name, length, cuff_at in (("thigh", l1, 0.12), ("shank", l2, -0.05)):
            # A segment's local +z runs along it from its centre (``segment_pose``); local y is world y.
            sc.add_cylinder(f"/leg/{name}/cuff", radius=SEGMENT_RADIUS * 1.75, height=0.09 * length / 0.45,
                            color=CUFF_COLOR, position=(0.0, 0.0, cuff_at * length))  # fmt: skip
            sc.add_cylinder(f"/leg/{name}/link", radius=0.011, height=0.92 * length, color=LINK_COLOR, position=side)
        axis = viser.transforms.SO3.from_x_radians(np.pi / 2).wxyz  # the cylinder's +z onto the joint's axis (y)
        self.actuators = [
            sc.add_cylinder(f"/exo/{joint}", radius=ACTUATOR_RADIUS, height=ACTUATOR_LENGTH, color=IDLE_COLOR,
                            wxyz=axis, position=side)
            for joint in ("hip", "knee")
        ]  # fmt: skip
        self.torque_labels = [
            sc.add_label(f"/exo/{joint}_torque", "", position=(0.0, EXO_SIDE_Y, 0.0)) for joint in ("hip", "knee")
        ]
        centre, size = pelvis_box(l1)
        sc.add_box("/pelvis", dimensions=size, position=centre, color=PELVIS_COLOR)
        self.ground_points = ground_line(self.drawing.points)
        sc.add_line_segments("/ground", self.ground_points, GROUND_COLOR, thickness=0.006)

    def set_tunnel(self, half_width: float) -> None:
        """Redraw the tunnel's walls and band at D_t [m] (only when it changed)."""
        if half_width == self.half_width or not np.isfinite(half_width):
            return
        self.half_width = half_width
        verts, _ = tunnel_band(self.drawing, half_width)
        inner, outer = tunnel_walls(self.drawing, half_width)
        with self.server.atomic():
            self.band.vertices = verts
            self.inner.points = polyline_segments(inner, True).astype(np.float32)
            self.outer.points = polyline_segments(outer, True).astype(np.float32)

    def update(self, t: Telemetry, trace_xy: np.ndarray | None, show_ghost: bool = True) -> None:
        """Move everything to snapshot ``t``; ``trace_xy`` (k, 2) is the foot over the last cycle."""
        self.set_tunnel(t.tunnel_half_width)
        hip, knee, foot = leg_points(self.path.l1, self.path.l2, t.q)
        (c1, _, r1), (c2, _, r2) = segment_pose(hip, knee), segment_pose(knee, foot)
        flags = int(t.flags)
        color = (
            FAULT_COLOR
            if flags & (FLAG_FAULT | FLAG_STOP)
            else PAUSE_COLOR
            if flags & (FLAG_PAUSED | FLAG_DISARMED)
            else LEG_COLOR
        )
        arrows = force_arrows(t.foot, t.t_hat, t.n_hat, t.F_total, t.F) if np.all(np.isfinite(t.t_hat)) else None
        with self.server.atomic():
            self.thigh.position, self.thigh.wxyz = c1, r1
            self.shank.position, self.shank.wxyz = c2, r2
            self.knee.position, self.foot.position = to_world(knee), to_world(foot)
            self.thigh.color = self.shank.color = color
            if np.all(np.isfinite(t.p_d)):
                self.closest.position, self.closest.visible = to_world(t.p_d), True
            else:
                self.closest.visible = False
            shown = set(arrows.names) if arrows is not None else set()
            self.forces.position = to_world(foot)
            for i, name in enumerate(arrows.names if arrows is not None else ()):
                relative = arrows.points[i : i + 1] - to_world(foot)  # type: ignore[union-attr]  # names come from arrows, so arrows is set
                self.arrows[name].points = relative.astype(np.float32)
            for name, h in self.arrows.items():
                h.visible = name in shown
            if trace_xy is not None:
                seg, cols = fading_trace(trace_xy)
                if len(seg):
                    self.trace.points, self.trace.colors, self.trace.visible = seg.astype(np.float32), cols, True
            phase = t.gait_phase
            if show_ghost and np.isfinite(phase):
                g_hip, g_knee, g_foot = leg_points(self.path.l1, self.path.l2, desired_pose(self.path, phase))
                (g1, _, gr1), (g2, _, gr2) = segment_pose(g_hip, g_knee), segment_pose(g_knee, g_foot)
                self.ghost[0].position, self.ghost[0].wxyz = g1, gr1
                self.ghost[1].position, self.ghost[1].wxyz = g2, gr2
            for g in self.ghost:
                g.visible = show_ghost and np.isfinite(phase)
            self.label.text = state_word(flags)
            for i, (joint_xy, actuator, label) in enumerate(
                zip((np.zeros(2), knee), self.actuators, self.torque_labels)
            ):
                tau = float(t.tau[i])
                scale, look = actuator_look(tau, self.torque_limit[i])
                actuator.position = to_world(joint_xy) + (0.0, EXO_SIDE_Y, 0.0)
                actuator.scale, actuator.color = scale, look
                label.position = to_world(joint_xy) + (0.07, EXO_SIDE_Y, 0.05)
                label.text = f"{tau:+.0f} N·m" if np.isfinite(tau) else "—"


def state_word(flags: int) -> str:
    """The word over the leg for the state in ``flags``."""
    if flags & FLAG_STOP:
        return "STOPPED (latched)"
    if flags & FLAG_FAULT:
        return "FAULT"
    if flags & FLAG_PAUSED:
        return "PAUSED"
    if flags & FLAG_DISARMED:
        return "DISARMED"
    return ""


def foot_trace(history: np.ndarray) -> np.ndarray:
    """Foot positions (k, 2) from telemetry rows."""
    return column(history, "foot")
