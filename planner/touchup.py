"""The touch-up of a measured layer (`shotsim touchup`, docs/calibrate.md "Touch-up"): a second pass over the thin
patches only.

1. Target per face: the Goal's minimum (its `min_cm >=` rule) plus TARGET_MARGIN_M; raised in steps of
   TARGET_STEP_M up to its mean rule's value while the predicted mean misses that rule.
2. Deficit map: target minus measured where positive (unmeasured faces: none).
3. Patches: the cells of PATCH_CELL_M of the unrolled wall (planner.layer_cells' chart) whose mean deficit
   exceeds MIN_DEFICIT_M, joined by 4-neighbour connectivity.
4. Passes: a patch longer along the tunnel than PASS_Y_MAX_M is cut across the tunnel into equal pieces no
   longer than that (`pieces`), one pass each with its own car position, so that the robot reaches all of it
   from there (the car stands behind each pass's centre). Each pass: horizontal rows over its piece, an inset
   inside the patch's edges (the spray's footprint reaches beyond the TCP; none at a cut, where the
   neighbouring pass's rows go on), the TCP on the wall (the scene's chart), the attack axis along the inward
   normal smoothed over AXIS_SMOOTH_M (the relief's bumps would turn the wrist and slow the robot), the pump
   flowing continuously. The inset is the first of INSETS_M whose overspray (the pass's deposit outside its
   patch, a share of all it deposits) is at most OVERSPRAY_MAX, else the last: a larger inset leaves the
   patch's edge thinner (the per-m² rules judge it) and wastes less concrete. The rows are the densest of
   ROWS_M whose layer at the top speed and the lowest flow is at most the piece's mean deficit (a shallow
   deficit gets rows further apart, up to about the footprint's radius, rather than a layer it does not need).
5. Speed, following the deficit along the pass: the layer a pass adds is linear in its dwell (1 / speed; its
   rebound on concrete reads the measured layer) and in the pump's flow. Each raster's dwell is piecewise
   linear along it, knots at most HAT_M apart (`dwell_basis`: the layer of each knot's hat, one kernel call per
   HAT_GROUP intervals); the dwell of every knot of every pass is the solution of one linear programme
   (planner.touchup_lp): the least concrete pumped such that each patch gets its deficit volume, each thin
   cell its own while that wastes less than it fills, and the Goal's minimum, mean and maximum rules hold
   with a margin (the first of RULE_MARGINS_M whose predicted layer passes), each knot's speed within
   SPEED_RANGE_MPS (a raster that needs more is run several times, back and forth, up to REPEATS_MAX). Flow:
   one pump set-point for the whole touch-up (the plan records one), the highest of FLOW_SHARES of the flow
   asked for (down to FLOW_MIN_SHARE, the pump's range) whose programme costs within FLOW_TOL of the least: a
   shallow deficit that the top speed would over-fill gets a lower flow. Each pass's speeds (Pass.knots_mps,
   KNOT_SUB knots per dwell interval) become its section's speed knots in the plan.
6. Predicted after: measured + the passes' deposit as they run at their programmed speeds (`pass_steps`,
   shotsim.calibrate's layered model), judged by the Goal's mean and per-m² minimum and maximum; the concrete
   pumped against the missing volume plus its predicted rebound (over 1 - R, R the rebound at a perpendicular
   attack over the measured layer) and plus the efficiency's loss too (over the model's deposited share
   e (1 - R)).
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
ROWS_M = (0.225, 0.3)           # the raster's row spacings, densest first (the footprint's radius: 0.23 m)
POINT_M = 0.05
AXIS_SMOOTH_M = 0.3
INSETS_M = (0.08, 0.12, 0.16, 0.2, 0.25)
PASS_Y_MAX_M = 2.0
OVERSPRAY_MAX = 0.01
SPEED_RANGE_MPS = (0.05, 1.0)
FLOW_MIN_SHARE = 0.25            # the lowest pump flow a touch-up turns down to, a share of the flow asked for
UNIT_SPEED_MPS = 0.3
DT_S = 0.2
HAT_M = 0.3                      # the dwell knots' spacing along a raster (at most), m
HAT_GROUP = 32                   # dwell intervals deposited per kernel call
KNOT_SUB = 6                     # speed knots per dwell interval in the plan
REPEATS_MAX = 8                  # traversals of one raster at most
FLOW_SHARES = (1.0, 0.5, 0.25)   # the pump flows tried, shares of the flow asked for (down to the floor)
FLOW_TOL = 0.02                  # a higher flow is kept while it pumps at most this share more
RULE_MARGINS_M = (0.001, 0.002, 0.004)   # the margins over each rule's bound the programme tries, m


class TouchupError(InputError):
    """A touch-up that cannot be planned (one line): no requirement to meet, or one no touch-up can meet."""


class Pass(NamedTuple):
    """One patch's pass: patch (index), faces (k,) int the piece's faces, tcp, axis (n, 3) m / unit the TCP
    polyline and attack axis of one traversal, repeats (traversals, back and forth), volume_m3 pumped, y_m, s_m
    (lo, hi) of the piece, missing_m3 (its deficit volume), knots_mps (K,) m/s the programmed TCP speed at K
    points equally spaced along the whole pass (every traversal: `traversal`), the first at its start and the
    last at its end (planner.export.target_speeds' knots, times the plan's speed); speed_mps its top speed."""
    patch: int
    faces: np.ndarray
    tcp: np.ndarray
    axis: np.ndarray
    repeats: int
    volume_m3: float
    y_m: tuple
    s_m: tuple
    missing_m3: float
    knots_mps: np.ndarray

    @property
    def speed_mps(self) -> float:
        """The pass's top programmed speed, m/s."""
        return float(np.max(self.knots_mps))


