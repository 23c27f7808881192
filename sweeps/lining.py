"""The lining columns of sweep rows (shotsim.lining, docs/lining.md): per set, the steady-state
lining of a run of its sections at the increment that best meets the goal, computed per batch on the
heightmaps the batch has just simulated (jitted, the sets vmapped and sharded over the devices like the
simulation), with ONE `LiningSetup` per sweep so that every batch shares one plan and one compilation.

Columns (float64, `LINING_COLUMNS`): lining_mean_cm, lining_std_cm, lining_nstd, lining_max_cm,
lining_coverage (the lining metrics at the chosen increment), increment_m (m) and advance_m_per_min
(= increment / projection time x 60); for the requirement rules (shotsim.goal), lining_min_cm (the thinnest judged
window face) and lining_p5_cm (the 5th percentile, shotsim.lining.rule_metrics) at the same increment; with
a design line (the sweep's goal's, `LiningSetup.design`) against each face's target max(t_min, overbreak + D)
(shotsim.goal.Goal.face_target_cm, shotsim.lining.target_metrics): lining_below_target (share of the window
faces thinner than their target), lining_missing_cm and lining_excess_cm (mean thickness missing below the
targets and sprayed beyond them, cm); NaN without a design line. Where no increment meets the goal they are the metrics of the one that
misses it least (shotsim.lining.choose_increment); a set that deposits nothing has NaN metrics.

The setup is built on the driver before the first batch from the sweep's trajectories alone (no
simulation): the period's centre is the middle of the sets' y0, the copies' reach a bound on every layer's
extent (`LAYER_MARGIN_M` beyond the path), the increment grid `shotsim.lining.default_increments` up to a
bound on the widest section (`FOOTPRINT_M` beyond the path) and no wider than the mesh allows around the
centre; or the one increment of `--increment DY`. A set whose layer nevertheless reaches beyond the reach
is recomputed with a reach from its own section bounds (a second compilation, rare).
"""
from __future__ import annotations

import dataclasses
import functools
import threading
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from shotsim.goal import Goal
from shotsim.lining import check_increment, max_increment

LINING_BASE_COLUMNS = ("lining_mean_cm", "lining_std_cm", "lining_nstd", "lining_max_cm", "lining_coverage",
                       "increment_m", "advance_m_per_min")
LINING_RULE_COLUMNS = ("lining_min_cm", "lining_p5_cm")    # the requirement rules' (shotsim.lining.RULE_METRICS)
LINING_TARGET_COLUMNS = ("lining_below_target", "lining_missing_cm", "lining_excess_cm")  # a design line's
LINING_COLUMNS = LINING_BASE_COLUMNS + LINING_RULE_COLUMNS + LINING_TARGET_COLUMNS
LAYER_MARGIN_M = 0.30   # the deposit reaches < 0.29 m beyond the path on the default tunnel (tests/test_lining.py)
FOOTPRINT_M = 0.234     # its half-width beyond the path on a perpendicular wall at 1.5 m (shotsim.objective)


@dataclasses.dataclass(frozen=True)
class LiningSetup:
    """What a sweep's lining columns depend on (stored in sweep.json's identity): the increment grid (m;
    one value when fixed), the period's centre and the copies' reach (m), and the goal of the chooser (the
    shotsim.goal.Goal's mean target +- tol, cm, and minimum coverage, Goal.chooser_key; None: no rule)."""

    increments: tuple
    centre_m: float
    reach_m: float
    target_mean_cm: float | None = 5.0
    tol_cm: float = 0.5
    min_coverage: float | None = 0.9
    fixed: bool = False
    design: tuple | None = None          # (line, design thickness cm, t_min cm): the targets of the target columns

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["increments"] = [float(x) for x in self.increments]
        if self.design is None:
            d.pop("design")                  # the identity of a sweep without a design line stays as it was
        else:
            d["design"] = list(self.design)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "LiningSetup":
        design = d.get("design")
        return cls(**{**d, "increments": tuple(float(x) for x in d["increments"]),
                      "design": None if design is None else tuple(design)})

    def goal(self) -> Goal:
        """The chooser's goal (shotsim.goal.Goal: these rules, least nstd)."""
        return Goal.of(self.target_mean_cm, self.tol_cm, self.min_coverage)


