"""The lining (docs/design.md §12): the steady-state layer of an unbounded run of identical sections, each `increment`
Δy further along -y, and its metrics over one period; the increment that best meets the goal; the same
metrics over the middle period of an exact multi-section run. jnp (jit, vmap, grad in h and in Δy).

Steady state. A section's layer h (sorted face order) is resampled on a regular raster of the chart
(s = arc length along the mean cross-section, `DeviceScene.row_arc`; y), cell `cell_m`: every face above
ground splats its value to its 4 raster nodes with bilinear weights, a node holds the weighted mean (the
weights are static, so this is one scatter-add). The lining at a face f of the period window is

    H_f = h_f + sum_{k != 0} R(s_f, y_f + k Δy)          (R: the raster, bilinear; 0 off the raster)

the face's own layer exactly (k = 0) plus every shifted copy, k = -K..K with K covering `reach_m` around
the centre c. Metrics are taken over the faces above ground of the window [c - Δy/2, c + Δy/2] with §6's
definitions (`shotsim.metrics.weighted_metrics`: coverage counts `received(H)`, continuous in H); the window's
ends are soft over `edge_m` (weights ramp 1 -> 0 over edge_m around each end, so the metrics are continuous in
Δy; edge_m = 0 is the hard window). See docs/lining.md.

Static structure (`LiningPlan`, numpy, once per scene and increment grid): the raster's splat weights, the
window faces sorted by |y - c| (the window of increment i is a prefix of that list), and per increment a
box [lo, hi] it may take (its window is sized for hi, its shifts for lo); a traced increment outside its box
gives NaN metrics.
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from shotsim.errors import InputError
from shotsim.goal import COVERAGE, MEAN, Goal, GoalError, judged_wall
from shotsim.metrics import METRIC_NAMES, section_bounds, weighted_metrics, window_weights
from shotsim.model import GROUND_TOL_M, SECTION_EDGE_M

DEFAULT_CELL_M = 0.03      # raster cell (m of arc and m along y); 0.02-0.04 m agree within 0.003 nstd (9 cm^2 faces)
DEFAULT_EDGE_M = SECTION_EDGE_M   # soft ends of the period window (m): those of the section's parts
INCREMENT_MIN_M = 0.10     # default increment grid: 0.10, 0.15, ... up to the section width
INCREMENT_STEP_M = 0.05
GRID_SLACK_M = 0.002       # a grid increment may move this far from its nominal value (gradients, differences)
MAX_SAMPLE_GROUPS = 3      # compiled loops over the increments (each padded to its busiest increment)
FACE_COST = 1.7            # one window face costs about 1.7 shifted reads (CPU, measured: docs/lining.md)
RULE_METRICS = ("min_cm", "p5_cm")   # the lining's metrics for the requirement rules (shotsim.goal), beside §6's
TARGET_METRICS = ("below_target", "missing_cm", "excess_cm")   # ... and against a per-face target (a design line)
PCT_BIN_M = 0.001          # the lining's percentile: a weighted histogram of this bin ...
PCT_BINS = 512             # ... over 0 .. PCT_BINS x PCT_BIN_M (thicker faces count in the top bin)


def default_increments(max_m: float, *, lo: float = INCREMENT_MIN_M, step: float = INCREMENT_STEP_M) -> np.ndarray:
    """The default increment grid (m): lo, lo + step, ... up to max_m (the section width), at least [lo]."""
    n = max(int(math.floor((float(max_m) - lo) / step + 1e-6)) + 1, 1)
    return np.round(lo + step * np.arange(n), 9)


def lining_reach(y_lo, y_hi, centre_m: float, *, step: float = 0.1) -> float:
    """A `reach_m` for layers with section bounds y_lo, y_hi (m, arrays over a batch): the largest distance
    measured from centre_m to a bound, rounded up to `step` (so that batches share a compilation)."""
    far = max(float(np.max(centre_m - np.asarray(y_lo))), float(np.max(np.asarray(y_hi) - centre_m)), step)
    return float(step * math.ceil(far / step - 1e-9))


def advance_m_per_min(increment_m, projection_time_s):
    """Advance rate of the lining front (m/min): one increment per projection of the path."""
    return increment_m / projection_time_s * 60.0


def static(**kw):
    """A dataclass field of a pytree that is static (hashed, a compile-time constant), not a traced leaf."""
    return dataclasses.field(metadata={"static": True}, **kw)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LiningPlan:
    """Static structure of the lining on one prepared scene (build with `lining_plan`).

    face_y (nf,) f32: the faces' centroid y (sorted order; for the section bounds).
    Raster: node (i, j) at s = s0 + i cell_m, y = y0 + j cell_m, flat index i n_y + j, shape (n_s, n_y).
    splat_face (n_sp,) int32 sorted-face index of each face above ground on the raster; splat_node,
    splat_w (n_sp, 4) its nodes and bilinear weights; node_inv (n_s n_y,) 1 / sum of weights (0: no face).
    Window: win_face (F,) sorted-face indices of the faces above ground within the widest window, by
    |y - c|; win_dy (F,) y - c (m); win_row, win_a (F,) raster row below the face and fraction to the next;
    win_judged (F,) f32 1 on the faces a requirement judges (shotsim.goal.judged_wall), 0 on the floor band.
    Increments (n_inc,): nominal values (m) and boxes box_lo..box_hi a traced value may take; slot_nf
    (n_inc,) the window prefix length. The shifted reads of each increment: of its K = floor((reach_m +
    (hi + edge_m) / 2) / lo) shifts each side, only the (face, k) whose read can land on the raster for
    some increment in the box (`_sample_reads`: the others always read 0, so dropping them changes no sum), window face samp_face
    (int32, ascending) shifted by samp_k (float32, an integer k != 0; 0 marks padding) periods. The
    increments go in `groups` (a tuple of tuples of increment indices, `_sample_groups`), each padded to
    its own busiest member: samp_face[g], samp_k[g] are (len(groups[g]), S_g), and computed on the first
    group_faces[g] window faces (its widest window). centre_m c, reach_m (m): copies are summed over
    |y - c| <= reach_m."""

    face_y: jax.Array
    splat_face: jax.Array
    splat_node: jax.Array
    splat_w: jax.Array
    node_inv: jax.Array
    win_face: jax.Array
    win_dy: jax.Array
    win_row: jax.Array
    win_a: jax.Array
    win_judged: jax.Array
    increments: jax.Array
    box_lo: jax.Array
    box_hi: jax.Array
    slot_nf: jax.Array
    samp_face: tuple
    samp_k: tuple
    centre_m: float = static()
    reach_m: float = static()
    cell_m: float = static()
    edge_m: float = static()
    s0: float = static()
    y0: float = static()
    n_s: int = static()
    n_y: int = static()
    groups: tuple = static()
    group_faces: tuple = static()

    @property
    def n_samples(self) -> int:
        """Shifted reads of the busiest increment: the memory of one increment is at most sets x n_samples
        values."""
        return max(int(f.shape[-1]) for f in self.samp_face)


def face_chart_sy(sim):
    """(s, y, above) of every face (sorted order) of a prepared scene (sim: a shotsim.Simulator, its scene, dev and
    layout), numpy float64: s the arc length along the mean cross-section at the face's chart theta (m), y (m),
    above: centroid above ground + GROUND_TOL_M. The chart's grid is read from the Scene (float64)."""
    dev, scene = sim.dev, sim.scene
    row_arc = np.asarray(dev.row_arc, np.float64)
    theta_grid = float(scene.chart_theta0) + float(scene.chart_dtheta) * np.arange(len(row_arc))
    s = np.interp(np.asarray(dev.face_theta, np.float64), theta_grid, row_arc)
    above = np.asarray(dev.face_z, np.float64) > float(scene.ground_z) + GROUND_TOL_M
    return s, np.asarray(dev.face_y, np.float64), above


