"""The touch-up of a measured layer (`shotsim touchup`, docs/calibrate.md "Touch-up"): a second pass over the thin
patches only.

1. Target per face: the Goal's minimum (its `min_cm >=` rule) plus TARGET_MARGIN_M; raised in steps of
   TARGET_STEP_M up to its mean rule's value while the predicted mean misses that rule.
2. Deficit map: target minus measured where positive (unmeasured faces: none).
3. Patches: the cells of PATCH_CELL_M of the unrolled wall (planner.layer_cells' chart) whose mean deficit
   exceeds MIN_DEFICIT_M, joined by 4-neighbour connectivity.
4. Passes: a patch longer along the tunnel than PASS_Y_MAX_M is cut across the tunnel into equal pieces no
   longer than that (`pieces`), one pass each with its own car position, so that the robot reaches all of it
   from there (the car stands behind each pass's centre). Each pass: horizontal rows ROW_M apart over its
   piece, an inset inside the patch's edges (the spray's footprint reaches beyond the TCP; none at a cut, where
   the neighbouring pass's rows go on), the TCP on the wall (the scene's chart), the attack axis along the inward
   normal smoothed over AXIS_SMOOTH_M (the relief's bumps would turn the wrist and slow the robot), the pump
   flowing continuously at `flow_lps`. The inset is the first of INSETS_M whose overspray (the pass's deposit
   outside its patch, a share of all it deposits) is at most OVERSPRAY_MAX, else the last: a larger inset
   leaves the patch's edge thinner (the per-m² rules judge it) and wastes less concrete.
5. Speed: the layer a pass adds is linear in 1 / speed (its rebound on concrete reads the measured layer); each
   pass's speed puts its piece's missing volume in place on the patch's faces, within SPEED_RANGE_MPS (a piece
   that needs more is passed several times). Flow: the layer is linear in the pump's flow too. A deficit so
   shallow that a pass at the top speed still lays more than it asks for would be over-filled; then the whole
   touch-up's flow (one pump set-point for every pass: the plan records one) is turned down until the fastest
   pass runs at the top speed, to at most FLOW_MIN_SHARE of the flow asked for (the pump's range), and the
   passes are sized again at that flow (their predicted layers scaled: the rasters are not predicted again).
6. Predicted after: measured + the passes' deposit (shotsim.calibrate's layered model), judged by the Goal's
   mean and per-m² minimum and maximum; the concrete pumped against the missing volume plus its predicted
   rebound (over 1 - R, R the rebound at a perpendicular attack over the measured layer) and plus the
   efficiency's loss too (over the model's deposited share e (1 - R)).
7. Robot, pose by pose (`robot_check`): every pass's TCP poses reachable and collision-free
   (planner.reach.reachable_mask with planner.collision), the car centred behind the patch as the default cell
   places it. The passes joined into one plan through the planner's joint-path search: planner.touchup_plan.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from shotsim.errors import InputError
from shotsim.goal import judged_wall

TARGET_MARGIN_M = 0.003
TARGET_STEP_M = 0.005
MIN_DEFICIT_M = 0.001
PATCH_CELL_M = 0.25
ROW_M = 0.15
POINT_M = 0.05
AXIS_SMOOTH_M = 0.3
INSETS_M = (0.08, 0.12, 0.16, 0.2, 0.25)
PASS_Y_MAX_M = 2.0
OVERSPRAY_MAX = 0.01
SPEED_RANGE_MPS = (0.05, 1.0)
FLOW_MIN_SHARE = 0.25            # the lowest pump flow a touch-up turns down to, a share of the flow asked for
UNIT_SPEED_MPS = 0.3
DT_S = 0.2


class TouchupError(InputError):
    """A touch-up that cannot be planned (one line): no requirement to meet, or one no touch-up can meet."""


class Pass(NamedTuple):
    """One patch's pass: patch (index), faces (k,) int the patch's faces, tcp, axis (n, 3) m / unit the TCP
    polyline and attack axis, speed_mps, repeats (passes over it), volume_m3 pumped, y_m, s_m (lo, hi) of the
    patch, missing_m3 (its deficit volume)."""
    patch: int
    faces: np.ndarray
    tcp: np.ndarray
    axis: np.ndarray
    speed_mps: float
    repeats: int
    volume_m3: float
    y_m: tuple
    s_m: tuple
    missing_m3: float


def min_rule_cm(goal) -> tuple:
    """(minimum cm, mean cm or None) of a Goal's `min_cm >=` and `mean_cm >=` rules; TouchupError without a min."""
    lo = goal.rule("min_cm", ">=")
    mean = goal.rule("mean_cm", ">=") or goal.rule("mean_cm", "within")
    if lo is None:
        raise TouchupError(f"the requirement {goal.describe()} has no minimum (min_cm >= ...) for a touch-up to fill")
    return float(lo.value), None if mean is None else float(mean.value - (mean.tol if mean.op == "within" else 0.0))


