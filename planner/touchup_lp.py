"""The touch-up's sizing as a linear programme (planner.touchup step 5, docs/calibrate.md "Touch-up"): the least
concrete pumped whose layer delivers the deficit map and meets the requirement, in the layer's linear model.

The layer a touch-up adds is linear in its dwell coefficients x (k,) (planner.touchup: the dwell of each knot
of each pass, 1 = the pass at UNIT_SPEED_MPS and the flow asked for): added = G x, G (nf, k) m per unit dwell.
The programme, every row a volume (litres) so that its tolerances mean the same on every row:

    minimise   cost . x + PENALTY sum(slack)
    such that  W_i . (G x) + slack_i >= rhs_i      (the rows of `rule_rows` with sign +1)
               W_i . (G x) - slack_i <= rhs_i      (sign -1: an upper bound, a max rule)
               lo <= x <= hi, slack >= 0

cost (k,): the volume pumped per unit dwell. The slacks keep it feasible whatever the rows ask for: a row no
pass can satisfy (a thin cell out of every raster's reach) costs PENALTY per litre short and the rest of the
plan is still the least concrete; the caller reads the slacks (and judges the layer) to see whether the rows
were met. Solved by HiGHS (scipy.optimize.linprog).

The rows (`rule_rows`), a measured layer m (nf,) m over the judged faces (mask, measured):
1. The deficit: each patch's faces (planner.touchup.patches) get at least their deficit volume,
   sum a_f (G x)_f >= sum a_f d_f (d the deficit map; kind "patch", a rule's penalty); and so does each thin
   cell of planner.touchup.patch_cells (kind "deficit", DEFICIT_PENALTY: the deficit delivered where it is at
   the resolution of those cells, PATCH_CELL_M, while that wastes less than it fills, not only on average
   over the patch).
2. The minimum rule `min_cm >= lo`: judged per m², each 1 m² cell of planner.layer_cells.cell_layer that the
   requirement judges (enough of its area measured) reaches lo + margin on its area-weighted mean; judged per
   face or over the part, each face below lo + margin reaches it.
3. The mean rule (`mean_cm >=`, or the lower edge of `mean_cm within`): the area-weighted mean of the judged
   faces reaches it plus MEAN_MARGIN_SHARE of the margin; the upper edge of `within` bounds it (sign -1).
4. The max rule `max_cm <= hi` (no lumps): per m² cell or per face as it is judged, hi - margin, on the cells
   or faces that hold it before the touch-up (a lump already there is not the touch-up's to remove).
A row that already holds before the touch-up (rhs <= 0 for a lower bound) is left out.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from shotsim.errors import InputError

PENALTY = 1.0e3          # cost of a litre short on a rule's row, against a litre pumped
DEFICIT_PENALTY = 1.2    # cost of a litre short on a deficit row: delivered while at least 2/3 of what it
                         # pumps more fills cells that are short
LITRE = 1.0e3            # rows and costs in litres (m^3 x LITRE)
SMOOTH_COST = 0.1        # cost of a unit of dwell difference between neighbouring knots, a share of their cost
MEAN_MARGIN_SHARE = 0.1  # the mean rule's margin, a share of the others' (a mean over the wall is robust)


class ProgrammeError(InputError):
    """The programme could not be solved (HiGHS's status; one line)."""


class Rows(NamedTuple):
    """W: scipy.sparse csr (r, nf) m² face weights of each row; rhs (r,) m^3; sign (r,) +1 (>=) or -1 (<=);
    kind (r,) str: "deficit", "min", "mean" or "max"."""
    W: object
    rhs: np.ndarray
    sign: np.ndarray
    kind: np.ndarray


def _cell_rows(cell, areas, ok, values, rhs_per_cell):
    """Rows over groups (cell (nf,) int, -1 none) of the faces ok (nf,) bool: W the faces' areas, rhs per cell."""
    from scipy import sparse

    sel = np.flatnonzero(ok & (cell >= 0))
    n = int(cell.max()) + 1 if sel.size else 0
    W = sparse.csr_matrix((areas[sel], (cell[sel], sel)), shape=(n, len(areas)))
    return W, rhs_per_cell(np.bincount(cell[sel], areas[sel], n), np.bincount(cell[sel], areas[sel] * values[sel], n))


def rule_rows(scene, measured_m, mask, goal, deficit_m, patch_cells, patches, *, margin_m: float) -> Rows:
    """The programme's rows (module doc, 1-4) for a measured layer (nf,) m mesh order (NaN: unmeasured) on the
    judged faces mask (nf,) bool, a deficit map (nf,) m (planner.touchup's target minus measured, positive),
    its cells patch_cells (planner.touchup.patch_cells: (cell (nf,), thin)), its patches [(k,) int faces]
    (planner.touchup.patches) and a shotsim.goal.Goal;
    margin_m (m) added to every rule's bound (subtracted from an upper one)."""
    from scipy import sparse

    from planner.layer_cells import cell_layer, face_chart

    a = np.asarray(scene.face_areas, np.float64)
    m = np.asarray(measured_m, np.float64)
    ok = np.asarray(mask, bool) & np.isfinite(m)
    m0 = np.where(ok, m, 0.0)
    blocks = []

    def add(W, rhs, sign, kind):
        keep = rhs > 0 if sign > 0 else rhs >= 0
        if np.any(keep):
            blocks.append((W[np.flatnonzero(keep)], rhs[keep], np.full(int(keep.sum()), sign), kind))

    d = np.asarray(deficit_m, np.float64)
    cell, thin = patch_cells
    W, need = _cell_rows(cell, a, ok, d, lambda area, vol: vol)
    add(W, np.where(thin.reshape(-1)[:W.shape[0]], need, 0.0), +1, "deficit")
    label = np.full(len(a), -1)
    for k, faces in enumerate(patches):
        label[faces] = k
    W, need = _cell_rows(label, a, ok, d, lambda area, vol: vol)
    add(W, need, +1, "patch")
    chart = face_chart(scene.face_centroids, scene.axis_xz)
    cells = cell_layer(m, a, chart, mask=ok)
    for metric, op, kind in (("min_cm", ">=", "min"), ("max_cm", "<=", "max")):
        r = goal.rule(metric, op)
        if r is None:
            continue
        bound = r.value / 100 + (margin_m if op == ">=" else -margin_m)
        sign = +1 if op == ">=" else -1
        if r.judged == "m2":                 # the cells the requirement judges (enough of them measured)
            judged = np.isfinite(np.r_[cells.mean_m, np.nan][cells.cell])
            W, rhs = _cell_rows(np.where(ok & judged, cells.cell, -1), a, ok, m0, lambda area, vol: area * bound - vol)
        else:
            idx = np.flatnonzero(ok)
            W = sparse.csr_matrix((a[idx], (np.arange(idx.size), idx)), shape=(idx.size, len(a)))
            rhs = a[idx] * (bound - m0[idx])
        add(W, rhs, sign, kind)
    area, vol = float(a[ok].sum()), float(np.sum(a[ok] * m0[ok]))
    W1 = sparse.csr_matrix(np.where(ok, a, 0.0)[None, :])
    lo = goal.rule("mean_cm", ">=")
    band = goal.rule("mean_cm", "within")
    mm = MEAN_MARGIN_SHARE * margin_m        # the mean over the whole wall: a margin of 1 mm there is a lot of concrete
    if lo is not None:
        add(W1, np.array([area * (lo.value / 100 + mm) - vol]), +1, "mean")
    if band is not None:
        add(W1, np.array([area * ((band.value - band.tol) / 100 + mm) - vol]), +1, "mean")
        add(W1, np.array([area * ((band.value + band.tol) / 100 - mm) - vol]), -1, "mean")
    if not blocks:
        return Rows(sparse.csr_matrix((0, len(a))), np.zeros(0), np.zeros(0), np.zeros(0, dtype=object))
    return Rows(sparse.vstack([b[0] for b in blocks]).tocsr(), np.concatenate([b[1] for b in blocks]),
                np.concatenate([b[2] for b in blocks]),
                np.concatenate([np.full(len(b[1]), b[3], dtype=object) for b in blocks]))


class Solution(NamedTuple):
    """x (k,) the dwell coefficients; slack (r,) m^3 short on each row; pumped_m3 (cost . x); objective_m3 (the
    programme's: pumped plus the slacks' penalties)."""
    x: np.ndarray
    slack: np.ndarray
    pumped_m3: float
    objective_m3: float


def solve(rows: Rows, G, cost_m3, lo, hi, spill=None, pairs=None) -> Solution:
    """The least-concrete dwell coefficients (module doc): rows (Rows), G scipy.sparse (nf, k) m per unit
    dwell, cost_m3 (k,) m^3 pumped per unit dwell, bounds lo, hi (k,); spill: None or scipy.sparse (m, k) m^3
    per unit dwell, upper-bound rows in the coefficients themselves (<= 0, a rule's penalty: a pass's deposit
    off its patch at most a share of all it deposits); pairs: None or (p, 2) int, neighbouring coefficients
    whose difference costs SMOOTH_COST times their mean cost per unit of it (a smooth dwell among the nearly
    equal solutions: the programme's vertices jump between the bounds). Rows no coefficient reaches are left
    out (their slack is their rhs for a lower bound, 0 for an upper one). ProgrammeError if HiGHS fails."""
    from scipy import sparse
    from scipy.optimize import linprog

    A = (rows.W @ G).tocsr()
    if spill is not None and spill.shape[0]:           # rows in the coefficients themselves: <= 0
        m = spill.shape[0]
        A = sparse.vstack([A, spill]).tocsr()
        rows = rows._replace(rhs=np.r_[rows.rhs, np.zeros(m)], sign=np.r_[rows.sign, -np.ones(m)],
                             kind=np.r_[rows.kind, np.full(m, "spill", dtype=object)])
    A = A * LITRE
    k = A.shape[1]
    live = np.diff(A.indptr) > 0
    slack = np.where((rows.sign > 0) & ~live, rows.rhs, 0.0)
    A, rhs, sign = A[np.flatnonzero(live)], rows.rhs[live] * LITRE, rows.sign[live]
    n = A.shape[0]
    pairs = np.zeros((0, 2), np.int64) if pairs is None else np.asarray(pairs, np.int64).reshape(-1, 2)
    m = len(pairs)
    S = sparse.diags(sign.astype(np.float64)) @ A
    D = sparse.csr_matrix((np.r_[np.ones(m), -np.ones(m)], (np.r_[np.arange(m), np.arange(m)],
                                                             np.r_[pairs[:, 0], pairs[:, 1]])), shape=(m, k))
    Im = sparse.eye(m)
    A_ub = sparse.vstack([sparse.hstack([-S, -sparse.eye(n), sparse.csr_matrix((n, m))]),
                          sparse.hstack([D, sparse.csr_matrix((m, n)), -Im]),
                          sparse.hstack([-D, sparse.csr_matrix((m, n)), -Im])]).tocsc()
    cost = np.asarray(cost_m3, np.float64) * LITRE
    c = np.r_[cost, np.where(rows.kind[live] == "deficit", DEFICIT_PENALTY, PENALTY),
              SMOOTH_COST * 0.5 * (cost[pairs[:, 0]] + cost[pairs[:, 1]])]
    bounds = np.c_[np.r_[lo, np.zeros(n + m)], np.r_[hi, np.full(n + m, np.inf)]]
    res = linprog(c, A_ub=A_ub, b_ub=np.r_[-sign * rhs, np.zeros(2 * m)], bounds=bounds, method="highs")
    if res.status != 0:
        raise ProgrammeError(f"the touch-up's linear programme failed: {res.message}")
    slack[np.flatnonzero(live)] = res.x[k:k + n] / LITRE
    x = np.clip(res.x[:k], lo, hi)
    return Solution(x, slack, float(np.dot(cost_m3, x)), float(res.fun) / LITRE)