def raster_cell(s, y, above) -> float:
    """The default raster cell (m): DEFAULT_CELL_M, or 0.9 x the faces' mean spacing where the mesh is
    coarser (so that every raster node receives some face: on a mesh of 40 cm^2 faces a 3 cm raster would
    leave holes that read as 0). s, y (nf,) chart coordinates, above (nf,) bool (face_chart_sy)."""
    n = max(int(np.count_nonzero(above)), 1)
    area = (float(np.ptp(s[above])) if n > 1 else 0.0) * (float(np.ptp(y[above])) if n > 1 else 0.0) / n
    return max(DEFAULT_CELL_M, round(0.9 * math.sqrt(max(area, 0.0)), 4))


def lining_plan(sim, increments=None, *, box=None, centre_m: float | None = None, reach_m: float | None = None,
                cell_m: float | None = None, edge_m: float = DEFAULT_EDGE_M,
                slack_m: float = GRID_SLACK_M, max_groups: int = MAX_SAMPLE_GROUPS) -> LiningPlan:
    """The static structure of the lining on a prepared scene (sim: a shotsim.Simulator), numpy.

    increments: (n_inc,) m, a grid (each may move by slack_m); or box=(lo, hi): one increment anywhere in
    [lo, hi] (the gradient). centre_m: c, the period's centre (default: the middle of the mesh in y).
    reach_m: half-length around c over which shifted copies are summed (default: to the farther end of the
    mesh); a layer reaching beyond it is flagged (`in_reach` False). cell_m: the raster cell (default
    `raster_cell`: 3 cm, coarser on coarse meshes). max_groups: compiled loops over the increments
    (`_sample_groups`; the values do not depend on it). Raises ValueError for an increment <= 0 or a window off
    the mesh."""
    s, y, above = face_chart_sy(sim)
    if box is not None:
        lo, hi = np.array([float(box[0])]), np.array([float(box[1])])
        nominal = 0.5 * (lo + hi)
    else:
        nominal = np.atleast_1d(np.asarray(increments, np.float64))
        lo, hi = nominal - slack_m, nominal + slack_m
    if nominal.size == 0 or not np.all(lo > 0) or not np.all(hi >= lo):
        raise InputError(f"increments must be > 0 m (got {nominal.tolist()})")
    y_min, y_max = float(y.min()), float(y.max())
    c = 0.5 * (y_min + y_max) if centre_m is None else float(centre_m)
    reach = max(c - y_min, y_max - c) if reach_m is None else float(reach_m)
    half = 0.5 * float(hi.max()) + 0.5 * edge_m
    if c - half < y_min or c + half > y_max:
        raise InputError(f"a period of {float(hi.max()):g} m around y {c:g} m leaves the mesh (y {y_min:.2f}.."
                         f"{y_max:.2f} m)")
    g = float(raster_cell(s, y, above) if cell_m is None else cell_m)
    # raster over the faces above ground, y within c +- (reach + 2 cells)
    s0 = float(s[above].min()) - 2 * g
    # nodes at c - j g whatever the reach: plans of different reach (a sweep's, simulate's) read the same raster
    y0 = c - g * math.ceil((c - max(c - reach, y_min)) / g - 1e-9) - 2 * g
    n_s = int(math.floor((float(s[above].max()) - s0) / g)) + 3
    n_y = int(math.floor((min(c + reach, y_max) + 2 * g - y0) / g)) + 2
    sp = np.nonzero(above & (y >= y0) & (y < y0 + (n_y - 1) * g))[0]
    u, v = (s[sp] - s0) / g, (y[sp] - y0) / g
    i, j = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    a, b = u - i, v - j
    node = np.stack([i * n_y + j, i * n_y + j + 1, (i + 1) * n_y + j, (i + 1) * n_y + j + 1], axis=1)
    w = np.stack([(1 - a) * (1 - b), (1 - a) * b, a * (1 - b), a * b], axis=1)
    wsum = np.bincount(node.ravel(), weights=w.ravel(), minlength=n_s * n_y)
    node_inv = np.where(wsum > 0, 1.0 / np.where(wsum > 0, wsum, 1.0), 0.0)
    # the window faces, nearest the centre first
    dy = y - c
    cand = np.nonzero(above & (np.abs(dy) <= half + 1e-9))[0]
    win = cand[np.argsort(np.abs(dy[cand]), kind="stable")]
    adist = np.abs(dy[win])
    slot_nf = np.searchsorted(adist, 0.5 * hi + 0.5 * edge_m + 1e-9, side="right")
    slot_k = np.floor((reach + 0.5 * hi + 0.5 * edge_m) / lo).astype(np.int64)
    uw = (s[win] - s0) / g
    judged = judged_wall(np.asarray(sim.dev.face_z, np.float64)[win], float(sim.scene.ground_z))
    reads = _sample_reads(dy[win] + c - y0, g, n_y, lo, hi, slot_nf, slot_k)
    groups = _sample_groups(nominal, [p.size for p, _ in reads], slot_nf, max_groups)
    tables = [_sample_table([reads[i] for i in grp]) for grp in groups]
    i32 = lambda x: jax.device_put(np.asarray(x, np.int32))          # device_put: no 'stage' compile per shape
    f32 = lambda x: jax.device_put(np.asarray(x, np.float32))
    return LiningPlan(
        face_y=f32(y), splat_face=i32(sp), splat_node=i32(node), splat_w=f32(w), node_inv=f32(node_inv),
        win_face=i32(win), win_dy=f32(dy[win]), win_row=i32(np.floor(uw)), win_a=f32(uw - np.floor(uw)),
        win_judged=f32(judged), increments=f32(nominal), box_lo=f32(lo), box_hi=f32(hi), slot_nf=i32(slot_nf),
        samp_face=tuple(i32(f) for f, _ in tables), samp_k=tuple(f32(k) for _, k in tables), centre_m=c,
        reach_m=reach, cell_m=g, edge_m=float(edge_m), s0=s0, y0=y0, n_s=n_s, n_y=n_y, groups=groups,
        group_faces=tuple(max(int(slot_nf[i]) for i in grp) for grp in groups))