def patches(scene, deficit_m, *, cell_m: float = PATCH_CELL_M, min_deficit_m: float = MIN_DEFICIT_M) -> list:
    """Connected thin patches of a deficit map (nf,) m: a list of face index arrays (step 3)."""
    from scipy import ndimage

    from planner.layer_cells import face_chart

    ch = face_chart(scene.face_centroids, scene.axis_xz)
    a = scene.face_areas
    i = np.floor((ch.s - ch.s.min()) / cell_m).astype(int)
    j = np.floor((ch.y - ch.y.min()) / cell_m).astype(int)
    shape = (i.max() + 1, j.max() + 1)
    num, den = np.zeros(shape), np.zeros(shape)
    np.add.at(num, (i, j), a * deficit_m)
    np.add.at(den, (i, j), a)
    thin = num / np.maximum(den, 1e-12) > min_deficit_m
    lab, n = ndimage.label(thin)
    face_lab = lab[i, j]
    return [np.flatnonzero((face_lab == k) & (deficit_m > 0)) for k in range(1, n + 1)]


def _wall_points(scene, theta, y):
    """Wall points (n, 3) and inward normals (n, 3) at chart coordinates (nearest chart sample's r and normal)."""
    k = np.clip(np.rint((theta - scene.chart_theta0) / scene.chart_dtheta).astype(int), 0, scene.chart_r.shape[0] - 1)
    j = np.clip(np.rint((y - scene.chart_y0) / scene.chart_dy).astype(int), 0, scene.chart_r.shape[1] - 1)
    r = scene.chart_r[k, j].astype(np.float64)
    n = scene.chart_normal_in[k, j].astype(np.float64)
    return scene.chart_point(theta, y, r), n / np.linalg.norm(n, axis=1, keepdims=True)


def pieces(y_m, max_m: float = PASS_Y_MAX_M) -> list:
    """A patch's faces cut across the tunnel (step 4): [(index array into y_m, (cut_lo, cut_hi))] of the equal
    pieces no longer than max_m (m) along the tunnel that its faces' y (nf_patch,) m span, in +y order; cut_lo,
    cut_hi: the y (m) of the cut a piece starts or ends at, None at the patch's own edge."""
    lo, hi = float(np.min(y_m)), float(np.max(y_m))
    n = max(int(np.ceil((hi - lo) / max_m - 1e-9)), 1)
    edges = np.linspace(lo, hi, n + 1)
    k = np.clip(np.searchsorted(edges, y_m, side="right") - 1, 0, n - 1)
    return [(np.flatnonzero(k == i), (None if i == 0 else float(edges[i]), None if i == n - 1 else float(edges[i + 1])))
            for i in range(n) if np.any(k == i)]