def min_rule_cm(goal) -> tuple:
    """(minimum cm, mean cm or None) of a Goal's `min_cm >=` and `mean_cm >=` rules; TouchupError without a min."""
    lo = goal.rule("min_cm", ">=")
    mean = goal.rule("mean_cm", ">=") or goal.rule("mean_cm", "within")
    if lo is None:
        raise TouchupError(f"the requirement {goal.describe()} has no minimum (min_cm >= ...) for a touch-up to fill")
    return float(lo.value), None if mean is None else float(mean.value - (mean.tol if mean.op == "within" else 0.0))


def patch_cells(scene, deficit_m, *, cell_m: float = PATCH_CELL_M, min_deficit_m: float = MIN_DEFICIT_M) -> tuple:
    """The cells of cell_m (m) of the unrolled wall (planner.layer_cells' chart) for a deficit map (nf,) m
    (step 3): (cell (nf,) int each face's cell, flat index i * n_j + j; thin (n_i, n_j) bool the cells whose
    area-weighted mean deficit exceeds min_deficit_m)."""
    from planner.layer_cells import face_chart

    ch = face_chart(scene.face_centroids, scene.axis_xz)
    a = scene.face_areas
    i = np.floor((ch.s - ch.s.min()) / cell_m).astype(int)
    j = np.floor((ch.y - ch.y.min()) / cell_m).astype(int)
    shape = (i.max() + 1, j.max() + 1)
    num, den = np.zeros(shape), np.zeros(shape)
    np.add.at(num, (i, j), a * deficit_m)
    np.add.at(den, (i, j), a)
    return i * shape[1] + j, num / np.maximum(den, 1e-12) > min_deficit_m


def patches(scene, deficit_m, *, cell_m: float = PATCH_CELL_M, min_deficit_m: float = MIN_DEFICIT_M) -> list:
    """Connected thin patches of a deficit map (nf,) m: a list of face index arrays (step 3)."""
    from scipy import ndimage

    cell, thin = patch_cells(scene, deficit_m, cell_m=cell_m, min_deficit_m=min_deficit_m)
    lab, n = ndimage.label(thin)
    face_lab = lab.reshape(-1)[cell]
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