def _sample_reads(win_y, cell_m: float, n_y: int, lo, hi, slot_nf, slot_k) -> list:
    """The shifted reads of each increment (numpy): window faces at raster y win_y (F,) m (y - y0), increments
    in boxes lo..hi (n_inc,) m with window prefixes slot_nf and shifts slot_k. A read (face p < slot_nf,
    k in -K..-1, 1..K) is kept where its raster row v = (win_y_p + k d) / cell_m can fall in [0, n_y - 1)
    for some d in [lo, hi] (with a margin of 1e-3 cell for float32 rounding): outside, the bilinear read is
    masked to 0 for every such d. Returns per increment (face (n,) ascending, k (n,)), in (p, k) order."""
    out = []
    for d_lo, d_hi, nf, n_shifts in zip(lo, hi, slot_nf, slot_k):
        k = np.concatenate([np.arange(-n_shifts, 0), np.arange(1, n_shifts + 1)]).astype(np.float64)
        p = np.repeat(np.arange(int(nf)), k.size)
        kk = np.tile(k, int(nf))
        v_a, v_b = (win_y[p] + kk * d_lo) / cell_m, (win_y[p] + kk * d_hi) / cell_m
        keep = (np.maximum(v_a, v_b) >= -1e-3) & (np.minimum(v_a, v_b) < n_y - 1 + 1e-3)
        out.append((p[keep], kk[keep]))
    return out


