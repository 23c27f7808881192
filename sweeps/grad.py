"""Gradient sweeps (docs/design.md §7): N starts optimised at once (vmapped) on the differentiable
objective of `shotsim.objective` (by default the LINING's, `lining_objective`: the trajectory and the section
increment together; `objective="section"`: one section's), with box constraints by reparametrisation p = lo + (hi - lo) sigmoid(u), an optax
optimiser (adam, or lbfgs with its zoom line search), then an exact evaluation of every end point by the
grid engine (`sweeps.engine.run_sets`: the same Parquet rows, run_ids and provenance as a grid sweep).

Dataset (DIR): sweep.json (kind "grad", identity = path, box, fixed values, objective, the explicit start
points, optimiser settings, mesh, model), DIR/metrics/*.parquet (grid schema, one row per distinct end
point), DIR/grad/*.parquet (one row per start: `start`, run_id of its end point, start_<name> and
end_<name> per free parameter, `iterations`, `objective_trace` (list, one value per evaluated iterate),
`objective_final`, `simulations`, and over `n_phases` pump phases `nstd_phase_mean`, `nstd_phase_max`).
Resumable: a rerun optimises only the starts DIR/grad lacks and evaluates only the end points
DIR/metrics lacks.

Simulation count (what the issue's budget counts): one value_and_grad = 2 simulations (forward +
backward), each line-search trial of lbfgs also 2, each final exact evaluation 1.

Sizes: the objective runs on padded static sizes (polygon vertices, steps). Adam re-measures the current
points before each iteration and grows the sizes on the ladder of `shotsim.simulate.padded` if a path got
longer (so nothing is cut, and shapes change rarely: no recompilation for new values); lbfgs' line search
tries points unknown in advance, so it is sized for the box's longest corner.
"""
from __future__ import annotations

import dataclasses
import json
import os
import time

import numpy as np
import pyarrow as pa

from results import analysis
from results import dataset as reader
from shotsim import Trajectory
from shotsim.errors import InputError
from shotsim.goal import CONCRETE, Goal
from shotsim.objective import ObjectiveSpec, phase_nstd
from sweeps import dataset, engine
from sweeps import lining as lining_mod

# default boxes: the report's Table 1 / Table 2 ranges, and the start height z_start (bench/grad.py: most of
# the gain over the grid); the lining objective adds the increment (INCREMENT, up to the widest section)
Z_START = (0.1, 0.8)
DEFAULT_BOX = {
    "straight": {"speed": (0.05, 0.5), "z_start": Z_START},
    "straight-circles": {"speed": (0.05, 0.5), "radius": (0.05, 0.5), "frequency": (1.0, 10.0), "z_start": Z_START},
    "zigzag": {"speed": (0.1, 0.4), "h_dist": (0.1, 0.4), "v_dist": (0.1, 0.4), "z_start": Z_START},
    "zigzag-circles": {"speed": (0.1, 0.4), "radius": (0.05, 0.2), "frequency": (2.0, 8.0), "h_dist": (0.1, 0.4),
                       "v_dist": (0.1, 0.4), "z_start": Z_START},
}
INCREMENT = "increment"        # the lining's section increment (m): a free parameter, not a Trajectory field
FREE = ("speed", "radius", "frequency", "h_dist", "v_dist", "y0", "z_start", INCREMENT)
OBJECTIVES = ("lining", "section")
OPTIMIZERS = ("adam", "lbfgs")
EDGE = 0.02            # starts are pulled this far (share of the box) inside its faces: sigmoid'(u) > 0
GRAD_DIR = "grad"


class GradError(InputError):
    """A gradient sweep that cannot be run (bad box, bad start source)."""