def layer_extent(trajs, margin_m: float = LAYER_MARGIN_M):
    """A priori y bounds (m, (B,) each) of the layers of trajectories: the path's y range (y0 -+ (h_dist / 2 for
    a zigzag + radius for circles)) widened by margin_m."""
    half = np.array([margin_m + (t.radius if t.has_circles else 0.0) + (0.5 * t.h_dist if t.is_zigzag else 0.0)
                     for t in trajs])
    y0 = np.array([t.y0 for t in trajs], np.float64)
    return y0 - half, y0 + half


def setup_for(scene, trajs, *, goal: Goal = Goal(), increment: float | None = None,
              extra_increments=()) -> LiningSetup:
    """The LiningSetup of a sweep over `trajs` on `scene`: see the module docstring. goal: a shotsim.goal.Goal
    (default the report's): its mean target, tolerance and coverage (Goal.chooser_key) and its design line.
    increment: a fixed increment (m) instead of the grid search (shotsim.lining.LiningError if <= 0 or too wide).
    extra_increments: values added to the grid (a gradient sweep's optimised increments)."""
    from shotsim.lining import default_increments, lining_reach

    trajs = list(trajs)
    y_range = tuple(float(v) for v in scene.y_range)
    y0 = np.array([t.y0 for t in trajs], np.float64)
    centre = float(round(0.5 * (y0.min() + y0.max()), 6))
    lo, hi = layer_extent(trajs)
    reach = lining_reach(lo, hi, centre)
    if increment is not None:
        incs, fixed = (check_increment(increment, y_range, centre),), True
    else:
        wlo, whi = layer_extent(trajs, FOOTPRINT_M)
        top = min(float(np.max(whi - wlo)), max_increment(y_range, centre))
        grid = default_increments(top) if top >= 0.1 else np.array([max(top, 0.01)])
        extra = [float(x) for x in extra_increments if 0 < float(x) <= max_increment(y_range, centre)]
        incs, fixed = tuple(sorted(set(np.round(np.concatenate([grid, extra]), 6).tolist()))), False
    target, tol, cov = goal.chooser_key()
    design = None if goal.design is None else (goal.design.source, float(goal.design.thickness_cm), goal.min_cm)
    return LiningSetup(increments=incs, centre_m=centre, reach_m=round(float(reach), 6), fixed=fixed,
                       target_mean_cm=target, tol_cm=tol, min_coverage=cov, design=design)


def _plan(sim, setup: LiningSetup, reach_m: float | None = None):
    from shotsim.lining import lining_plan

    return lining_plan(sim, np.asarray(setup.increments), centre_m=setup.centre_m,
                       reach_m=setup.reach_m if reach_m is None else reach_m)


CHUNK_SETS = 32          # sets per lining call (the sets are the minor axis: 32 already fill it on a CPU)


@functools.partial(jax.jit, static_argnames=("goal",))
def _columns(plan, h, projection_time_s, target_m=None, *, goal: Goal):
    """The lining columns of a chunk of sets: h (B, nf) m sorted order, projection_time_s (B,) s, target_m
    (nf,) m sorted order or None (no design line: NaN target columns); goal: the chooser's (static). Returns
    dict of (B,): the chosen increment's metrics, advance, in_reach."""
    from shotsim.lining import RULE_METRICS, TARGET_METRICS, advance_m_per_min, choose_increment, lining_metrics

    lin = lining_metrics(plan, h, target_m=target_m)
    best = choose_increment(lin, goal)
    out = {"lining_" + k: best[k] for k in ("mean_cm", "std_cm", "nstd", "max_cm", "coverage")}
    out.update({"lining_" + k: best[k] for k in RULE_METRICS})
    nan = jnp.full_like(best["mean_cm"], jnp.nan)
    out.update({"lining_" + k: best[k] if target_m is not None else nan for k in TARGET_METRICS})
    out.update(increment_m=best["increment_m"], advance_m_per_min=advance_m_per_min(best["increment_m"], projection_time_s),
               in_reach=lin["in_reach"])
    return out