def _sample_groups(increments, reads, faces, max_groups: int = MAX_SAMPLE_GROUPS) -> tuple:
    """Increments (indices) in at most max_groups groups of neighbouring values, each costing len(group) x
    (its most reads + FACE_COST x its widest window), the total least (exact, dynamic programming over
    the increments in ascending order: reads fall and windows grow with the increment). reads, faces
    (n_inc,): each increment's shifted reads and window faces. Returns a tuple of tuples, each ascending."""
    order = sorted(range(len(increments)), key=lambda i: (float(increments[i]), i))
    n, G = len(order), max(1, min(int(max_groups), len(order)))

    def cost(a, b):
        return (b - a) * (max(reads[i] for i in order[a:b]) + FACE_COST * max(faces[i] for i in order[a:b]))

    best = {(0, 0): (0.0, ())}                   # (first index, groups used) -> (cost, cut points)
    for start in range(n):
        for used in range(G):
            if (start, used) not in best:
                continue
            total, cuts = best[(start, used)]
            for end in range(start + 1, n + 1):
                key, val = (end, used + 1), (total + cost(start, end), cuts + (end,))
                if key not in best or val[0] < best[key][0]:
                    best[key] = val
    _, cuts = min((best[(n, g)] for g in range(1, G + 1) if (n, g) in best), key=lambda v: v[0])
    bounds = (0,) + cuts
    return tuple(tuple(sorted(order[a:b])) for a, b in zip(bounds[:-1], bounds[1:]))


def _sample_table(reads) -> tuple:
    """Reads of a group's increments [(face (n,), k (n,))] padded to the busiest (face repeating its last,
    k 0): (face (n_g, S) int64, k (n_g, S) float64), S >= 1."""
    S = max(max(p.size for p, _ in reads), 1)
    face = np.zeros((len(reads), S), np.int64)
    k_out = np.zeros((len(reads), S), np.float64)
    for i, (p, kk) in enumerate(reads):
        face[i, :p.size], face[i, p.size:] = p, (p[-1] if p.size else 0)
        k_out[i, :p.size] = kk
    return face, k_out


def lining_metrics_of(H, w, target=None, judged=None):
    """The lining's metrics of values H (..., F) m with weights w: shotsim.metrics.weighted_metrics (§6) and
    RULE_METRICS (`rule_metrics`); with target (F,) m, a per-face target thickness, also TARGET_METRICS
    (`target_metrics`). judged (F,) 0/1: the faces a requirement judges (shotsim.goal.judged_wall; default
    all): RULE_METRICS and TARGET_METRICS are taken over w x judged, §6's over w."""
    wj = w if judged is None else w * judged
    return {**weighted_metrics(H, w), **rule_metrics(H, wj),
            **({} if target is None else target_metrics(H, wj, target))}


