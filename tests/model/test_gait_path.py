"""Tests of ``exoffc_core.model.gait_path`` (the desired foot path and the projection onto it).

Expected values come from independent computations, never from the function under test:
brute-force nearest points on a dense sampling of the path (refined by a bounded scalar
minimisation of |P − C(σ)|² that uses only ``path.point``), finite-difference turning rates of
the tangent, geometric facts of docs/formulation.md §Conventions / §Task space (n̂ = (t_y, −t_x),
d = n̂·(P − P_d), ḋ = v_n, clockwise loop) and the figures of its "first numerical study".
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

import exoffc_core
from exoffc_core.control.law import start_phase
from exoffc_core.errors import InvalidParameter, PathError
from exoffc_core.model import kinematics
from exoffc_core.model.gait_data import SPEED_GROUPS
from exoffc_core.model.gait_path import GaitPath
from exoffc_core.model.path_geometry import segments_cross

L1, L2 = 0.494, 0.405
"""Table 1 thigh and shank lengths [m]."""
ANGLE_HEADER = ["cycle_pct", "hip_flexion_deg", "knee_flexion_deg"]
POINT_HEADER = ["x_m", "y_m"]
CONVENTIONS = ("thigh_vs_vertical", "hip_flexion")


# -- helpers ------------------------------------------------------------------------------------
def _wrap(x, length: float):
    """Signed difference of path coordinates wrapped to [−L/2, L/2)."""
    return (np.asarray(x) + 0.5 * length) % length - 0.5 * length


def _dense(path: GaitPath, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n path coordinates uniform on [0, L) and the points C(σ) there (brute-force table)."""
    s = np.linspace(0.0, path.length, n, endpoint=False)
    return s, np.array([path.point(v) for v in s])


def _numeric_tangent(path: GaitPath, s: float, h: float = 1e-6) -> np.ndarray:
    """Unit tangent by a central difference of ``path.point``."""
    t = path.point(s + h) - path.point(s - h)
    return t / np.linalg.norm(t)


def _brute_force(path: GaitPath, s_tab: np.ndarray, q: np.ndarray, d2: np.ndarray):
    """Brute-force closest point of ``q``: returns (distance, point, gap to the next distinct minimum).

    ``d2`` is |q − C(s_tab)|². The table minimiser is refined by a bounded minimisation of
    |q − C(σ)|² over one table spacing either side. The gap is the distance to the best other
    local minimum of the table lying more than 2 mm along the path from the global one, minus
    the global distance (∞ when there is none): a small gap means q is near the medial axis.
    """
    length, h = path.length, path.length / len(s_tab)
    k = int(np.argmin(d2))
    res = minimize_scalar(
        lambda s: float(np.sum((path.point(s) - q) ** 2)),
        bounds=(s_tab[k] - h, s_tab[k] + h),
        method="bounded",
        options={"xatol": 1e-12},
    )
    dist = math.sqrt(res.fun)
    local = np.flatnonzero((d2 <= np.roll(d2, 1)) & (d2 < np.roll(d2, -1)))
    sep = np.abs(_wrap(s_tab[local] - s_tab[k], length))
    others = local[sep > 0.002]
    gap = float(np.sqrt(np.min(d2[others])) - dist) if len(others) else math.inf
    return dist, path.point(res.x), gap


def _hausdorff(a: GaitPath, b: GaitPath, n: int = 3000) -> float:
    """Symmetric Hausdorff distance [m] between two paths, on n samples each."""
    pa, pb = a.sample(n), b.sample(n)
    dist = np.linalg.norm(pa[:, None, :] - pb[None, :, :], axis=-1)
    return float(max(dist.min(axis=0).max(), dist.min(axis=1).max()))