@functools.partial(jax.jit, static_argnames=("goal", "chunk"))
def _columns_of_rows(plan, rows, start, n_first, more, more_start, projection_time_s, target_m=None, *, goal: Goal,
                     chunk: int):
    """`_columns` of a chunk of `chunk` layers taken from two row arrays (m, nf) m on one device: row i < n_first
    is rows[start + i], row n_first + j is more[more_start + j] (the tail of another device's shard moved here:
    short pieces packed into one chunk), a row past either's end an empty layer (start, n_first, more_start
    traced): one compilation per shard shape, whatever the batch. A row's columns do not depend on the other
    rows of its chunk, nor on its place in it (the sets are the chunk's minor axis)."""
    i = jnp.arange(chunk)
    m = rows.shape[0]
    ia, ib = start + i, more_start + i - n_first
    first = i < n_first
    h = jnp.where(first[:, None], rows[jnp.clip(ia, 0, m - 1)], more[jnp.clip(ib, 0, m - 1)])
    h = jnp.where((jnp.where(first, ia, ib) < m)[:, None], h, 0.0)
    return _columns.__wrapped__(plan, h, projection_time_s, target_m, goal=goal)


class _Chunk(NamedTuple):
    """One lining call on a device: the first part rows[start:start + n] (out rows out, out + n), then, packed
    behind it, more[more_start:more_start + n_more] (out rows out_more, ...; n_more 0: none)."""

    device: object
    rows: object
    start: int
    n: int
    out: int
    more: object = None
    more_start: int = 0
    n_more: int = 0
    out_more: int = 0


def pack_chunks(pieces, chunk: int) -> list:
    """The device chunks of pieces (device, rows, r0, n real rows): each piece's full chunks where it lies, then
    its short tail paired with the longest other tail that fits beside it in one chunk (on the device of the
    longer of the two; the other's rows are moved there): a batch of short pieces computes fewer chunks.
    Returns a list of _Chunk (more: the rows of the other piece, still on its own device)."""
    out, tails = [], []
    for d, rows, r0, n_real in pieces:
        full = n_real - n_real % chunk
        out += [_Chunk(d, rows, a, chunk, r0 + a) for a in range(0, full, chunk)]
        if n_real > full:
            tails.append((d, rows, r0 + full, full, n_real - full))
    tails.sort(key=lambda x: -x[4])
    while tails:
        d, rows, r, a, n = tails.pop(0)
        k = next((j for j, t in enumerate(tails) if t[4] + n <= chunk), None)
        if k is None:
            out.append(_Chunk(d, rows, a, n, r))
        else:
            _, rows_b, r_b, a_b, n_b = tails.pop(k)
            out.append(_Chunk(d, rows, a, n, r, rows_b, a_b, n_b, r_b))
    return out