def pass_path(scene, faces, inset_m: float = INSETS_M[0], cuts: tuple = (None, None), row_m: float = ROWS_M[0]) -> tuple:
    """(tcp (n, 3), axis (n, 3), s range, y range) of a patch's raster (step 4): rows of constant arc s at most
    row_m (m) apart, inset_m (m) inside the patch's arc extent, each row over the y extent of the patch's faces
    within row_m / 2 of it (inset_m inside it, except at a cut: cuts (y_lo, y_hi) m or None, the row then runs to
    the cut), alternating in direction."""
    from planner.layer_cells import face_chart

    ch = face_chart(scene.face_centroids, scene.axis_xz)
    s, y = ch.s[faces], ch.y[faces]
    s_lo, s_hi = s.min() + inset_m, s.max() - inset_m
    n_rows = max(int(np.ceil((s_hi - s_lo) / row_m)), 1)
    rows = np.linspace(s_lo, s_hi, n_rows + 1) if s_hi > s_lo else np.array([0.5 * (s.min() + s.max())])
    order = np.argsort(ch.s)
    y_min, y_max = scene.y_range[0] + 0.05, scene.y_range[1] - 0.05
    pts_s, pts_y = [], []
    for r, sv in enumerate(rows):
        band = np.abs(s - sv) <= 0.5 * row_m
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


def traversal(n: int, repeats: int) -> np.ndarray:
    """(m,) int: the point indices of a polyline of n points run `repeats` times back and forth, the turning
    point not repeated (m = n + (repeats - 1) (n - 1))."""
    idx = [np.arange(n)] + [(np.arange(n)[::-1] if r % 2 else np.arange(n))[1:] for r in range(1, repeats)]
    return np.concatenate(idx)


def pass_track(p) -> tuple:
    """(tcp (m, 3), axis (m, 3), sigma (m,)) of a whole pass (every traversal, `traversal`): its points and each
    point's share of the pass's length."""
    idx = traversal(len(p.tcp), p.repeats)
    tcp, axis = p.tcp[idx], p.axis[idx]
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(tcp, axis=0), axis=1))]
    return tcp, axis, s / max(s[-1], 1e-12)


def pass_polyline(p) -> tuple:
    """(tcp (m, 3), axis (m, 3), speed (m - 1,) m/s) of a whole pass (pass_track): the programmed speed of the
    move ending at each point, p.knots_mps read at the point's share of the pass's length (as the plan's
    targets get theirs: planner.export.target_speeds)."""
    tcp, axis, sigma = pass_track(p)
    v = np.interp(sigma, np.linspace(0.0, 1.0, len(p.knots_mps)), p.knots_mps)
    return tcp, axis, v[1:]


def _steps(tcp, axis, speed, flow_lps: float):
    """shotsim.executed.ExecutedSteps of a polyline (n, 3) run at speed (m/s, one per segment (n - 1,) or one for
    all), the pump flowing flow_lps."""
    from shotsim.executed import executed_steps, planned_log

    t, p, a, s = planned_log(tcp, axis, speed=speed)
    return executed_steps(t, p, a, s, dt=DT_S, period=1.0, duty=1.0, flow_high=flow_lps)


def pass_steps(passes, flow_lps: float):
    """shotsim.executed.ExecutedSteps of passes [Pass] run one after the other at their programmed speeds
    (pass_polyline), the pump flowing flow_lps L/s while they spray (the ideal execution of step 6)."""
    from shotsim.executed import ExecutedSteps

    parts = [_steps(*pass_polyline(p), flow_lps) for p in passes]
    start = np.r_[0.0, np.cumsum([x.t_s[-1] for x in parts])[:-1]]          # each pass after the one before
    cat = lambda k: np.concatenate([getattr(x, k) for x in parts])
    return ExecutedSteps(cat("tcp"), cat("axis"), cat("volume"), np.concatenate([x.t_s + t for x, t in zip(parts, start)]),
                         cat("speed"), parts[0].t_on)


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