def target_metrics(H, w, target):
    """TARGET_METRICS of values H (..., F) m with weights w against a per-face target (F,) m (the design line's,
    shotsim.goal.Goal.face_target_cm / 100): below_target, the weighted share of faces thinner than their
    target; missing_cm, the weighted mean of max(target - H, 0); excess_cm, of max(H - target, 0) (the
    concrete beyond the target, cm)."""
    n = jnp.sum(w, axis=-1)
    d = H - target
    return {"below_target": jnp.sum(jnp.where(d < 0, w, 0.0), axis=-1) / n,
            "missing_cm": 100.0 * jnp.sum(w * jnp.maximum(-d, 0.0), axis=-1) / n,
            "excess_cm": 100.0 * jnp.sum(w * jnp.maximum(d, 0.0), axis=-1) / n}


def rule_metrics(H, w):
    """RULE_METRICS of values H (..., F) m with weights w (..., F): min_cm over the faces with weight > 0, and
    p5_cm, the 5th weighted percentile from a histogram of PCT_BIN_M bins (linear within the bin: within one
    bin of the exact one; no sort, one scatter-add per set)."""
    mn = 100.0 * jnp.min(jnp.where(w > 0, H, jnp.inf), axis=-1)
    return {"min_cm": jnp.where(jnp.isfinite(mn), mn, jnp.nan), "p5_cm": 100.0 * binned_percentile(H, w, 5.0)}


def binned_percentile(H, w, q: float):
    """(...,) m: the q-th percentile of H (..., F) m weighted by w (broadcast to H), from a weighted histogram
    of PCT_BINS bins of PCT_BIN_M (module constants); NaN where the weights sum to 0. The histogram is one
    scatter-add with the sets on the minor axis (as the lining's reads)."""
    H = jnp.asarray(H)
    w = jnp.broadcast_to(w, H.shape).astype(H.dtype)
    lead, F = H.shape[:-1], H.shape[-1]
    Ht, wt = H.reshape((-1, F)).T, w.reshape((-1, F)).T                  # (F, R): sets minor
    R = Ht.shape[1]
    b = jnp.clip(jnp.floor(Ht / PCT_BIN_M), 0, PCT_BINS - 1).astype(jnp.int32)
    counts = jnp.zeros((PCT_BINS * R,), H.dtype).at[(b * R + jnp.arange(R, dtype=jnp.int32)).reshape(-1)].add(
        wt.reshape(-1)).reshape(PCT_BINS, R)
    cum = jnp.cumsum(counts, axis=0)
    goal = q / 100.0 * cum[-1]
    k = jnp.clip(jnp.sum(cum < goal, axis=0), 0, PCT_BINS - 1)
    inside = jnp.take_along_axis(counts, k[None], axis=0)[0]
    below = jnp.take_along_axis(cum, k[None], axis=0)[0] - inside
    frac = jnp.clip((goal - below) / jnp.where(inside > 0, inside, 1.0), 0.0, 1.0)
    return jnp.where(cum[-1] > 0, (k + frac) * PCT_BIN_M, jnp.nan).reshape(lead)


def raster(plan: LiningPlan, h):
    """Layers h (nf, B) m (sorted face order; sets along the LAST axis) on the plan's raster: (n_s * n_y, B)
    m, node-weighted means. (A 1-D h (nf,) gives (n_s * n_y,).)"""
    acc = jnp.zeros((plan.n_s * plan.n_y,) + h.shape[1:], h.dtype)
    w = plan.splat_w.reshape(plan.splat_w.shape + (1,) * (h.ndim - 1))
    acc = acc.at[plan.splat_node].add(w * h[plan.splat_face][:, None])
    return acc * plan.node_inv.reshape(plan.node_inv.shape + (1,) * (h.ndim - 1))


def _slot_values(plan: LiningPlan, hw, G, n_face: int, increment, nf, face, k):
    """Lining values (n_face, B) m on the first n_face window faces and their weights (n_face,) for one
    increment (traced). hw (F, B): the sets' own layer on the window faces; G (n_s n_y, B): their rasters;
    nf <= n_face: the window prefix; face, k (S,): the increment's shifted reads (plan.samp_face,
    samp_k; k = 0 pads). The sets are the minor axis, so every read's index arithmetic is done once for
    all sets and each gather reads B contiguous values (several times faster on a CPU than a vmap over
    sets)."""
    v = (plan.centre_m - plan.y0 + plan.win_dy[face] + k * increment) / plan.cell_m
    j = jnp.floor(v)
    b = v - j
    ok = (k != 0) & (j >= 0) & (j <= plan.n_y - 2)
    base = plan.win_row[face] * plan.n_y + jnp.clip(j, 0, plan.n_y - 2).astype(jnp.int32)
    a = plan.win_a[face]
    c = [jnp.where(ok, x, 0.0)[:, None] for x in ((1 - a) * (1 - b), (1 - a) * b, a * (1 - b), a * b)]
    val = c[0] * G[base] + c[1] * G[base + 1] + c[2] * G[base + plan.n_y] + c[3] * G[base + plan.n_y + 1]
    shifted = jax.ops.segment_sum(val, face, num_segments=n_face, indices_are_sorted=True)
    w = window_weights(plan.win_dy[:n_face], increment, plan.edge_m) * (jnp.arange(n_face) < nf)
    return hw[:n_face] + shifted, w