class LiningColumns:
    """The lining columns of batches on one Simulator for one LiningSetup (the plan built once).

    Call with h (B, nf) m sorted face order (numpy), projection_time_s (B,) s and the §6 section bounds
    y_lo, y_hi (B,) m (for the rare set beyond the reach): dict LINING_COLUMNS -> (B,) float64. The sets go
    in chunks of CHUNK_SETS (one compilation; a short chunk filled with empty layers), the chunks
    round-robin over the devices (asynchronous dispatch: the devices work at once; on a CPU faster than one
    shard_map over forced host devices, docs/lining.md); layers left on the devices are computed where they
    lie, the short tails of two devices' shards packed into one chunk (`pack_chunks`)."""

    def __init__(self, sim, setup: LiningSetup, *, n_devices: int | None = None, chunk: int = CHUNK_SETS):
        self.sim, self.setup = sim, setup
        self.devices = jax.local_devices()[:n_devices or jax.local_device_count()]
        self.plan = _plan(sim, setup)
        self.chunk = int(chunk)
        self.goal = setup.goal()
        self.target_m = None if setup.design is None else face_target_m(sim, setup.design)
        self._targets: dict = {}
        self._plans: dict = {}
        self._warming: threading.Thread | None = None

    def _target_on(self, d):
        """target_m on device d (None without a design line)."""
        if self.target_m is None:
            return None
        if d not in self._targets:
            self._targets[d] = jax.device_put(self.target_m, d)
        return self._targets[d]

    def _plan_on(self, plan, d):
        """plan on device d (self.plan's copies are kept: one transfer per device per sweep)."""
        if plan is not self.plan:
            return jax.device_put(plan, d)
        if d not in self._plans:
            self._plans[d] = jax.device_put(plan, d)
        return self._plans[d]

    def warm_up(self, rows_per_device: int, on_done=None) -> None:
        """Compile the device path for shards of rows_per_device rows (Simulator.run_many's per_device) on
        every device, in a background thread: XLA compiles while the sets are sized and the kernel compiles,
        on the core those leave idle. The first call waits for it. on_done(): called in that thread at its end."""
        nf = int(self.plan.face_y.shape[0])

        def work():        # empty layers made the way shotsim.simulate.simulate_many makes its output (a
            # jitted shard_map over the devices, axis "d"), so that their types and shardings are the same
            device_mesh = Mesh(np.array(self.devices), ("d",))
            zeros = lambda: jnp.zeros((int(rows_per_device), nf), jnp.float32)
            empty = jax.jit(jax.shard_map(zeros, mesh=device_mesh, in_specs=(), out_specs=PartitionSpec("d")))()
            for sh in empty.addressable_shards:
                t = jax.device_put(np.ones(self.chunk, np.float32), sh.device)
                jax.block_until_ready(_columns_of_rows(self._plan_on(self.plan, sh.device), sh.data, np.int32(0),
                                                       np.int32(self.chunk), sh.data, np.int32(0), t,
                                                       self._target_on(sh.device), goal=self.goal, chunk=self.chunk))

        def quietly():     # an error here (out of memory, say) is met again, and reported, by the first call
            try:
                work()
            except Exception:          # noqa: BLE001
                pass
            if on_done is not None:
                on_done()

        self._warming = threading.Thread(target=quietly, name="lining-warm-up", daemon=True)
        self._warming.start()

    def wait(self) -> None:
        """Wait for `warm_up`'s compilation (if any) to finish: before the first call, and before a sweep
        stops (so that no compilation is still running in the background when the process exits)."""
        if self._warming is not None:
            self._warming.join()
            self._warming = None

    def _dispatch(self, plan, pieces, t_rows):
        """The columns of rows given as pieces (device, rows (m, nf) numpy or on that device, first row r0,
        n real rows), in chunks of self.chunk sets on the piece's device; t_rows: (N,) s per row. Hands every
        chunk to its device and returns collect() -> dict of (N,) (waits for them). Fixed shapes, so that no
        batch compiles anything new: a host chunk is padded with empty layers in numpy; device chunks are cut
        inside the jit (`_columns_of_rows`), the short tails of two pieces packed into one (`pack_chunks`)."""
        C, pending = self.chunk, []
        plans = {d: self._plan_on(plan, d) for d in {p[0] for p in pieces}}
        host = [p for p in pieces if isinstance(p[1], np.ndarray)]
        for d, rows, r0, n_real in host:
            for a in range(0, n_real, C):
                n = min(C, n_real - a)
                tp = np.ones(C, np.float32)
                tp[:n] = t_rows[r0 + a:r0 + a + n]
                hp = rows[a:a + n] if n == C else np.pad(rows[a:a + n], ((0, C - n), (0, 0)))
                o = _columns(plans[d], jax.device_put(hp, d), jax.device_put(tp, d), self._target_on(d), goal=self.goal)
                pending.append((((r0 + a, n, 0),), o))
        moved = {}
        for c in pack_chunks([p for p in pieces if not isinstance(p[1], np.ndarray)], C):
            tp = np.ones(C, np.float32)
            tp[:c.n] = t_rows[c.out:c.out + c.n]
            tp[c.n:c.n + c.n_more] = t_rows[c.out_more:c.out_more + c.n_more]
            more = c.rows
            if c.n_more:
                if id(c.more) not in moved:            # a whole shard, moved once, placed as rows is (no compilation)
                    moved[id(c.more)] = jax.device_put(c.more, c.rows.sharding)
                more = moved[id(c.more)]
            o = _columns_of_rows(plans[c.device], c.rows, np.int32(c.start), np.int32(c.n), more,
                                 np.int32(c.more_start), jax.device_put(tp, c.device), self._target_on(c.device),
                                 goal=self.goal, chunk=C)
            pending.append((((c.out, c.n, 0), (c.out_more, c.n_more, c.n)), o))

        def collect():
            got = jax.device_get([o for _, o in pending])
            out = {key: np.zeros(len(t_rows), np.asarray(v).dtype) for key, v in got[0].items()}
            for (parts, _), o in zip(pending, got):
                for a, n, off in parts:
                    for key in out:
                        out[key][a:a + n] = np.asarray(o[key])[off:off + n]
            return out
        return collect

    def _host_pieces(self, h):
        """h (B, nf) numpy as _dispatch's pieces: chunks round-robin over the devices."""
        C, nd = self.chunk, len(self.devices)
        return [(self.devices[k % nd], h[a:a + C], a, min(C, h.shape[0] - a))
                for k, a in enumerate(range(0, h.shape[0], C))]

    def _run(self, plan, h, t):
        """The columns of h (B, nf) numpy (waited for)."""
        return self._dispatch(plan, self._host_pieces(h), t)()

    def _run_on_devices(self, plan, dh, t):
        """A DeviceHeightmaps: each device's rows where they lie (no copy to the host), only as far as its
        last real row (the empty places after it are skipped: a short batch costs what it holds). Returns
        collect() -> results in the order of dh.pos."""
        t_rows = np.ones(dh.h.shape[0], np.float32)
        t_rows[dh.pos] = t
        pieces = []
        for sh in dh.h.addressable_shards:
            r0 = sh.index[0].start or 0
            mine = dh.pos[(dh.pos >= r0) & (dh.pos < r0 + sh.data.shape[0])]
            if mine.size:
                pieces.append((sh.device, sh.data, r0, int(mine.max()) - r0 + 1))
        collect = self._dispatch(plan, pieces, t_rows)
        return lambda: {k: v[dh.pos] for k, v in collect().items()}

    def __call__(self, h, projection_time_s, y_lo=None, y_hi=None) -> dict:
        """h: (B, nf) numpy, or a shotsim.simulate.DeviceHeightmaps (Simulator.run_many(heightmaps=Heightmaps.DEVICE):
        the lining is computed on the devices that hold the layers; the same values). `start(...)()`."""
        return self.start(h, projection_time_s, y_lo, y_hi)()

    def start(self, h, projection_time_s, y_lo=None, y_hi=None):
        """`__call__` in two halves: the layers' chunks are handed to the devices now (asynchronous dispatch;
        work handed to a device later runs after them) and the returned finish() -> dict waits for them
        (and recomputes the rare set beyond the reach)."""
        from shotsim.simulate import DeviceHeightmaps

        self.wait()
        t = np.asarray(projection_time_s, np.float32)
        if isinstance(h, DeviceHeightmaps):
            collect = self._run_on_devices(self.plan, h, t)
            rows_of = lambda idx: np.asarray(h.h[h.pos[idx]])
        else:
            h = np.asarray(h, np.float32)
            collect = self._dispatch(self.plan, self._host_pieces(h), t)
            rows_of = lambda idx: h[idx]
        return lambda: self._finish(collect(), rows_of, t, y_lo, y_hi)

    def _finish(self, out, rows_of, t, y_lo, y_hi) -> dict:
        """The columns (LINING_COLUMNS, float64) from the collected chunks; a set beyond the reach again with
        a reach from its own section bounds y_lo, y_hi (B,) m."""
        from shotsim.lining import lining_reach

        far = ~out.pop("in_reach")
        if far.any() and y_lo is not None:
            lo, hi = np.asarray(y_lo)[far], np.asarray(y_hi)[far]
            ok = np.isfinite(lo) & np.isfinite(hi)
            if ok.any():
                idx = np.flatnonzero(far)[ok]
                again = self._run(_plan(self.sim, self.setup, lining_reach(lo[ok], hi[ok], self.setup.centre_m)),
                                  rows_of(idx), t[idx])
                again.pop("in_reach")
                for k in again:
                    out[k][idx] = again[k]
        out = {k: np.asarray(out[k], np.float64) for k in LINING_COLUMNS}
        out["increment_m"] = np.round(out["increment_m"], 6)        # the grid's value, not its float32
        return out