class Raster(NamedTuple):
    """A piece's raster (steps 3-4) and its dwell basis (step 5): patch (index), faces (k,) int the piece's
    faces, tcp, axis (n, 3) the polyline, y_m, s_m (lo, hi) of the piece, hats scipy.sparse csc (nf, K) m: the
    layer of dwell knot j (arc j L / (K - 1) of the raster's length L, HAT_M apart or less): the raster at
    UNIT_SPEED_MPS and the flow it was predicted at, each step's volume weighted by the hat of knot j (1 at
    it, linear to 0 at its neighbours; the hats sum to the whole raster at UNIT_SPEED_MPS), hat_m3 (K,) the
    volume each hat pumps; spill (K,) m^3 or None: each hat's deposit off its patch less OVERSPRAY_MAX of all it
    deposits, for a raster whose inset met OVERSPRAY_MAX (its programme's row: the sum with the dwell <= 0)."""
    patch: int
    faces: np.ndarray
    tcp: np.ndarray
    axis: np.ndarray
    y_m: tuple
    s_m: tuple
    hats: object
    hat_m3: np.ndarray
    spill: np.ndarray | None = None


def dwell_basis(sim, tcp, axis, params, layer0_m, flow_lps: float) -> tuple:
    """(hats scipy.sparse csc (nf, K) m, hat_m3 (K,) m^3) of a raster polyline tcp, axis (n, 3) over the layer
    layer0_m (nf,) m with params (Raster's hats: one shotsim.calibrate.deposit_sets call, a set per interval
    between two knots, two volume columns: its steps' shares of the knots at either end)."""
    from scipy import sparse

    from shotsim.calibrate import deposit_sets

    steps = _steps(tcp, axis, UNIT_SPEED_MPS, flow_lps)
    length = float(np.sum(np.linalg.norm(np.diff(tcp, axis=0), axis=1)))
    K = max(int(np.ceil(length / HAT_M - 1e-9)), 1) + 1
    u = np.clip(UNIT_SPEED_MPS * (steps.t_s - steps.t_on), 0.0, length) / max(length, 1e-12) * (K - 1)
    j = np.minimum(np.floor(u).astype(np.int64), K - 2)
    f = u - j
    vols = steps.volume[:, None] * np.stack([1.0 - f, f], axis=1)
    rows, cols, vals = [], [], []
    for g, (faces, h) in enumerate(deposit_sets(sim, steps.tcp, steps.axis, vols, j, K - 1, params, layer0_m,
                                                group=HAT_GROUP)):
        for col in range(2):                       # column 0: the interval's start knot, 1: its end knot
            q, n = np.nonzero(h[:, :, col])
            rows.append(faces[q])
            cols.append(g * HAT_GROUP + n + col)
            vals.append(h[q, n, col].astype(np.float64))
    hats = sparse.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(sim.scene.n_faces, K))
    return hats, np.bincount(j, vols[:, 0], K) + np.bincount(j + 1, vols[:, 1], K)


def plan_passes(sim, measured_m, target_m, mask, params, goal, *, flow_lps: float, flow_min_lps: float | None = None,
                margins_m: tuple = RULE_MARGINS_M) -> tuple:
    """(passes [Pass], added (nf,) m mesh order (their layer, predicted as they run: pass_steps over the
    measured layer), the flow L/s they are sized for, after: judge of the layer with them) for a target (nf,) m
    over the measured layer (nf,) m with the pump at flow_lps, turned down to flow_min_lps (None: never) where
    that lays less concrete (steps 2-6). The goal's rules are the programme's (planner.touchup_lp.rule_rows) at
    the first margin of margins_m (m) whose predicted layer passes the goal on mask (the last otherwise)."""
    from planner.touchup_lp import rule_rows
    from shotsim.calibrate import predict_layer

    scene, layer0 = sim.scene, np.nan_to_num(measured_m)
    deficit = _deficit(target_m, measured_m, mask)
    floor = flow_lps if flow_min_lps is None else min(float(flow_min_lps), flow_lps)
    cells, groups = patch_cells(scene, deficit), patches(scene, deficit)
    rasters = _rasters(sim, measured_m, params, deficit, groups, flow_lps, floor / flow_lps)
    if not rasters:
        return [], np.zeros(scene.n_faces), float(flow_lps), judge(scene, measured_m, goal, mask)
    for margin in margins_m:
        rows = rule_rows(scene, measured_m, mask, goal, deficit, cells, groups, margin_m=margin)
        passes, flow = _sized(rasters, rows, deficit, scene.face_areas, flow_lps, floor)
        added = predict_layer(sim, pass_steps(passes, flow), params, layer0)
        after = judge(scene, np.where(mask, layer0 + added, np.nan), goal, mask)
        if after["passes"]:
            break
    return passes, added, flow, after