@dataclasses.dataclass(frozen=True)
class GradConfig:
    """A gradient sweep: the path type, the box ((name, lo, hi), ...), the goal (shotsim.goal.Goal, cm: the
    objective's settings are ObjectiveSpec.of it, its rules choose the best end point), the optimiser and its steps,
    pump phases, the fixed values of the base trajectory ((name, value), ...) and which layer the objective is
    of (objective_kind: "lining", the box then holds INCREMENT, or "section")."""

    path: str
    box: tuple
    goal: Goal
    steps: int = 12
    optimizer: str = "adam"
    learning_rate: float = 0.2
    n_phases: int = 1
    fixed: tuple = ()
    objective_kind: str = "lining"

    KIND = "grad"                   # sweep.json's kind (sweeps.schedule.ScheduleConfig: "schedule")

    @property
    def names(self):
        return tuple(b[0] for b in self.box)

    @property
    def traj_names(self):
        """The free Trajectory parameters (the box's names but the increment)."""
        return tuple(n for n in self.names if n != INCREMENT)

    @property
    def objective(self) -> ObjectiveSpec:
        """The objective's static settings (m), converted once from the goal (ObjectiveSpec.of)."""
        return ObjectiveSpec.of(self.goal)

    def selection_goal(self) -> Goal:
        """The goal the end points are judged by: the goal's rules read for the lining (or, objective_kind
        "section", the whole section), least nstd."""
        return selection_goal(self.goal, self.objective_kind)

    def base(self) -> Trajectory:
        return Trajectory(path=self.path, **dict(self.fixed))

    def point_trajectory(self, point) -> Trajectory:
        """The Trajectory of a box point (d,) in names order (the increment is not a Trajectory field)."""
        return dataclasses.replace(self.base(), **{n: float(v) for n, v in zip(self.names, point) if n != INCREMENT})

    def make_optimiser(self, sim) -> "Optimiser":
        return Optimiser(sim, self)

    def check(self) -> "GradConfig":
        """GradError for an unknown objective, or the lining objective without an increment in the box; the
        goal's GoalError for a goal the objective cannot take."""
        if self.objective_kind not in OBJECTIVES:
            raise GradError(f"objective must be one of {', '.join(OBJECTIVES)}, got {self.objective_kind!r}")
        if (self.objective_kind == "lining") != (INCREMENT in self.names):
            raise GradError("the lining objective needs the increment in the box, the section objective none")
        self.goal.objective_terms()                 # GoalError: a goal the objective cannot take
        return self


def selection_goal(goal: Goal, objective_kind: str = "lining") -> Goal:
    """goal's rules, least nstd (least concrete_m3_per_m for a least-concrete goal), read for the lining
    (objective_kind "lining") or the whole section: how a gradient sweep's rows are judged (its starts from a
    grid, its best end point)."""
    from shotsim.goal import CONCRETE

    return dataclasses.replace(goal, minimise=CONCRETE if goal.minimise == CONCRETE else "nstd", target=None,
                               part=analysis.LINING if objective_kind == "lining" else "3/3")


def make_box(path: str, overrides: dict | None = None, *, increment: tuple | None = None) -> tuple:
    """The box of a path type: DEFAULT_BOX, plus the lining's increment (lo, hi) m when given (last), with
    overrides {name: (lo, hi)}; raises GradError."""
    if path not in DEFAULT_BOX:
        raise GradError(f"path must be one of {', '.join(DEFAULT_BOX)}, got {path!r}")
    box = dict(DEFAULT_BOX[path])
    if increment is not None:
        box[INCREMENT] = tuple(float(x) for x in increment)
    for name, (lo, hi) in (overrides or {}).items():
        if name not in FREE:
            raise GradError(f"--box {name}: not a continuous trajectory parameter (one of {', '.join(FREE)})")
        box[name] = (float(lo), float(hi))
    for name, (lo, hi) in box.items():
        if not (np.isfinite(lo) and np.isfinite(hi)) or not lo < hi:
            raise GradError(f"empty box for {name}: [{lo:g}, {hi:g}] (need lo < hi)")
    if INCREMENT in box and not box[INCREMENT][0] > 0:
        raise GradError(f"--box increment={box[INCREMENT][0]:g}:{box[INCREMENT][1]:g}: the increment must be > 0 m")
    return tuple((n, lo, hi) for n, (lo, hi) in box.items())