def face_target_m(sim, design: tuple) -> np.ndarray:
    """(nf,) float32 m, sorted face order: each face's target max(t_min, overbreak + D) on sim's scene for a
    LiningSetup.design (line, D cm, t_min cm): planner.design_line's overbreak of the face centroids."""
    from planner.design_line import design_polyline, overbreak_m
    from shotsim.device import to_sorted_order
    from shotsim.goal import DesignLine, Goal, Rule

    line, d_cm, t_min = design
    goal = Goal(rules=(Rule("min_cm", ">=", float(t_min)),), design=DesignLine(line, float(d_cm)))
    ob = overbreak_m(sim.scene.face_centroids, design_polyline(goal.design))
    return np.asarray(to_sorted_order(sim.dev, goal.face_target_cm(ob) / 100.0), np.float32)


class NoColumns:
    """NaN lining columns (the `lining=False` baseline of sweeps.engine: nothing computed); LiningColumns' calls."""

    def __call__(self, h, projection_time_s, y_lo=None, y_hi=None) -> dict:
        n = len(np.asarray(projection_time_s))
        return {k: np.full(n, np.nan) for k in LINING_COLUMNS}

    def start(self, h, projection_time_s, y_lo=None, y_hi=None):
        out = self(h, projection_time_s)
        return lambda: out

    def wait(self) -> None:
        pass