def pass_path(scene, faces, inset_m: float = INSETS_M[0], cuts: tuple = (None, None)) -> tuple:
    """(tcp (n, 3), axis (n, 3), s range, y range) of a patch's raster (step 4): rows of constant arc s ROW_M apart,
    inset_m (m) inside the patch's arc extent, each row over the y extent of the patch's faces within ROW_M / 2 of
    it (inset_m inside it, except at a cut: cuts (y_lo, y_hi) m or None, the row then runs to the cut),
    alternating in direction."""
    from planner.layer_cells import face_chart

    ch = face_chart(scene.face_centroids, scene.axis_xz)
    s, y = ch.s[faces], ch.y[faces]
    s_lo, s_hi = s.min() + inset_m, s.max() - inset_m
    n_rows = max(int(np.ceil((s_hi - s_lo) / ROW_M)), 1)
    rows = np.linspace(s_lo, s_hi, n_rows + 1) if s_hi > s_lo else np.array([0.5 * (s.min() + s.max())])
    order = np.argsort(ch.s)
    y_min, y_max = scene.y_range[0] + 0.05, scene.y_range[1] - 0.05
    pts_s, pts_y = [], []
    for r, sv in enumerate(rows):
        band = np.abs(s - sv) <= 0.5 * ROW_M
        if not band.any():
            continue
        lo = max(y[band].min() + inset_m, y_min) if cuts[0] is None else max(cuts[0], y_min)
        hi = min(y[band].max() - inset_m, y_max) if cuts[1] is None else min(cuts[1], y_max)
        if hi <= lo:                       # a row shorter than its insets: POINT_M about its middle
            mid = float(np.clip(0.5 * (y[band].min() + y[band].max()), y_min, y_max))
            lo, hi = max(mid - 0.5 * POINT_M, y_min), min(mid + 0.5 * POINT_M, y_max)
        ys = np.linspace(lo, hi, max(int(np.ceil((hi - lo) / POINT_M)) + 1, 2))
        pts_s.append(np.full(ys.shape, sv))
        pts_y.append(ys if len(pts_y) % 2 == 0 else ys[::-1])
    ps, py = np.concatenate(pts_s), np.concatenate(pts_y)
    theta = np.interp(ps, ch.s[order], ch.theta[order])
    tcp, n_in = _wall_points(scene, theta, py)
    return tcp, -smooth_axes(tcp, n_in), (float(s.min()), float(s.max())), (float(y.min()), float(y.max()))


def smooth_axes(points, normals, radius_m: float = AXIS_SMOOTH_M) -> np.ndarray:
    """(n, 3) unit: each normal (n, 3) averaged with a Gaussian weight (sigma radius_m / 2, m) over the points
    (n, 3) m within radius_m of its point: the relief's small bumps do not turn the tool."""
    d2 = np.sum((points[:, None, :] - points[None, :, :]) ** 2, axis=-1)
    w = np.where(d2 <= radius_m ** 2, np.exp(-2.0 * d2 / radius_m ** 2), 0.0)
    m = w @ normals
    return m / np.linalg.norm(m, axis=1, keepdims=True)


def _steps(tcp, axis, speed: float, flow_lps: float, repeats: int = 1):
    """shotsim.executed.ExecutedSteps of a polyline run `repeats` times at speed (m/s), the pump flowing."""
    from shotsim.executed import executed_steps, planned_log

    if repeats > 1:
        idx = np.concatenate([np.arange(len(tcp)) if r % 2 == 0 else np.arange(len(tcp))[::-1] for r in range(repeats)])
        tcp, axis = tcp[idx], axis[idx]
    t, p, a, s = planned_log(tcp, axis, speed=speed)
    return executed_steps(t, p, a, s, dt=DT_S, period=1.0, duty=1.0, flow_high=flow_lps)


def face_rebound(scene, params, layer_m) -> np.ndarray:
    """(nf,) the rebound share of a perpendicular attack (beta = 0) on each face over a layer (nf,) m: the zone
    term plus the rebound on concrete (shotsim.model's formula)."""
    p = {k: float(np.asarray(getattr(params, k))) for k in ("rebound_base", "rebound_zone", "rebound_concrete")}
    zf = (0.5 * -scene.face_normals_in[:, 2] + 0.5) ** 2
    r = np.clip(p["rebound_base"] + p["rebound_zone"] * zf, 0.0, 1.0)
    return np.clip(r + p["rebound_concrete"] * (1.0 - np.exp(-np.maximum(layer_m, 0.0) / 0.002)), 0.0, 1.0)