def parse_box(items) -> dict:
    """["speed=0.1:0.5", ...] -> {"speed": (0.1, 0.5)}; raises GradError."""
    out = {}
    for it in items or ():
        try:
            name, rng = it.split("=", 1)
            lo, hi = (float(x) for x in rng.split(":"))
        except ValueError:
            raise GradError(f"--box {it!r}: expected NAME=LO:HI, e.g. speed=0.1:0.5") from None
        out[name.strip().replace("-", "_")] = (lo, hi)
    return out


def random_starts(box, n: int, seed: int = 0) -> np.ndarray:
    """(n, d) points uniform in the box."""
    rng = np.random.default_rng(seed)
    lo = np.array([b[1] for b in box])
    hi = np.array([b[2] for b in box])
    return lo + (hi - lo) * rng.uniform(EDGE, 1 - EDGE, size=(n, len(box)))


def starts_from_grid(grid_dir: str, path: str, n: int, goal: Goal, box, objective_kind: str = "lining"):
    """The best n rows of a grid dataset of the same path type. A least-concrete goal with the speed in the box:
    the rows of least concrete per metre once slowed (or sped up) to meet its mean and min rules
    (`least_concrete_starts`, each at its scaled speed). Otherwise rows meeting the goal's rules (selection_goal:
    of the lining or the section) by nstd first, then the rest by the objective's penalties (the mean's
    relative miss of the goal's target, the coverage's shortfall; without a mean target, Goal.miss). The increment of a start is its row's
    `increment_m`. Returns ((n, d) start points in the box, fixed: {name: value} of the best row's other
    parameters). Raises GradError if DIR holds no compatible dataset (a dataset without the lining columns
    for the lining objective)."""
    names = [b[0] for b in box]
    cols = ["increment_m" if k == INCREMENT else k for k in names]
    goal = selection_goal(goal, objective_kind)
    tgt, min_cov = goal.target_mean_cm, goal.min_coverage
    mean_c, cov_c, nstd_c = (analysis.metric_column(m, goal.part) for m in ("mean_cm", "coverage", "nstd"))
    try:
        table = reader.read(grid_dir)
        if table.num_rows == 0:
            raise GradError(f"--from {grid_dir}: no sweep dataset there (no metrics/*.parquet)")
        table = analysis.filter_rows(table, [("path", "==", path)])
        for k in cols + [nstd_c, mean_c, cov_c]:
            analysis.values(table, k)
        if table.num_rows and goal.part == analysis.LINING:
            analysis.check_lining(table)
    except reader.DatasetError as e:
        raise GradError(f"--from {grid_dir}: not a compatible sweep dataset ({e})") from None
    if table.num_rows == 0:
        raise GradError(f"--from {grid_dir}: the dataset has no {path} rows")
    scaled = (least_concrete_starts(table, goal, n) if goal.minimise == CONCRETE and "speed" in names
              and "concrete_m3_per_m" in table.column_names else None)
    if scaled is not None:
        return _starts(scaled, names, cols, box)
    good = analysis.candidates(table, goal).to_pylist()
    ok = analysis.meets(table, goal) | ~np.isfinite(analysis.values(table, nstd_c))
    rest = [r for r, skip in zip(table.to_pylist(), ok) if not skip]
    if tgt is not None and min_cov is not None:
        rest.sort(key=lambda r: (abs(r[mean_c] - tgt) / tgt) ** 2 + max(min_cov - r[cov_c], 0.0) ** 2)
    elif rest:                                    # other rules (a least-concrete goal's): by the total miss
        miss = goal.miss(analysis.metric_getter(pa.Table.from_pylist(rest), goal)) + np.zeros(len(rest))
        rest = [rest[i] for i in np.argsort(np.nan_to_num(miss, nan=np.inf), kind="stable")]
    return _starts((good + rest)[:n], names, cols, box)


def _starts(good: list, names, cols, box):
    """(start points (n, d) of rows `good` clipped into the box, the best row's other parameters)."""
    pts = np.array([[r[k] for k in cols] for r in good], np.float64)
    lo = np.array([b[1] for b in box])
    hi = np.array([b[2] for b in box])
    skip = set(names) | {"path"}
    fixed = {f.name: good[0][f.name] for f in dataclasses.fields(Trajectory)       # rows written before a
             if f.name not in skip and f.name in good[0]}                            # field: its default
    return np.clip(pts, lo + EDGE * (hi - lo), hi - EDGE * (hi - lo)), fixed