def _write_csv(folder: Path, name: str, header: list[str], rows) -> Path:
    f = folder / name
    with open(f, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return f


def _free_angle_rows() -> list[list[float]]:
    """(cycle_pct, thigh = hip flexion − pelvic tilt, knee) of the shipped Free group, read with ``csv``."""
    src = Path(exoffc_core.__file__).parent / "data" / "normative_gait_all_speeds.csv"
    with open(src, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r["speed_group"] == "Free"]
    return [
        [float(r["cycle_pct"]), float(r["hip_flexion_deg"]) - float(r["pelvic_tilt_deg"]), float(r["knee_flexion_deg"])]
        for r in rows
    ]


def _tip_pairs(path: GaitPath, n: int = 3000):
    """Sample pairs (i, j) more than 0.1 m apart along the path but < 5 mm apart in space."""
    s, p = _dense(path, n)
    dist = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    along = np.abs(_wrap(s[:, None] - s[None, :], path.length))
    i, j = np.nonzero((along > 0.1) & (dist < 0.005))
    keep = i < j
    return s, p, i[keep], j[keep], dist


# -- fixtures -----------------------------------------------------------------------------------
_PATHS: dict[tuple, GaitPath] = {}


def _normative(**kw) -> GaitPath:
    """GaitPath.normative(**kw), built once per session (a regularized path takes ~0.3 s)."""
    key = tuple(sorted(kw.items(), key=lambda kv: kv[0]))
    if key not in _PATHS:
        _PATHS[key] = GaitPath.normative(**kw)
    return _PATHS[key]


@pytest.fixture(scope="module")
def ref() -> GaitPath:
    return _normative()


@pytest.fixture(scope="module")
def raw() -> GaitPath:
    return _normative(regularization=None)


# -- 1. global projection against brute force -------------------------------------------------
@pytest.fixture(scope="module")
def foot_points(ref) -> np.ndarray:
    """300 random points in a box around the loop, and 100 at up to 0.2 m either side of it."""
    rng = np.random.default_rng(20240601)
    box = np.column_stack([rng.uniform(-0.5, 0.45, 300), rng.uniform(-0.92, -0.65, 300)])
    s = rng.uniform(0.0, ref.length, 100)
    offset = rng.uniform(-0.2, 0.2, 100)
    normals = [np.array([t[1], -t[0]]) for t in (_numeric_tangent(ref, v) for v in s)]
    off = np.array([ref.point(v) + o * n for v, o, n in zip(s, offset, normals)])
    return np.vstack([box, off])


def test_project_equals_brute_force_everywhere(ref, foot_points):
    s_tab, p_tab = _dense(ref, 200_000)
    p2 = np.sum(p_tab**2, axis=1)
    compared = 0
    for start in range(0, len(foot_points), 25):
        chunk = foot_points[start : start + 25]
        d2_all = np.maximum(p2[None, :] - 2.0 * chunk @ p_tab.T + np.sum(chunk**2, axis=1)[:, None], 0.0)
        for q, d2 in zip(chunk, d2_all):
            dist, point, gap = _brute_force(ref, s_tab, q, d2)
            pr = ref.project(q)
            assert abs(pr.d) == pytest.approx(dist, abs=1e-6), q
            assert np.linalg.norm(q - pr.point) == pytest.approx(dist, abs=1e-6), q
            if gap < 1e-3:  # within 1 mm of a tie between two distinct minima: the point is not unique
                continue
            compared += 1
            assert np.linalg.norm(pr.point - point) < 1e-6, (q, pr.point, point)
    assert compared > 0.9 * len(foot_points)


def test_projection_frame_and_sign_convention(ref, foot_points):
    for q in foot_points:
        pr = ref.project(q)
        assert np.linalg.norm(pr.t) == pytest.approx(1.0, abs=1e-12)
        assert pr.n == pytest.approx(np.array([pr.t[1], -pr.t[0]]), abs=1e-15)
        assert abs(np.dot(pr.n, pr.t)) < 1e-12
        e = q - pr.point
        assert abs(np.dot(pr.t, e)) < 1e-7  # P − P_d ∥ n̂
        assert pr.d == pytest.approx(float(np.dot(pr.n, e)), abs=1e-12)
        assert 0.0 <= pr.s < ref.length and 0.0 <= pr.phase < 1.0
    # t̂ points in the direction of increasing phase
    for s in np.linspace(0.0, ref.length, 37, endpoint=False):
        pr = ref.project(ref.point(s))
        assert np.dot(pr.t, _numeric_tangent(ref, s)) > 1 - 1e-9
    centroid = ref.sample(2000).mean(axis=0)
    assert ref.project(centroid).d > 0.0  # inside the loop: d > 0
    outside = np.array([0.0, -0.5])  # above the loop, 0.2 m below the hip
    assert ref.project(outside).d < 0.0


# -- 2. curvature -----------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["ref", "raw"])
def test_loop_runs_clockwise(which, ref, raw):
    path = ref if which == "ref" else raw
    p = path.sample(4000)
    x, y = p[:, 0], p[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert area < -0.01  # m²: clockwise with x right and y up


def test_curvature_matches_turning_rate(ref):
    h = 2e-5
    s = np.arange(0.0, ref.length, h)
    p = np.array([ref.point(v) for v in np.append(s, ref.length)])
    chord = np.diff(p, axis=0)
    ds = np.linalg.norm(chord, axis=1)
    theta = np.unwrap(np.arctan2(chord[:, 0], chord[:, 1]))  # t̂ = (sin θ, cos θ)
    closing = np.mod(theta[0] - theta[-1] + np.pi, 2 * np.pi) - np.pi
    assert theta[-1] - theta[0] + closing == pytest.approx(2 * np.pi, abs=1e-9)  # one clockwise turn
    kappa_fd = np.diff(theta) / (0.5 * (ds[1:] + ds[:-1]))  # at s[1:]
    kappa = np.array([ref.curvature(v) for v in s[1:]])
    assert np.all(np.abs(kappa - kappa_fd) <= 5e-3 + 1e-3 * np.abs(kappa))
    assert np.max(kappa) > 30.0 and np.min(kappa) < -1.0  # both signs occur: the test can see a sign flip
    for v in s[1::500]:
        pr = ref.project(ref.point(v))
        assert pr.kappa == pytest.approx(ref.curvature(v), abs=1e-9)
    # At the extreme points of the loop it bends the way it runs: clockwise, κ > 0.
    samples = ref.sample(4000)
    s_samples = np.linspace(0.0, ref.length, 4000, endpoint=False)
    for k in (np.argmax(samples[:, 0]), np.argmin(samples[:, 0]), np.argmax(samples[:, 1])):
        assert ref.curvature(s_samples[k]) > 1.0


# -- 3. tracked projection --------------------------------------------------------------------
@pytest.fixture(scope="module")
def tracked_run(ref):
    """A foot moving along the path at 0.5–1 m/s with d(t) = 0.02 sin(...) along n̂, 1 kHz, 2+ laps."""
    rng = np.random.default_rng(7)
    length, dt = ref.length, 1e-3
    t = np.arange(0.0, 4.0, dt)
    speed = 0.75 + 0.25 * np.sin(2 * np.pi * t / 1.3)
    sigma = length - 0.3 + np.concatenate([[0.0], np.cumsum(speed[:-1] * dt)])
    d_true = 0.02 * np.sin(2 * np.pi * t / 0.7 + 0.4)
    noise = rng.normal(0.0, 2e-6, (len(t), 2))
    feet, tracked, projected, ambiguous = [], [], [], []
    s_prev = sigma[0] % length
    for k in range(len(t)):
        tan = _numeric_tangent(ref, sigma[k])
        x = ref.point(sigma[k]) + d_true[k] * np.array([tan[1], -tan[0]]) + noise[k]
        tr = ref.track(x, s_prev)
        s_prev = tr.s
        feet.append(x)
        tracked.append(tr)
        projected.append(ref.project(x))
        ambiguous.append(ref.is_ambiguous(x))
    return dict(
        t=t,
        speed=speed,
        sigma=sigma,
        d_true=d_true,
        tracked=tracked,
        projected=projected,
        ambiguous=np.array(ambiguous),
        dt=dt,
    )


def test_track_equals_project_outside_ambiguity(tracked_run):
    amb = tracked_run["ambiguous"]
    assert np.mean(amb) < 0.1
    for tr, pr, a in zip(tracked_run["tracked"], tracked_run["projected"], amb):
        if not a:
            assert np.linalg.norm(tr.point - pr.point) < 1e-7


def test_track_sigma_is_continuous_across_the_seam(ref, tracked_run):
    length = ref.length
    s = np.array([tr.s for tr in tracked_run["tracked"]])
    assert (tracked_run["sigma"][-1] - tracked_run["sigma"][0]) / length > 2.0
    raw_step = np.diff(s)
    seams = np.flatnonzero(raw_step < -0.5 * length)
    assert len(seams) >= 2  # σ wrapped from ≈ L to ≈ 0 at least twice
    step = _wrap(raw_step, length)
    expected = tracked_run["speed"][1:] * tracked_run["dt"]
    assert np.all(np.abs(step) <= 0.01 + 1e-15)  # max_step
    assert np.all(np.abs(step - expected) < 0.25 * expected)
    assert np.all(np.abs(_wrap(s - tracked_run["sigma"], length)) < 1e-3)
    for k in seams:
        assert s[k] > length - 0.002 and s[k + 1] < 0.002
        assert abs(step[k] - expected[k]) < 0.05 * expected[k]
        ph0, ph1 = tracked_run["tracked"][k].phase, tracked_run["tracked"][k + 1].phase
        assert ph0 > 0.9 and ph1 < 0.1 and (ph1 - ph0) % 1.0 < 0.05  # phase wraps 1 → 0 in one small step


def test_track_d_and_tangent_are_continuous(ref, tracked_run):
    tr = tracked_run["tracked"]
    d = np.array([p.d for p in tr])
    t = np.array([p.t for p in tr])
    d_true = tracked_run["d_true"]
    assert np.max(np.abs(d - d_true)) < 1e-4
    clear = np.abs(d_true) > 1e-4
    assert np.all(np.sign(d[clear]) == np.sign(d_true[clear]))  # no sign flips
    assert np.max(np.abs(np.diff(d))) < 5e-4
    dt_step = np.linalg.norm(np.diff(t, axis=0), axis=1)
    assert np.max(dt_step) < 0.1  # ≤ κ_max Δσ ≈ 50 · 1e-3
    # |Δt̂| ≈ |κ| |Δσ|: t̂ turns only as fast as the path does, with no flip anywhere.
    s = np.array([p.s for p in tr])
    kappa = np.abs(np.array([p.kappa for p in tr]))
    turn = np.maximum(kappa[1:], kappa[:-1]) * np.abs(_wrap(np.diff(s), ref.length))
    assert np.all(dt_step <= 1.1 * turn + 1e-6)
    seams = np.flatnonzero(np.diff(s) < -0.5 * ref.length)
    assert len(seams) >= 2
    for k in seams:
        assert dt_step[k] <= 1.1 * turn[k] + 1e-6
        assert abs(d[k + 1] - d[k]) < 5e-4 and np.sign(d[k + 1]) == np.sign(d[k])


# -- 4. the raw path's ambiguity at the forward tip ----------------------------------------------
def test_raw_path_global_projection_jumps_at_the_forward_tip(raw):
    length = raw.length
    s, p, i, j, dist = _tip_pairs(raw)
    assert len(i) > 0
    # The pairs are early stance against late swing.
    ph_i = np.array([raw.gait_phase(v) for v in s[i]])
    ph_j = np.array([raw.gait_phase(v) for v in s[j]])
    assert np.all(ph_i < 0.15) and np.all(ph_j > 0.85)
    k = int(np.argmin(dist[i, j]))
    a, b = p[i[k]], p[j[k]]
    assert np.linalg.norm(a - b) < 0.005
    # Walk the foot from one stretch to the other in steps of a few micrometres.
    walk = a + np.linspace(0.0, 1.0, 401)[:, None] * (b - a)
    sig = np.array([raw.project(x).s for x in walk])
    jumps = np.abs(_wrap(np.diff(sig), length))
    m = int(np.argmax(jumps))
    assert jumps[m] > 0.1
    assert np.linalg.norm(walk[m + 1] - walk[m]) < 2e-5
    assert raw.is_ambiguous(walk[m]) and raw.is_ambiguous(walk[m + 1])


def test_raw_path_track_is_continuous_along_the_swing_stretch(raw):
    length = raw.length
    s, p, i, j, _ = _tip_pairs(raw)
    swing = s[j]  # late-swing samples lying within 5 mm of early stance
    sig = np.arange(swing.min() - 0.03, swing.max() + 0.02, 1e-3)  # ends before the heel-strike cusp
    assert raw.gait_phase(sig[-1]) < 0.95
    # Offset 0.3 mm towards the stance stretch: the global nearest point is then on stance.
    tan = _numeric_tangent(raw, swing[0])
    side = np.sign(np.dot(np.array([tan[1], -tan[0]]), p[i[0]] - p[j[0]]))
    s_prev = sig[0]
    tracked, projected = [], []
    for v in sig:
        tan = _numeric_tangent(raw, v)
        x = raw.point(v) + side * 3e-4 * np.array([tan[1], -tan[0]])
        tr = raw.track(x, s_prev)
        s_prev = tr.s
        tracked.append(tr.s)
        projected.append(raw.project(x).s)
    tracked, projected = np.array(tracked), np.array(projected)
    assert np.max(np.abs(_wrap(tracked - sig, length))) < 1e-6
    assert np.max(np.abs(_wrap(np.diff(tracked), length) - 1e-3)) < 1e-5
    off = np.abs(_wrap(projected - sig, length)) > 0.05
    assert np.any(off)  # the global projection left the swing stretch; track did not


def test_raw_path_project_is_global_on_the_swing_stretch(raw):
    checked = 0
    for v in np.arange(1.38, 1.50, 1e-3):
        x = raw.point(v)  # exactly on the path: the true distance is 0
        pr = raw.project(x)
        # Outside is_ambiguous, project must be the global closest point (and equal track).
        assert np.linalg.norm(x - pr.point) < 1e-7 or raw.is_ambiguous(x), v
        assert np.linalg.norm(raw.track(x, v).point - pr.point) < 1e-7 or raw.is_ambiguous(x), v
        checked += not raw.is_ambiguous(x)
    assert checked >= 20, "most of this stretch is unambiguous: the check must cover it"


# -- 5. ḋ = v_n -------------------------------------------------------------------------------
def test_d_dot_equals_normal_velocity(ref):
    h = 1e-5

    def foot(t: float) -> np.ndarray:
        return ref.point(0.2 + 0.8 * t) + np.array([0.006 * math.sin(7 * t), 0.008 * math.cos(11 * t + 0.3)])

    checked = 0
    for t in np.linspace(0.0, 1.6, 161):
        x = foot(t)
        if ref.is_ambiguous(x):
            continue
        pr = ref.project(x)
        d_dot = (ref.project(foot(t + h)).d - ref.project(foot(t - h)).d) / (2 * h)
        xdot = (foot(t + h) - foot(t - h)) / (2 * h)
        v_n = float(np.dot(pr.n, xdot))
        assert abs(d_dot - v_n) <= 1e-6 * np.linalg.norm(xdot), t
        checked += 1
    assert checked > 150


# -- 6. seam --------------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["ref", "raw"])
def test_seam_continuity(which, ref, raw):
    path = ref if which == "ref" else raw
    length = path.length
    assert np.array_equal(path.point(length), path.point(0.0))
    for eps in (1e-4, 1e-6, 1e-9):
        assert np.linalg.norm(path.point(length - eps) - path.point(0.0)) < 1.01 * eps + 1e-12
        assert np.linalg.norm(path.point(eps) - path.point(0.0)) < 1.01 * eps + 1e-12
        assert np.linalg.norm(path.point(-eps) - path.point(length - eps)) < 1e-12
    t_end = path.project(path.point(length - 1e-7)).t
    t_start = path.project(path.point(1e-7)).t
    if which == "ref":
        assert np.linalg.norm(t_end - t_start) < 1e-4
        assert np.linalg.norm(_numeric_tangent(path, 1e-5) - _numeric_tangent(path, length - 1e-5)) < 1e-3
    assert path.gait_phase(0.0) == pytest.approx(0.0, abs=1e-12)
    assert path.gait_phase(length - 1e-6) > 0.999
    assert path.gait_phase(1e-6) < 0.001
    phase = np.array([path.gait_phase(v) for v in np.linspace(0.0, length, 5000, endpoint=False)])
    assert np.all(np.diff(phase) > 0.0)  # gait phase increases along σ
    for ph in (0.1, 0.5, 0.9):
        assert path.gait_phase(path.s_at_phase(ph)) == pytest.approx(ph, abs=5e-3)


# -- 7. regularized reference ---------------------------------------------------------------------
def _min_knee_deg(path: GaitPath, n: int = 10000) -> float:
    _, p = _dense(path, n)
    return math.degrees(float(np.min(kinematics.inverse_kinematics(path.l1, path.l2, p)[:, 1])))


def _max_abs_curvature(path: GaitPath, n: int = 10000) -> float:
    return max(abs(path.curvature(v)) for v in np.linspace(0.0, path.length, n, endpoint=False))


@pytest.mark.parametrize("convention", CONVENTIONS)
@pytest.mark.parametrize("group", SPEED_GROUPS)
def test_regularized_reference_is_usable(group, convention):
    path = _normative(speed_group=group, thigh_convention=convention)
    assert _max_abs_curvature(path) <= 50.0
    assert _min_knee_deg(path) >= 10.0 - 0.2
    assert not segments_cross(path.sample(2000))
    speeds = np.array([path.project(path.point(v)).speed for v in np.linspace(0.0, path.length, 2000, endpoint=False)])
    assert np.max(np.abs(speeds - 1.0)) < 1e-3
    rep = path.report
    assert rep is not None
    values = [float(getattr(rep, f)) for f in rep.__dataclass_fields__]
    assert all(math.isfinite(v) for v in values)
    assert 0.0 < rep.max_deviation_from_raw < 0.08
    assert math.degrees(rep.min_knee) >= 10.0 - 0.2
    assert rep.min_reach_margin > 0.0 and rep.min_branch_gap > 0.005
    assert np.max(np.linalg.norm(path.sample(2000), axis=1)) < L1 + L2


def test_raw_free_path_is_not_usable(raw):
    assert raw.report is None
    assert _max_abs_curvature(raw) > 500.0
    assert _min_knee_deg(raw) < 6.0
    speeds = np.array([raw.project(raw.point(v)).speed for v in np.linspace(0.0, raw.length, 2000, endpoint=False)])
    assert np.max(np.abs(speeds - 1.0)) > 1e-3  # not even arc length near the heel-strike cusp


@pytest.mark.parametrize(("q_deg", "d_mm"), [((170.0, 25.0), 15.6), ((180.0, 25.0), 19.5), ((180.0, 35.0), 39.8)])
def test_raw_free_start_distances(raw, q_deg, d_mm):
    foot = kinematics.foot_position(L1, L2, np.radians(q_deg))
    pr = raw.project(foot)
    assert pr.d * 1000.0 == pytest.approx(d_mm, abs=0.2)  # inside the loop (d > 0)


# -- 8. patient lengths ---------------------------------------------------------------------------
def test_path_follows_the_patients_lengths(ref):
    other = _normative(l1=0.45, l2=0.40)
    assert (other.l1, other.l2) == (0.45, 0.40)
    assert _hausdorff(other, ref, 1000) > 0.01
    assert abs(other.length - ref.length) > 0.01
    assert np.max(np.linalg.norm(other.sample(4000), axis=1)) < 0.45 + 0.40
    assert _min_knee_deg(other) >= 10.0 - 0.2


# -- 9. user CSVs ---------------------------------------------------------------------------------
def test_angles_csv_builds_the_normative_path(tmp_path, ref):
    f = _write_csv(tmp_path, "angles.csv", ANGLE_HEADER, _free_angle_rows())
    path = GaitPath.from_csv(f)
    assert _hausdorff(path, ref) < 0.005
    assert path.report is not None and str(f) in path.source


def test_points_csv_builds_a_path(tmp_path, ref):
    f = _write_csv(tmp_path, "points.csv", POINT_HEADER, ref.sample(400).tolist())
    path = GaitPath.from_csv(f)
    assert path.length == pytest.approx(ref.length, abs=0.01)
    assert _hausdorff(path, ref) < 0.005
    assert not segments_cross(path.sample(2000))
    assert abs(path.gait_phase(0.0)) < 1e-9 and np.linalg.norm(path.point(0.0) - ref.point(0.0)) < 0.005


def _bad_angle_files() -> dict[str, tuple[list[str], list, str]]:
    rows = _free_angle_rows()
    non_numeric = [list(r) for r in rows]
    non_numeric[5][1] = "abc"
    nan = [list(r) for r in rows]
    nan[7][2] = "nan"
    decreasing = [list(r) for r in rows]
    decreasing[5], decreasing[6] = decreasing[6], decreasing[5]
    not_closed = [list(r) for r in rows]
    not_closed[-1][2] = not_closed[0][2] + 20.0
    return {
        "missing column": (ANGLE_HEADER[:2], [r[:2] for r in rows], "expected columns"),
        "non-numeric": (ANGLE_HEADER, non_numeric, "'hip_flexion_deg' must be a number, got 'abc'"),
        "nan": (ANGLE_HEADER, nan, "'knee_flexion_deg' must be finite"),
        "too few rows": (ANGLE_HEADER, rows[:5], "at least 8"),
        "decreasing pct": (ANGLE_HEADER, decreasing, "strictly increasing"),
        "angles not closed": (ANGLE_HEADER, not_closed, "not a closed loop"),
    }


@pytest.mark.parametrize("case", list(_bad_angle_files()))
def test_malformed_angle_csv_raises_path_error(tmp_path, case):
    header, rows, message = _bad_angle_files()[case]
    f = _write_csv(tmp_path, "bad.csv", header, rows)
    with pytest.raises(PathError) as err:
        GaitPath.from_csv(f)
    assert message in str(err.value)
    assert "bad.csv" in str(err.value)


def test_non_numeric_cell_names_its_line(tmp_path):
    rows = _free_angle_rows()
    rows[5][1] = "abc"
    f = _write_csv(tmp_path, "bad.csv", ANGLE_HEADER, rows)
    with pytest.raises(PathError, match="line 7"):  # header is line 1, rows[5] is line 7
        GaitPath.from_csv(f)


def test_points_csv_not_closed(tmp_path, ref):
    f = _write_csv(tmp_path, "open.csv", POINT_HEADER, ref.sample(400)[:300].tolist())
    with pytest.raises(PathError, match="not a closed loop"):
        GaitPath.from_csv(f)


def test_points_csv_out_of_reach(tmp_path, ref):
    f = _write_csv(tmp_path, "far.csv", POINT_HEADER, (1.2 * ref.sample(400)).tolist())
    with pytest.raises(PathError, match="out of reach"):
        GaitPath.from_csv(f)
    f = _write_csv(tmp_path, "near.csv", POINT_HEADER, ref.sample(400).tolist())
    with pytest.raises(PathError, match="out of reach"):  # in reach of 0.899 m, not of 0.75 m
        GaitPath.from_csv(f, l1=0.40, l2=0.35)


def test_empty_missing_and_non_utf8_files(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(PathError, match="empty"):
        GaitPath.from_csv(empty)
    with pytest.raises(PathError, match="no such file"):
        GaitPath.from_csv(tmp_path / "does_not_exist.csv")
    latin = tmp_path / "latin1.csv"
    lines = [f"{r[0]},{r[1]},{r[2]},é" for r in _free_angle_rows()]
    text = "\n".join(["cycle_pct,hip_flexion_deg,knee_flexion_deg,note", *lines])
    latin.write_bytes(text.encode("latin-1"))
    with pytest.raises(PathError, match="UTF-8"):
        GaitPath.from_csv(latin)


def test_header_only_file_reports_too_few_rows(tmp_path):
    f = _write_csv(tmp_path, "header_only.csv", ANGLE_HEADER, [])
    with pytest.raises(PathError, match="0 data rows"):
        GaitPath.from_csv(f)


def test_utf8_file_with_byte_order_mark_is_read(tmp_path, ref):
    f = tmp_path / "bom.csv"
    lines = [",".join(ANGLE_HEADER)] + [",".join(map(str, r)) for r in _free_angle_rows()]
    f.write_text("\n".join(lines) + "\n", encoding="utf-8-sig")
    assert _hausdorff(GaitPath.from_csv(f), ref) < 0.005


@pytest.mark.parametrize("name", ["l1", "l2"])
@pytest.mark.parametrize("value", [0.0, float("nan"), -0.4])
def test_invalid_lengths_raise(tmp_path, name, value):
    kw = {name: value}
    with pytest.raises(InvalidParameter, match=name):
        GaitPath.normative(**kw)
    f = _write_csv(tmp_path, "angles.csv", ANGLE_HEADER, _free_angle_rows())
    with pytest.raises(InvalidParameter, match=name):
        GaitPath.from_csv(f, **kw)


# -- 5. where tracking starts in an ambiguity zone ------------------------------------------------
def test_the_seed_takes_the_stretch_the_foot_moves_forward_on_at_the_forward_tip(raw):
    """Between early stance and late swing at the raw path's forward tip (0–3 mm apart), the global closest point
    is either stretch by a hair; a seed (an Arm, a reset) takes the one along which the foot moves, v·t̂ > 0."""
    s, p, i, j, dist = _tip_pairs(raw)
    k = int(np.argmin(dist[i, j]))
    middle = 0.5 * (p[i[k]] + p[j[k]])
    assert raw.is_ambiguous(middle)
    stance, swing = raw.track(middle, s[i[k]]), raw.track(middle, s[j[k]])
    assert raw.gait_phase(stance.s) < 0.15 and raw.gait_phase(swing.s) > 0.85
    assert float(stance.t @ swing.t) < 0.0, "the two stretches run opposite ways"
    for along, want in ((swing.t, swing), (stance.t, stance)):
        got = raw.seed(middle, 0.3 * along)
        assert abs(_wrap(got.s - want.s, raw.length)) < 1e-3, (raw.gait_phase(got.s), raw.gait_phase(want.s))
    # At rest, or where the path is not ambiguous, the seed is the global closest point.
    assert raw.seed(middle, np.zeros(2)).s == raw.project(middle).s
    clear = raw.point(0.4 * raw.length)
    assert not raw.is_ambiguous(clear)
    assert raw.seed(clear, 0.3 * raw.project(clear).t).s == raw.project(clear).s


def test_start_phase_seeds_from_the_joint_rates(raw):
    """``control.law.start_phase`` with q̇: the foot's velocity J q̇ picks the stretch (the loop passes the last q̇
    estimate on the tick after an Arm or a reset)."""
    s, p, i, j, dist = _tip_pairs(raw)
    k = int(np.argmin(dist[i, j]))
    middle = 0.5 * (p[i[k]] + p[j[k]])
    q = kinematics.inverse_kinematics(raw.l1, raw.l2, middle)
    swing = raw.track(middle, s[j[k]])
    qd = np.linalg.solve(kinematics.jacobian(raw.l1, raw.l2, q), 0.3 * swing.t)
    s0, track = start_phase(raw, q, None, qd)
    assert not track and abs(_wrap(s0 - swing.s, raw.length)) < 1e-3