def judge(scene, layer_m, goal, mask) -> dict:
    """A layer (nf,) m judged by the Goal over mask (planner.compliance.compliance, the one evaluator): {mean_cm,
    min_m2_cm, max_m2_cm (1 m² cell means), rules: {rule: bool}, passes}."""
    from planner.compliance import compliance
    from planner.layer_cells import face_chart

    min_rule_cm(goal)                                   # a touch-up needs a minimum
    rep = compliance(goal, np.where(mask, layer_m, np.nan), scene.faces, scene.face_areas,
                     face_chart(scene.face_centroids, scene.axis_xz), judged=mask)
    st = rep["stats"]
    return {"mean_cm": st["mean_cm"], "min_m2_cm": st["m2_min_cm"], "max_m2_cm": st["m2_max_cm"],
            "rules": {r["rule"]: r["pass"] for r in rep["rules"]}, "passes": rep["passes"]}


def plan_passes(sim, measured_m, target_m, mask, params, *, flow_lps: float, flow_min_lps: float | None = None) -> tuple:
    """(passes [Pass], added (nf,) m mesh order, the flow L/s they are sized for) for a target (nf,) m over the
    measured layer (nf,) m with the pump at flow_lps (steps 2-5), turned down to flow_min_lps (None: never) where
    the fastest pass would ask for more than the top of SPEED_RANGE_MPS. The rasters' layers are predicted once
    at flow_lps: a layer is linear in the flow, so a lower flow scales them."""
    deficit, areas = _deficit(target_m, measured_m, mask), sim.scene.face_areas
    rasters = _rasters(sim, measured_m, params, deficit, flow_lps)
    passes, added, fastest = _sized(rasters, deficit, areas, flow_lps, 1.0)
    top = SPEED_RANGE_MPS[1]
    if flow_min_lps is not None and fastest > top * (1.0 + 1e-9) and flow_lps > flow_min_lps:
        flow = max(float(flow_min_lps), flow_lps * top / fastest)
        passes, added, _ = _sized(rasters, deficit, areas, flow, flow / flow_lps)
        flow_lps = flow
    return passes, added, float(flow_lps)


def _deficit(target_m, measured_m, mask):
    """(nf,) m target minus measured where positive, on the masked, measured faces (step 2)."""
    return np.where(mask & np.isfinite(measured_m), np.maximum(target_m - np.nan_to_num(measured_m), 0.0), 0.0)


def _rasters(sim, measured_m, params, deficit, flow_lps) -> list:
    """Per piece of each patch (steps 3-4): (patch, faces, inside (nf,) bool, tcp, axis, unit (nf,) m its layer at
    UNIT_SPEED_MPS and flow_lps, y range, s range), the inset chosen by overspray."""
    from planner.layer_cells import face_chart
    from shotsim.calibrate import predict_layer

    scene = sim.scene
    layer0 = np.nan_to_num(measured_m)
    y_all = face_chart(scene.face_centroids, scene.axis_xz).y
    out = []
    for k, patch in enumerate(patches(scene, deficit)):
        inside = np.zeros(scene.n_faces, bool)
        inside[patch] = True
        for sel, cuts in pieces(y_all[patch], PASS_Y_MAX_M):
            faces = patch[sel]
            for inset in INSETS_M:
                tcp, axis, s_rng, y_rng = pass_path(scene, faces, inset, cuts)
                unit = predict_layer(sim, _steps(tcp, axis, UNIT_SPEED_MPS, flow_lps), params, layer0)
                dep = unit * scene.face_areas
                if np.sum(dep[~inside]) <= OVERSPRAY_MAX * np.sum(dep):
                    break
            out.append((k, faces, inside, tcp, axis, unit, y_rng, s_rng))
    return out