def _deficit(target_m, measured_m, mask):
    """(nf,) m target minus measured where positive, on the masked, measured faces (step 2)."""
    return np.where(mask & np.isfinite(measured_m), np.maximum(target_m - np.nan_to_num(measured_m), 0.0), 0.0)


def _rasters(sim, measured_m, params, deficit, groups, flow_lps: float, floor_share: float = 1.0) -> list:
    """[Raster] per piece of each patch of groups (`patches` of the deficit; steps 3-4), the inset chosen by
    overspray, the rows the densest of ROWS_M whose layer at the top speed and the lowest flow (floor_share of
    flow_lps) is at most the piece's mean deficit (the widest otherwise), the dwell basis at flow_lps over the
    measured layer."""
    from planner.layer_cells import face_chart

    scene = sim.scene
    layer0, a = np.nan_to_num(measured_m), scene.face_areas
    y_all = face_chart(scene.face_centroids, scene.axis_xz).y
    thinnest = floor_share * UNIT_SPEED_MPS / SPEED_RANGE_MPS[1]          # the least dwell: top speed, lowest flow
    out = []
    for k, patch in enumerate(groups):
        inside = np.zeros(scene.n_faces, bool)
        inside[patch] = True
        for sel, cuts in pieces(y_all[patch], PASS_Y_MAX_M):
            faces = patch[sel]
            need = float(np.sum(deficit[faces] * a[faces]) / np.sum(a[faces]))
            for row in ROWS_M:
                for inset in INSETS_M:
                    tcp, axis, s_rng, y_rng = pass_path(scene, faces, inset, cuts, row)
                    hats, hat_m3 = dwell_basis(sim, tcp, axis, params, layer0, flow_lps)
                    unit = np.asarray(hats.sum(axis=1)).reshape(-1)
                    tight = np.sum(unit[~inside] * a[~inside]) <= OVERSPRAY_MAX * np.sum(unit * a)
                    if tight:
                        break
                if thinnest * np.sum(unit[faces] * a[faces]) / np.sum(a[faces]) <= need:
                    break
            if np.any(unit[faces] > 1e-5):
                spill = hats.T @ (a * np.where(inside, -OVERSPRAY_MAX, 1.0 - OVERSPRAY_MAX)) if tight else None
                out.append(Raster(k, faces, tcp, axis, y_rng, s_rng, hats, hat_m3, spill))
    return out


def _coupling(rasters) -> tuple:
    """The programme's rows in the dwell coefficients (all rasters' knots in order): (pairs (p, 2) int, the
    neighbouring knots of each raster, for the smoothness cost; spill scipy.sparse csr (m, k) m^3, the overspray
    row of each raster whose inset met OVERSPRAY_MAX, Raster.spill in its own columns)."""
    from scipy import sparse

    starts = np.r_[0, np.cumsum([r.hats.shape[1] for r in rasters])]
    pairs = np.concatenate([np.c_[np.arange(a, b - 1), np.arange(a + 1, b)] for a, b in zip(starts[:-1], starts[1:])])
    tight = [i for i, r in enumerate(rasters) if r.spill is not None]
    cols = [np.arange(starts[i], starts[i + 1]) for i in tight]
    spill = sparse.csr_matrix((np.concatenate([rasters[i].spill for i in tight] or [np.zeros(0)]),
                               (np.repeat(np.arange(len(tight)), [len(c) for c in cols]).astype(np.int64),
                                np.concatenate(cols or [np.zeros(0, np.int64)]))), shape=(len(tight), int(starts[-1])))
    return pairs, spill