def _over_slots(plan: LiningPlan, h2, increments, f, *, all_faces: bool = False):
    """f(H (n, B), w (n,)) -> pytree, for every increment (a compiled loop per group of plan.groups, on its
    first plan.group_faces window faces; all_faces: H and w on all F, the rest being the own layer with
    weight 0), stacked (n_inc, ...) in the order of increments: h2 (B, nf) m."""
    hT = h2.T
    G = raster(plan, hT)
    hw = hT[plan.win_face]
    F = hw.shape[0]

    def group(grp, n_face, face, k):
        def slot(x):
            H, w = _slot_values(plan, hw, G, n_face, *x)
            if all_faces:
                H, w = jnp.concatenate([H, hw[n_face:]]), jnp.pad(w, (0, F - n_face))
            return f(H, w)

        idx = np.array(grp)
        return jax.lax.map(slot, (increments[idx], plan.slot_nf[idx], face, k))

    outs = [group(*g) for g in zip(plan.groups, plan.group_faces, plan.samp_face, plan.samp_k)]
    inverse = np.argsort(np.concatenate([np.array(grp) for grp in plan.groups]))
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs)[inverse], *outs)


def _over_sets(f, h, *per_set):
    """Apply f(h (nf,), *scalars) -> pytree over the leading dims of h (..., nf); per_set arrays broadcast
    to those dims."""
    lead = h.shape[:-1]
    if not lead:
        return f(h, *per_set)
    flat = [jnp.broadcast_to(x, lead).reshape(-1) for x in per_set]
    out = jax.vmap(f)(h.reshape((-1, h.shape[-1])), *flat)
    return jax.tree_util.tree_map(lambda x: x.reshape(lead + x.shape[1:]), out)


def _float(x):
    """x as a jnp float array: float32, or float64 where x already is (float64 checks of the gradients)."""
    x = jnp.asarray(x)
    return x if x.dtype == jnp.float64 else x.astype(jnp.float32)


def _flat(h):
    """(..., nf) -> ((B, nf), lead shape)."""
    h = _float(h)
    return h.reshape((-1, h.shape[-1])), h.shape[:-1]


def _increments_of(plan, increments):
    return plan.increments if increments is None else _float(increments).reshape(-1)


@jax.jit
def lining_values(plan: LiningPlan, h, increments=None):
    """Lining thickness (m) on the window faces (`plan.win_face`) and their window weights: h (..., nf) m,
    sorted face order; increments (n_inc,) m (default plan.increments) -> (H, w), each (..., n_inc, F);
    entries past plan.slot_nf[i] have weight 0."""
    h2, lead = _flat(h)
    H, w = _over_slots(plan, h2, _increments_of(plan, increments), lambda H, w: (H, w), all_faces=True)   # (n_inc, F, B), (n_inc, F)
    H = jnp.moveaxis(H, -1, 0).reshape(lead + H.shape[:2])
    return H, jnp.broadcast_to(w, lead + w.shape)


@jax.jit
def lining_metrics(plan: LiningPlan, h, increments=None, target_m=None):
    """Lining metrics of layers h (..., nf) m (sorted face order) at each increment (n_inc,) m (default
    plan.increments; traced, differentiable; each within its box, else NaN). The increments are a compiled
    loop over all sets at once (memory: sets x plan.n_samples per increment).

    target_m (nf,) m sorted face order: a per-face target thickness (a design line's), adding TARGET_METRICS.
    Returns dict: METRIC_NAMES (mean_cm, std_cm, nstd, max_cm, coverage), RULE_METRICS (min_cm, p5_cm),
    with a target TARGET_METRICS (below_target, missing_cm, excess_cm), and increment_m, each
    (..., n_inc); section_width_m (...,) m of the layer (§6 bounds); in_reach (...,) bool: the layer lies
    within centre_m +- reach_m (else copies are missing and the metrics are too low)."""
    inc = _increments_of(plan, increments)
    h2, lead = _flat(h)
    tw = None if target_m is None else _float(target_m)[plan.win_face]            # (F,) on the window faces
    m = _over_slots(plan, h2, inc, lambda H, w: lining_metrics_of(H.T, w, None if tw is None else tw[:H.shape[0]],
                                                                  plan.win_judged[:H.shape[0]]))
    inside = (inc >= plan.box_lo) & (inc <= plan.box_hi)
    m = {k: jnp.where(inside[:, None], x, jnp.nan).T.reshape(lead + inc.shape) for k, x in m.items()}
    y_lo, y_hi = jax.vmap(lambda hh: section_bounds(hh, plan.face_y))(h2)
    m["increment_m"] = jnp.broadcast_to(inc, lead + inc.shape)
    m["section_width_m"] = (y_hi - y_lo).reshape(lead)
    m["in_reach"] = ((plan.centre_m - y_lo <= plan.reach_m + 1e-6)
                     & (y_hi - plan.centre_m <= plan.reach_m + 1e-6)).reshape(lead)
    return m