def _sized(rasters, deficit, areas, flow_lps, scale) -> tuple:
    """(passes, added (nf,) m, the fastest speed a pass asked for m/s) of the rasters at flow_lps, their layers
    scaled by scale (flow_lps over the flow they were predicted at; step 5)."""
    out, added, fastest = [], np.zeros(len(areas)), 0.0
    for k, faces, inside, tcp, axis, unit, y_rng, s_rng in rasters:
        p, wanted = _speed_pass(k, faces, inside, tcp, axis, unit * scale, deficit, areas, flow_lps, y_rng, s_rng)
        if p is not None:
            out.append(p)
            added += unit * scale * (UNIT_SPEED_MPS / p.speed_mps) * p.repeats
            fastest = max(fastest, wanted)
    return out, added, fastest


def _speed_pass(k, faces, inside, tcp, axis, unit, deficit, areas, flow_lps, y_rng, s_rng):
    """(Pass, the speed it asked for m/s) of a piece's raster (step 5) from its layer at UNIT_SPEED_MPS, unit (nf,)
    m: the speed that puts the piece's missing volume in place on its patch's faces (inside (nf,) bool), capped to
    SPEED_RANGE_MPS; (None, 0) where it lays nothing on the piece."""
    if not np.any(unit[faces] > 1e-5):
        return None, 0.0
    factor = float(np.sum(deficit[faces] * areas[faces]) / max(np.sum(unit[inside] * areas[inside]), 1e-12))
    speed = wanted = UNIT_SPEED_MPS / max(factor, 1e-9)
    repeats = max(int(np.ceil(SPEED_RANGE_MPS[0] / speed - 1e-9)), 1)
    speed = min(speed * repeats, SPEED_RANGE_MPS[1])
    length = float(np.sum(np.linalg.norm(np.diff(tcp, axis=0), axis=1)))
    return Pass(k, faces, tcp, axis, float(speed), repeats, flow_lps * 1e-3 * repeats * length / speed,
                y_rng, s_rng, float(np.sum(deficit[faces] * areas[faces]))), float(wanted)