def _solve_at(rasters, rows, G, cost, coupling, share: float):
    """The programme at a flow share (step 5): planner.touchup_lp.solve with each raster's dwell within the
    speed range at that flow (up to REPEATS_MAX traversals), then again with the repeats that solution needs
    (each traversal within the range). coupling: _coupling's. (Solution, repeats (n,) int)."""
    from planner.touchup_lp import solve

    c_lo, c_hi = share * UNIT_SPEED_MPS / SPEED_RANGE_MPS[1], share * UNIT_SPEED_MPS / SPEED_RANGE_MPS[0]
    sizes = [r.hats.shape[1] for r in rasters]
    pairs, spill = coupling
    sol = solve(rows, G, cost, np.full(sum(sizes), c_lo), np.full(sum(sizes), c_hi * REPEATS_MAX), spill, pairs)
    top = np.array([x.max() for x in np.split(sol.x, np.cumsum(sizes)[:-1])])
    reps = np.maximum(np.ceil(top / c_hi - 1e-9).astype(np.int64), 1)
    if np.any(reps > 1):
        sol = solve(rows, G, cost, np.repeat(c_lo * reps, sizes), np.repeat(c_hi * reps, sizes), spill, pairs)
    return sol, reps


def _sized(rasters, rows, deficit, areas, flow_lps: float, floor: float) -> tuple:
    """(passes [Pass], flow L/s) of the rasters (step 5): the programme at each flow share of FLOW_SHARES down
    to the floor (L/s), the largest share within FLOW_TOL of the least concrete of them; each raster's dwell
    made its speeds (Pass.knots_mps, KNOT_SUB knots per dwell interval)."""
    from scipy import sparse

    G = sparse.hstack([r.hats for r in rasters]).tocsc()
    cost = np.concatenate([r.hat_m3 for r in rasters])
    shares = [q for q in FLOW_SHARES if q * flow_lps >= floor * (1 - 1e-9)] or [1.0]
    if floor < flow_lps and not any(abs(q * flow_lps - floor) < 1e-9 for q in shares):
        shares.append(floor / flow_lps)
    coupling = _coupling(rasters)
    tried = [(q, *_solve_at(rasters, rows, G, cost, coupling, q)) for q in shares]
    best = min(sol.objective_m3 for _, sol, _ in tried)
    share, sol, reps = next(t for t in tried if t[1].objective_m3 <= (1 + FLOW_TOL) * best)
    flow = share * flow_lps
    out, at = [], 0
    for r, R in zip(rasters, reps):
        K = r.hats.shape[1]
        x = sol.x[at:at + K]
        at += K
        out.append(_pass_of(r, x, int(R), share, flow, deficit, areas))
    return out, float(flow)


def _pass_of(r: Raster, x, repeats: int, share: float, flow_lps: float, deficit, areas) -> Pass:
    """A Pass of a raster from its dwell coefficients x (K,) at a flow share, run `repeats` times: the speed
    R share UNIT_SPEED_MPS / c(l) at KNOT_SUB knots per dwell interval (c the dwell, linear between its knots)."""
    K = len(x)
    l_out = np.linspace(0.0, 1.0, (K - 1) * KNOT_SUB + 1)
    c = np.interp(l_out, np.linspace(0.0, 1.0, K), x)
    v = np.clip(repeats * share * UNIT_SPEED_MPS / np.maximum(c, 1e-12), *SPEED_RANGE_MPS)
    p = Pass(r.patch, r.faces, r.tcp, r.axis, repeats, 0.0, r.y_m, r.s_m,
             float(np.sum(deficit[r.faces] * areas[r.faces])), v[traversal(len(v), repeats)])
    tcp, _, speed = pass_polyline(p)
    t = float(np.sum(np.linalg.norm(np.diff(tcp, axis=0), axis=1) / speed))
    return p._replace(volume_m3=flow_lps * 1e-3 * t)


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
        passes, added, flow, after = plan_passes(sim, measured_m, target, mask, params, goal, flow_lps=flow_lps,
                                                 flow_min_lps=floor)
        after_m = np.nan_to_num(measured_m) + added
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