def choose_increment(lin: dict, goal: Goal = Goal(), *, xp=jnp) -> dict:
    """Per set, the increment that best meets the goal (a shotsim.goal.Goal, its rules read on the lining
    metrics; default the report's): the least `goal.minimise` (a lining metric; nstd for any other) among
    increments <= the section width that meet every rule. lin: `lining_metrics` output ((..., n_inc) arrays).

    Returns dict of (...,): index (int32), increment_m, the five metrics (and RULE_METRICS where lin has them)
    at it, meets_goal (bool), and
    mean_gap_cm, coverage_gap: how far it misses the goal's mean and coverage rules (0 when met or absent).
    Where no increment meets the goal, the one with the least total miss (Goal.miss: the mean's gap over
    its target plus the coverage gap, for the report's goal; ties by the minimised metric).
    xp: jnp (traceable), or numpy for host arrays (one section: no per-operation dispatch; the same float32
    element-wise operations, so the same bits)."""
    goal.check_evaluable()
    missing = [r.describe() for r in goal.rules if r.column not in lin]
    if missing:
        raise GoalError(f"the lining chooser cannot read {', '.join(missing)} (lining metrics: "
                        f"{', '.join(METRIC_NAMES)})")
    inc = lin["increment_m"]
    nstd = lin[goal.minimise] if goal.minimise in METRIC_NAMES else lin["nstd"]
    zero = xp.zeros_like(lin["mean_cm"])
    mean_rule, cov_rule = goal.rule(MEAN, "within"), goal.rule(COVERAGE, ">=")
    mean_gap = zero if mean_rule is None else mean_rule.gap(lin["mean_cm"], xp)
    cov_gap = zero if cov_rule is None else cov_rule.gap(lin["coverage"], xp)
    miss = zero + goal.miss(lambda m: lin[m], xp)
    allowed = (inc <= lin["section_width_m"][..., None] + 1e-6) & xp.isfinite(nstd)
    allowed = allowed | ~xp.any(allowed, axis=-1, keepdims=True)      # a layer narrower than every increment
    meets = allowed & (miss <= 0)
    big = xp.float32(xp.inf)
    best_ok = xp.argmin(xp.where(meets, nstd, big), axis=-1)
    score = xp.where(allowed, miss + 1e-6 * xp.nan_to_num(nstd, nan=1e3), big)
    idx = xp.where(xp.any(meets, axis=-1), best_ok, xp.argmin(score, axis=-1)).astype(xp.int32)
    take = lambda x: xp.take_along_axis(x, idx[..., None], axis=-1)[..., 0]
    out = {k: take(lin[k]) for k in METRIC_NAMES + RULE_METRICS + TARGET_METRICS + ("increment_m",) if k in lin}
    out.update(index=idx, meets_goal=xp.any(meets, axis=-1), mean_gap_cm=take(mean_gap), coverage_gap=take(cov_gap))
    return out


def run_lining_metrics(h, face_y, face_z, ground_z: float, increment, *, centre_m=None,
                       edge_m: float = DEFAULT_EDGE_M) -> dict:
    """Lining metrics over the middle period of an EXACT multi-section layer (`simulate --sections N
    --increment DY`): h (..., nf) m with face centroid y, z (nf,) in the same face order; increment m,
    scalar or (...,); the window [c - Δy/2, c + Δy/2] with the soft ends and weights of `lining_metrics`,
    c = centre_m (scalar or (...,)) or else the middle of the layer's §6 section bounds (the middle of the
    run, away from both ends); RULE_METRICS over the judged faces (shotsim.goal.judged_wall). Returns dict of
    (...,): METRIC_NAMES, RULE_METRICS, increment_m, centre_m."""
    face_y, face_z = jnp.asarray(face_y), jnp.asarray(face_z)
    above = face_z > ground_z + GROUND_TOL_M
    judged = judged_wall(face_z, ground_z).astype(jnp.float32)
    auto = centre_m is None

    def one(hh, d, c):
        if auto:
            y_lo, y_hi = section_bounds(hh, face_y)
            c = 0.5 * (y_lo + y_hi)
        m = lining_metrics_of(hh, window_weights(face_y - c, d, edge_m) * above, judged=judged)
        m.update(increment_m=d, centre_m=c)
        return m

    f32 = lambda x: jnp.asarray(0.0 if x is None else x, jnp.float32)
    return _over_sets(one, jnp.asarray(h, jnp.float32), f32(increment), f32(centre_m))