def touchup(sim, measured_m, goal, params, *, mask=None, flow_lps: float = 4.0,
            flow_min_lps: float | None = None) -> dict:
    """Plan the touch-up of a measured layer (nf,) m mesh order (NaN: unmeasured) on sim's scene to meet goal
    (steps 1-6) with the pump at flow_lps L/s, turned down to flow_min_lps (default FLOW_MIN_SHARE x flow_lps;
    flow_lps: never) for deficits too shallow for the top speed (step 5). Returns {passes, flow_lps (the flow
    the passes are sized for), target_m, predicted_m, before, after (judge), added_m3 (pumped), missing_m3,
    missing_over_rebound_m3 (the missing volume over 1 - R of each face: plus its predicted rebound),
    missing_with_rebound_m3 (over the model's deposited share e (1 - R): the efficiency's loss too),
    in_place_m3}. TouchupError when the goal has no minimum, or when the predicted
    layer still fails it at the highest target. mask: the faces judged (default: shotsim.goal.judged_wall, the
    wall above the floor band, with a measured value)."""
    scene = sim.scene
    wall = judged_wall(scene.face_centroids[:, 2], scene.ground_z)      # the requirement's faces
    mask = wall & np.isfinite(measured_m) if mask is None else mask & np.isfinite(measured_m)
    lo_cm, mean_cm = min_rule_cm(goal)
    before = judge(scene, measured_m, goal, mask)
    if before["passes"]:
        z = np.zeros(scene.n_faces)
        return {"passes": [], "flow_lps": float(flow_lps), "target_m": z, "predicted_m": np.nan_to_num(measured_m),
                "before": before,
                "after": before, "added_m3": 0.0, "missing_m3": 0.0, "missing_over_rebound_m3": 0.0,
                "missing_with_rebound_m3": 0.0, "in_place_m3": 0.0}
    level = lo_cm / 100 + TARGET_MARGIN_M
    top = max(level, (mean_cm or 0.0) / 100 + TARGET_MARGIN_M)
    floor = FLOW_MIN_SHARE * flow_lps if flow_min_lps is None else min(float(flow_min_lps), flow_lps)
    while True:
        target = np.full(scene.n_faces, level)
        passes, added, flow = plan_passes(sim, measured_m, target, mask, params, flow_lps=flow_lps,
                                          flow_min_lps=floor)
        after_m = np.nan_to_num(measured_m) + added
        after = judge(scene, np.where(mask, after_m, np.nan), goal, mask)
        if after["passes"] or level >= top - 1e-12:
            break
        level = min(level + TARGET_STEP_M, top)
    if not after["passes"]:
        raise TouchupError(f"no touch-up meets {goal.describe()}: the predicted layer after it has mean "
                           f"{after['mean_cm']:.2f} cm, per-m² minimum {after['min_m2_cm']:.2f} cm")
    a = scene.face_areas
    deficit = _deficit(target, measured_m, mask)
    r = face_rebound(scene, params, np.nan_to_num(measured_m))
    e = float(np.asarray(params.efficiency))
    missing = float(np.sum(deficit * a))
    return {"passes": passes, "flow_lps": flow, "target_m": target, "predicted_m": after_m, "before": before,
            "after": after,
            "added_m3": float(sum(p.volume_m3 for p in passes)), "missing_m3": missing,
            "missing_over_rebound_m3": float(np.sum(deficit * a / np.maximum(1.0 - r, 1e-3))),
            "missing_with_rebound_m3": float(np.sum(deficit * a / np.maximum(e * (1.0 - r), 1e-3))),
            "in_place_m3": float(np.sum(added * a))}


def frames(tcp, axis) -> np.ndarray:
    """(n, 4, 4) TCP poses: z the attack axis, x horizontal across it (y x z when z is not vertical)."""
    z = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    ref = np.where(np.abs(z[:, 1:2]) < 0.9, [[0.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])
    x = np.cross(ref, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    T = np.tile(np.eye(4), (len(z), 1, 1))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, np.cross(z, x), z, tcp
    return T


def robot_check(scene, passes, *, robot: str = "irb6700", collisions: bool = True) -> list:
    """Per pass (step 7): {patch, targets, reachable (share of its TCP poses with a collision-free IK solution),
    reachable_corrected (the same after the planner's roll and tilt correction of the others), car_y_m}, the car
    at the default cell's offset behind the patch centre."""
    import dataclasses
    import types

    from planner.cell import load_cell
    from planner.plan import collision_checker
    from planner.reach import correct_poses, reachable_mask
    from planner.robot import load_robot

    cell = load_cell(None, robot=robot)
    rob = load_robot(cell.robot)
    out = []
    for p in passes:
        car_y = cell.car_y + 0.5 * (p.y_m[0] + p.y_m[1])
        c = dataclasses.replace(cell, car_y=car_y)
        hit = collision_checker(rob, c, scene, car_y) if collisions else None
        col = None if hit is None else types.SimpleNamespace(in_collision=hit)
        T = frames(p.tcp, p.axis)
        ok = reachable_mask(rob, c, T, car_y=car_y, collision=col)
        fixed = np.zeros_like(ok)
        if not ok.all():                     # the planner's §3.4 correction (roll and tilt) of the others
            cor = correct_poses(rob, c, T[~ok], car_y=car_y)
            fixed[~ok] = cor.reachable & reachable_mask(rob, c, cor.W_T_tcp, car_y=car_y, collision=col)
        out.append({"patch": p.patch, "targets": int(len(ok)), "reachable": float(ok.mean()),
                    "reachable_corrected": float((ok | fixed).mean()), "car_y_m": car_y})
    return out