no_columns = NoColumns()


def _box_extent(base, box: dict, margin_m: float):
    """(y0 lo, y0 hi, half-width bound) of a gradient sweep's layers over its box {name: (lo, hi)}."""
    def top(name):
        return float(box[name][1]) if name in box else float(getattr(base, name))

    y0 = box.get("y0", (base.y0, base.y0))
    half = margin_m + (top("radius") if base.has_circles else 0.0) + (0.5 * top("h_dist") if base.is_zigzag else 0.0)
    return float(y0[0]), float(y0[1]), half


def increment_box(scene, base, box: dict) -> tuple:
    """The default increment box (m) of a gradient sweep's lining objective: 0.10 m up to a bound on the
    widest section over the box (the path's y extent + FOOTPRINT_M each side), no wider than the mesh
    allows around the box's middle y0. base: the Trajectory of the fixed values; box {name: (lo, hi)}."""
    a, b, half = _box_extent(base, box, FOOTPRINT_M)
    top = min(2.0 * half, max_increment(tuple(scene.y_range), 0.5 * (a + b)))
    return (INCREMENT_LO_M, round(max(top, INCREMENT_LO_M + 0.05), 3))


INCREMENT_LO_M = 0.10


def box_plan(sim, base, box: dict):
    """The shotsim.lining plan of a gradient sweep: one increment anywhere in box["increment"] (widened by
    1 mm each side, so that the sigmoid's float32 ends stay inside), centred on the middle of the y0 range,
    the copies reaching every layer of the box. shotsim.lining.LiningError if the widest period leaves the mesh."""
    from shotsim.lining import lining_plan, lining_reach

    a, b, half = _box_extent(base, box, LAYER_MARGIN_M)
    c = 0.5 * (a + b)
    lo, hi = (float(x) for x in box["increment"])
    check_increment(hi + 1e-3, tuple(sim.scene.y_range), c, flag="the increment box's top")
    return lining_plan(sim, box=(max(lo - 1e-3, 1e-3), hi + 1e-3), centre_m=c,
                       reach_m=lining_reach(a - half, b + half, c))