# ------------------------------------------------------------------------------------------ one section (host)
class LiningError(InputError):
    """An increment the lining cannot use (<= 0, or a period wider than the mesh allows)."""


def max_increment(y_range, centre_m: float, edge_m: float = DEFAULT_EDGE_M) -> float:
    """The widest period (m) whose window around centre_m stays on a mesh spanning y_range (m)."""
    return 2.0 * min(centre_m - y_range[0], y_range[1] - centre_m) - edge_m - 1e-3


def check_increment(increment: float, y_range, centre_m: float, *, flag: str = "--increment") -> float:
    """increment (m) if the lining can use it around centre_m on a mesh spanning y_range; else LiningError."""
    d = float(increment)
    if not (math.isfinite(d) and d > 0):
        raise LiningError(f"{flag} must be > 0 m, got {increment:g}")
    top = max_increment(y_range, centre_m)
    if d > top:
        raise LiningError(f"{flag} {d:g} m is wider than the mesh allows: one period around y {centre_m:g} m must "
                          f"stay on the mesh (y {y_range[0]:.2f}..{y_range[1]:.2f} m), so at most {max(top, 0):.3f} m")
    return d


_section_bounds = jax.jit(section_bounds)       # one section's bounds as one executable (section_lining)


def section_lining(sim, traj, h, projection_time_s: float, *, goal: Goal = Goal(),
                   increment: float | None = None) -> dict:
    """The lining of ONE simulated section (simulate's metrics.json `lining`): h (nf,) m sorted face order
    of `traj` (a Trajectory) on `sim` (a shotsim.Simulator); the plan centred on traj.y0 with the copies
    reaching the layer's §6 ends; the increment chosen for `goal` (shotsim.goal.Goal, default the report's)
    from 0.10, 0.15, ... m up to the section width (and what the mesh allows
    around y0), or the fixed `increment` (LiningError if <= 0 or too wide). Returns {increment_m, mean_cm,
    std_cm, nstd, max_cm, coverage, min_cm, p5_cm, advance_m_per_min, meets_goal, mean_gap_cm, coverage_gap, fixed,
    increments: the candidates (m)}; numbers None when the section deposits nothing."""
    from shotsim import compile_cache

    y_range = tuple(float(v) for v in sim.scene.y_range)
    if increment is not None:
        incs = np.array([check_increment(increment, y_range, traj.y0)])
    hj = jnp.asarray(h, jnp.float32)
    y_lo, y_hi = (float(v) for v in compile_cache.call(_section_bounds, hj, sim.dev.face_y))
    keys = ("increment_m",) + METRIC_NAMES + RULE_METRICS + ("advance_m_per_min", "meets_goal", "mean_gap_cm",
                                                            "coverage_gap")
    if not (math.isfinite(y_lo) and math.isfinite(y_hi)):
        return {**{k: None for k in keys}, "fixed": increment is not None, "increments": []}
    if increment is None:
        top = min(y_hi - y_lo, max_increment(y_range, traj.y0))
        incs = default_increments(top) if top >= 0.1 else np.array([max(top, 0.01)])
    plan = lining_plan(sim, incs, centre_m=traj.y0, reach_m=lining_reach(y_lo, y_hi, traj.y0))
    lin = compile_cache.call(lining_metrics, plan, hj)                          # a stored executable (CLI)
    best = choose_increment({k: np.asarray(v) for k, v in lin.items()}, goal, xp=np)
    out = {k: float(best[k]) for k in ("increment_m",) + METRIC_NAMES + RULE_METRICS + ("mean_gap_cm", "coverage_gap")}
    out["increment_m"] = round(out["increment_m"], 6)
    out["advance_m_per_min"] = float(advance_m_per_min(out["increment_m"], projection_time_s))
    out["meets_goal"] = bool(best["meets_goal"])
    out = {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in out.items()}
    return {**{k: out[k] for k in keys}, "fixed": increment is not None, "increments": [float(x) for x in incs]}