SCALABLE = ("mean_cm", "min_cm")       # thickness rules a constant-speed layer meets by its speed (~ 1 / speed)


def speed_scale(table: pa.Table, goal: Goal):
    """(n,) k of each row: the layer of a constant-speed set scales as 1 / speed (the deposit is linear in the
    volume sprayed per metre of path), so the row meets goal's `>=` mean and min rules (read for goal.part, per
    part) at speed / k, k = max over those rules of bound / value (< 1: slack, a faster speed meets them; inf
    where a value is 0). None when the goal has no rule or another kind of rule (nothing to scale by)."""
    rules = goal.rules
    if not rules or any(r.metric not in SCALABLE or r.op != ">=" for r in rules):
        return None
    part = dataclasses.replace(goal, rules=tuple(dataclasses.replace(r, judged="part") for r in rules))
    get = analysis.metric_getter(table, part)
    k = np.zeros(table.num_rows)
    for r in rules:
        v = np.asarray(get(r.metric), np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.maximum(k, np.where(v > 0, r.value / v, np.inf))
    return np.where(np.isfinite(k), k, np.inf)


def least_concrete_starts(table: pa.Table, goal: Goal, n: int):
    """The n rows of least concrete per metre once scaled in speed to meet goal's rules (`speed_scale`: k x
    concrete_m3_per_m), each with its speed set to speed / k, speed_scale k and concrete_m3_per_m k times the
    row's: [row dicts], or None when the rules cannot be met by scaling (then the rows are ranked as for any
    goal)."""
    k = speed_scale(table, goal)
    if k is None or not np.isfinite(k).any():
        return None
    cost = k * np.asarray(analysis.values(table, "concrete_m3_per_m"), np.float64)
    order = [i for i in np.argsort(np.nan_to_num(cost, nan=np.inf), kind="stable") if np.isfinite(cost[i])][:n]
    if not order:                      # no row with concrete columns (a dataset before format 3)
        return None
    rows = table.to_pylist()
    return [dict(rows[i], speed=float(rows[i]["speed"]) / float(k[i]), speed_scale=float(k[i]),
                 concrete_m3_per_m=float(cost[i])) for i in order]


def parse_fixed(items) -> dict:
    """["dt=0.5", ...] -> {"dt": 0.5}; raises GradError."""
    names = {f.name for f in dataclasses.fields(Trajectory)} - {"path"}
    out = {}
    for it in items or ():
        name, _, v = it.partition("=")
        name = name.strip().replace("-", "_")
        if name not in names:
            raise GradError(f"--fixed {it!r}: not a trajectory parameter")
        try:
            out[name] = int(v) if name == "points_per_circle" else float(v)
        except ValueError:
            raise GradError(f"--fixed {it!r}: expected NAME=NUMBER") from None
    return out


def drop_fixed(box: tuple, fixed: dict, overrides: dict | None = None) -> tuple:
    """The box without the parameters the user holds fixed (--fixed NAME=VALUE takes NAME out of the
    optimisation, also when the path's default box has it); raises GradError for a name given both as
    --fixed and as --box."""
    both = sorted(set(fixed) & set(overrides or {}))
    if both:
        raise GradError(f"{both[0]}: given both as --fixed and as --box (a parameter is either held or optimised)")
    out = tuple(b for b in box if b[0] not in fixed)
    if not out:
        raise GradError("every parameter of the box is held by --fixed: nothing left to optimise")
    return out


class Optimiser:
    """The jitted, vmapped optimisation step of a GradConfig on one Simulator."""

    def __init__(self, sim, cfg: GradConfig):
        import jax
        import jax.numpy as jnp
        import optax

        from shotsim.objective import lining_objective, section_objective

        self.sim, self.cfg = sim, cfg.check()
        self.lo = np.array([b[1] for b in cfg.box], np.float32)
        self.hi = np.array([b[2] for b in cfg.box], np.float32)
        self.sizes = (0, 0)
        self.traces = 0                     # trace counter: one per compilation of the step
        base = cfg.base().validate()
        self.base_arrays = base.arrays()
        k_inc = cfg.names.index(INCREMENT) if cfg.objective_kind == "lining" else None
        self.plan = None
        if k_inc is not None:
            from sweeps.lining import box_plan
            self.plan = box_plan(sim, base, {n: (a, b) for n, a, b in cfg.box})
        lo, hi = jnp.asarray(self.lo), jnp.asarray(self.hi)
        if cfg.optimizer == "adam":
            opt = optax.adam(cfg.learning_rate)
        elif cfg.optimizer == "lbfgs":
            opt = optax.lbfgs()
        else:
            raise GradError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {cfg.optimizer!r}")
        self.opt = opt

        def params_of(u):
            return lo + (hi - lo) * jax.nn.sigmoid(u)

        settings = cfg.objective

        def loss(u, dev, plan, spec):
            p = params_of(u)
            traj = self.traj_arrays(p)
            if k_inc is None:
                return section_objective(dev, traj, spec, settings)
            return lining_objective(dev, traj, p[k_inc], spec, settings, plan)

        def step(u, state, dev, plan, spec):
            self.traces += 1

            def one(u1, s1):
                (J, aux), g = jax.value_and_grad(loss, has_aux=True)(u1, dev, plan, spec)
                if cfg.optimizer == "lbfgs":
                    upd, s2 = opt.update(g, s1, u1, value=J, grad=g, value_fn=lambda x: loss(x, dev, plan, spec)[0])
                else:
                    upd, s2 = opt.update(g, s1, u1)
                return optax.apply_updates(u1, upd), s2, J, aux
            return jax.vmap(one)(u, state)

        # the scene (with its spray parameters) and the lining plan are arguments, not constants of the trace:
        # the step compiles once per SimSpec, whatever their values
        self.loss = loss                        # (u (d,), DeviceScene, LiningPlan | None, SimSpec) -> (J, aux)
        self.step = jax.jit(step, static_argnums=(4,))
        self.init = jax.jit(jax.vmap(opt.init))
        self.params_of = jax.jit(params_of)

    def traj_arrays(self, p):
        """The TrajArrays of a box point p (d,) (traced): the base set's with the box's Trajectory fields."""
        return self.base_arrays._replace(**{n: p[k] for k, n in enumerate(self.cfg.names) if n != INCREMENT})

    def trajectories(self, P) -> list[Trajectory]:
        return [self.cfg.point_trajectory(row) for row in P]

    def ensure_sizes(self, P) -> tuple[int, int]:
        """Grow the padded sizes to fit the points P (n, d) (never shrink: no recompilation back)."""
        from shotsim.objective import objective_sizes

        need = objective_sizes(self.sim.measure(self.trajectories(P)), self.sim.ladder)
        self.sizes = (max(self.sizes[0], need[0]), max(self.sizes[1], need[1]))
        return self.sizes

    def spec(self):
        """The SimSpec of the current sizes (the static argument of the step)."""
        nv, ns = self.sizes
        return self.sim.spec(self.cfg.base(), n_vertices=nv, n_steps=ns, n_phases=self.cfg.n_phases)

    def corner(self) -> np.ndarray:
        """The box corner with the longest path (slowest, largest, most circles, widest zigzag)."""
        c = []
        for n, lo, hi in self.cfg.box:
            c.append(lo if n == "speed" else hi)
        return np.array([c])

    def run(self, P0, *, on_iter=None):
        """Optimise starts P0 (n, d). Returns dict: end (n, d) best evaluated point of each start,
        trace (n, K) objective per iteration, simulations (n,), aux_end dict of (n,)."""
        import jax
        import jax.numpy as jnp

        P0 = np.asarray(P0, np.float64)
        frac = np.clip((P0 - self.lo) / (self.hi - self.lo), 1e-4, 1 - 1e-4)
        u = jnp.asarray(np.log(frac / (1 - frac)), jnp.float32)
        state = self.init(u)
        if self.cfg.optimizer == "lbfgs":
            self.ensure_sizes(np.concatenate([P0, self.corner()]))
        n = len(P0)
        trace = np.zeros((n, self.cfg.steps))
        best = np.full(n, np.inf)
        end = P0.copy()
        sims = np.zeros(n, np.int64)
        aux_end = {}
        for it in range(self.cfg.steps):
            P = np.asarray(self.params_of(u), np.float64)
            if self.cfg.optimizer == "adam":
                self.ensure_sizes(P)
            u_next, state, J, aux = self.step(u, state, self.sim.dev, self.plan, self.spec())
            J = np.asarray(J, np.float64)
            trace[:, it] = J
            better = J < best
            best = np.where(better, J, best)
            end[better] = P[better]
            for k, v in aux.items():
                v = np.asarray(v, np.float64)
                aux_end[k] = np.where(better, v, aux_end.get(k, v))
            sims += 2
            if self.cfg.optimizer == "lbfgs":
                import optax
                ls = np.asarray(optax.tree_utils.tree_get(state, "num_linesearch_steps"))
                sims += 2 * ls.astype(np.int64)
            if not np.isfinite(np.asarray(u_next)).all():
                break
            u = u_next
            if on_iter:
                on_iter(it, J)
        return {"end": end, "trace": trace, "simulations": sims, "aux_end": aux_end}


def _identity(cfg: GradConfig, starts: np.ndarray, mesh_sha: str, model) -> dict:
    d = {"kind": cfg.KIND, "path": cfg.path, "box": [list(b) for b in cfg.box], "fixed": dict(cfg.fixed),
         "objective": dataclasses.asdict(cfg.objective), "starts": np.round(starts, 12).tolist(), "steps": cfg.steps,
         "optimizer": cfg.optimizer, "learning_rate": cfg.learning_rate, "n_phases": cfg.n_phases,
         "tol_m": cfg.goal.tol_cm / 100, "objective_kind": cfg.objective_kind}
    return json.loads(json.dumps({"definition": d, "mesh_sha256": mesh_sha, "model": model,
                                  "dataset_format": engine.DATASET_FORMAT}, sort_keys=True))


def done_starts(out_dir: str) -> dict:
    """{start index: row dict} of DIR/grad."""
    return {r["start"]: r for r in reader.read(out_dir, "grad").to_pylist()}


@dataclasses.dataclass
class GradSummary:
    starts: int
    optimised: int
    evaluated: int
    simulations: int
    best: dict | None
    wall_s: float
    out_dir: str


def run_grad(sim, cfg: GradConfig, starts: np.ndarray, out_dir: str, *, sweep_record: dict | None = None,
             runner=None, on_iter=None, say=None) -> GradSummary:
    """Run (or resume) a gradient sweep into out_dir. starts: (N, d) in the box (cfg.names order).
    runner: as engine.run_grid's (e.g. the Ray runner) for the final evaluation; None = local engine."""
    say = say or (lambda s: None)
    t0 = time.perf_counter()
    cfg.check()
    if cfg.steps < 1:
        raise GradError(f"--steps must be >= 1, got {cfg.steps}")
    if cfg.n_phases < 1:
        raise GradError(f"--phase-samples must be >= 1, got {cfg.n_phases}")
    starts = np.asarray(starts, np.float64).reshape(-1, len(cfg.box))
    if len(starts) == 0:
        raise GradError("no start points")
    mesh_sha, model = sim.scene.mesh_sha256, sim.model_record
    record = {"identity": _identity(cfg, starts, mesh_sha, model), "n_sets": int(len(starts)), "kind": cfg.KIND,
              "keep_heightmaps": False, **(sweep_record or {})}
    dataset.check_dir(out_dir, record)
    opt = cfg.make_optimiser(sim)
    opt.ensure_sizes(starts)                    # ParamError (path off the wall) before DIR is touched
    prov = engine.provenance(mesh_sha)
    total_sims = 0
    with engine.locked(out_dir):
        dataset.prepare_dir(out_dir, record, keep_heightmaps=False)
        os.makedirs(os.path.join(out_dir, GRAD_DIR), exist_ok=True)
        done = done_starts(out_dir)
        todo = [i for i in range(len(starts)) if i not in done]
        optimised = len(todo)
        if todo:
            say(f"grad     optimising {len(todo)} start(s) x {cfg.steps} {cfg.optimizer} steps "
                f"({len(done)} already in {out_dir})")
            res = opt.run(starts[todo], on_iter=on_iter)
            ends = opt.trajectories(res["end"])
            ids = [dataset.run_id(t, mesh_sha, model) for t in ends]
            ph = phase_nstd(sim, ends, cfg.n_phases) if cfg.n_phases > 1 else None
            rows = []
            for j, i in enumerate(todo):
                r = {"start": i, "run_id": ids[j], "optimizer": cfg.optimizer, "iterations": cfg.steps,
                     "objective_trace": res["trace"][j].tolist(),
                     "objective_final": float(np.nanmin(res["trace"][j])),
                     "simulations": int(res["simulations"][j]), "n_phases": cfg.n_phases,
                     "nstd_phase_mean": float(ph[j].mean()) if ph is not None else float("nan"),
                     "nstd_phase_max": float(ph[j].max()) if ph is not None else float("nan")}
                for k, n in enumerate(cfg.names):
                    r["start_" + n] = float(starts[i, k])
                    r["end_" + n] = float(res["end"][j, k])
                rows.append(r)
                total_sims += r["simulations"]
            name = dataset.shard_name([f"{r['start']}:{r['run_id']}" for r in rows])
            dataset.write_parquet(pa.Table.from_pylist(rows), os.path.join(out_dir, GRAD_DIR, name))
            done.update({r["start"]: r for r in rows})
        have = dataset.done_run_ids(out_dir)
        need, ends = {}, {}
        for r in done.values():
            ends[r["run_id"]] = cfg.point_trajectory([r["end_" + n] for n in cfg.names])
            if r["run_id"] not in have:
                need[r["run_id"]] = ends[r["run_id"]]
        if need:
            for trajs, ids, setup in final_batches(sim, cfg, need, ends, done):
                kw = dict(prov=prov, lining=setup)
                if runner is None:
                    engine.run_sets(sim, trajs, ids, out_dir, **kw)
                else:
                    runner(trajs, ids, out_dir, **kw)
            total_sims += len(need)
    best = best_row(out_dir, cfg)
    return GradSummary(len(starts), optimised, len(need), total_sims, best, time.perf_counter() - t0, out_dir)


def final_batches(sim, cfg: GradConfig, need: dict, ends: dict, done: dict) -> list:
    """The end points' final rows to simulate, as [(trajectories, run ids, sweeps.lining.LiningSetup)]. need:
    {run_id: Trajectory} not yet in the dataset; ends: every end point's; done: {start: grad row}. A
    least-concrete goal with the increment optimised keeps each end point's OWN optimised increment (one fixed
    setup per end point: the concrete per metre it was optimised for); otherwise every end point on one
    setup (all end points, so a resume gets the same) whose grid holds the optimised increments too, the
    increment chosen by the goal's chooser."""
    from shotsim.goal import CONCRETE

    goal = cfg.selection_goal()
    if goal.minimise == CONCRETE and INCREMENT in cfg.names:
        inc = {r["run_id"]: float(r["end_" + INCREMENT]) for r in done.values()}
        return [([t], [rid], lining_mod.setup_for(sim.scene, [t], goal=goal, increment=inc[rid]))
                for rid, t in need.items()]
    setup = lining_mod.setup_for(sim.scene, list(ends.values()), goal=goal,
                                 extra_increments=[r.get("end_" + INCREMENT) for r in done.values()
                                                   if INCREMENT in cfg.names])
    return [(list(need.values()), list(need), setup)]


def best_row(out_dir: str, cfg: GradConfig) -> dict | None:
    """The best metrics row of DIR for cfg.selection_goal() (the lowest nstd among rows meeting the goal's
    rules), or None."""
    rows = reader.read(out_dir)
    best = analysis.candidates(rows, cfg.selection_goal()) if rows.num_rows else rows
    return best.slice(0, 1).to_pylist()[0] if best.num_rows else None
