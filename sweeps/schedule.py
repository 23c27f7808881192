"""Speed-schedule sweeps (`shotsim sweep schedule`; docs/sweeps.md "Schedule sweeps"): from the best
rows of a dataset, the speed knots k_0..k_{K-1} (Trajectory.speed_knots), with `pump_sync` the
off_speed_factor f, the lining increment and the trajectory's continuous parameters optimised TOGETHER on the
lining objective (shotsim.objective.lining_objective), then every end point evaluated exactly by the grid
engine into the same dataset schema. It is a gradient sweep (sweeps.grad) whose box has more names:

- `knot_0` .. `knot_{K-1}`: the entries of speed_knots (the Optimiser puts them into TrajArrays.speed_knots,
  a (K,) vector), each in its own box [lo_j, hi_j];
- `off_speed_factor` (only with pump_sync; else f = 1 is fixed).

Box constraints are the sigmoid reparametrisation of sweeps.grad, so the optimiser never leaves the box.
Without the robot's limits every knot's box is KNOT_BOX (0.5..2). With them (planner.speed_limits.SpeedBounds
of the set's planned section) the boxes are a rectangle inside the robot's feasible set (`knot_boxes`): with
speed_hi, f_hi the tops of the speed and factor boxes and speed_lo the bottom of the speed box,

    hi_j = min(2, max_knots(speed_hi, f_hi)_j)   (speed k max(1, f) <= v_max over knot j's support)
    lo_j = max(0.5, v_floor / speed_lo)          (speed k >= v_floor; max(hi_j / 2, v_floor / speed_lo)
                                                  where the robot caps a knot below 0.5)

and, where the TCP acceleration of k's slope could exceed a_tcp for some pair of knots in the boxes
(|k_{j+1} - k_j| > max_steps_j), every box is narrowed around a common centre until no pair can; the pump
edges' ramps use tcp_accel = a_tcp. The limits are computed for the planned row's path geometry, so with
them that geometry (GEOMETRY: radius, frequency, h_dist, v_dist, z_start, y0) is held at the row's values
unless the user boxes it (`--box z_start=...`: then at the user's risk). So every point of the box is a
schedule the robot can execute.

Against the start (`against_start`, with the robot's limits): the best end point and the start (the best row
of --from, constant speed) are both planned, executed in virtual time and deposited (results.executable), and
the sweep's result is the end point only when it meets the goal as executed with an executed lining nstd at
most the start's; otherwise the start is returned ("nothing better"). A start that asks more speed than the
robot gives (`start_limits`) is said to be infeasible, and path types with looser limits at its position
(`looser_paths`: straight passes) are offered with the grid that starts them (LOOSER_GRID).

Dataset (DIR): as `sweep grad`'s (sweep.json with kind "schedule", metrics/*.parquet in the grid schema with
the speed_knots list column, grad/*.parquet with start_/end_ per box name), plus DIR/robustness/*.parquet
(sweeps.robustness). Resumable like sweep grad; new values do not recompile.
"""
from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np

from shotsim import Trajectory
from shotsim.goal import CONCRETE
from shotsim.params import MAX_KNOTS
from sweeps import grad

KNOT = "knot_"                  # box names knot_0 .. knot_{K-1}
FACTOR = "off_speed_factor"
KNOT_BOX = (0.5, 2.0)           # a knot's box without the robot's limits
FACTOR_BOX = (0.0, 1.0)         # f's box with pump sync (0: the robot waits through each gap; > 1 by --box)
DEFAULT_KNOTS = 6


class ScheduleError(grad.GradError):
    """A schedule sweep that cannot be run (bad knot count, knot or factor box, pump sync without gaps)."""


# With the robot's limits (--limits robot) these stay at the planned row's values unless given a --box: the
# limits (planner.speed_limits) are computed for one path geometry and are only valid for it (the speed, the
# knots, the off factor and the increment scale within them).
GEOMETRY = ("radius", "frequency", "h_dist", "v_dist", "z_start", "y0")


def held_geometry(ref, boxed, fixed) -> dict:
    """{name: value} of ref's (Trajectory) GEOMETRY that the robot's limits hold: every name neither boxed
    (the user's --box names) nor already fixed (--fixed)."""
    return {n: float(getattr(ref, n)) for n in GEOMETRY if n not in boxed and n not in fixed}

def knot_names(k: int) -> tuple:
    return tuple(f"{KNOT}{j}" for j in range(k))


def is_knot(name: str) -> bool:
    return name.startswith(KNOT)


def check_knot_count(k: int) -> int:
    if not 2 <= int(k) <= MAX_KNOTS:
        raise ScheduleError(f"--knots must be in [2, {MAX_KNOTS}], got {k}")
    return int(k)


@dataclasses.dataclass(frozen=True)
class ScheduleConfig(grad.GradConfig):
    """A GradConfig whose box also holds the knots (knot_j) and, with pump_sync, the off_speed_factor."""

    knots: int = DEFAULT_KNOTS
    pump_sync: bool = False
    KIND = "schedule"

    def check(self) -> "ScheduleConfig":
        super().check()
        check_knot_count(self.knots)
        if tuple(n for n in self.names if is_knot(n)) != knot_names(self.knots):
            raise ScheduleError(f"the box must hold {', '.join(knot_names(self.knots))} in order")
        if (FACTOR in self.names) != self.pump_sync:
            raise ScheduleError("the off_speed_factor is in the box exactly when the pump is synced")
        if self.pump_sync and not self.base().duty < 1.0:
            raise ScheduleError("--pump-sync needs a pump with flow gaps (duty < 1); the rows have duty 1: "
                                "no gaps to follow")
        return self

    def point_trajectory(self, point) -> Trajectory:
        kn = tuple(float(v) for n, v in zip(self.names, point) if is_knot(n))
        rest = {n: float(v) for n, v in zip(self.names, point) if n != grad.INCREMENT and not is_knot(n)}
        return dataclasses.replace(self.base(), speed_knots=kn, **rest)

    def make_optimiser(self, sim) -> "ScheduleOptimiser":
        return ScheduleOptimiser(sim, self)


class ScheduleOptimiser(grad.Optimiser):
    """sweeps.grad.Optimiser with the knots of the box point put into TrajArrays.speed_knots ((K,))."""

    def traj_arrays(self, p):
        names = self.cfg.names
        a = names.index(KNOT + "0")
        scal = {n: p[k] for k, n in enumerate(names) if n != grad.INCREMENT and not is_knot(n)}
        return self.base_arrays._replace(speed_knots=p[a:a + self.cfg.knots], **scal)

    def corner(self) -> np.ndarray:
        """The box corner with the longest run: slowest speed, knots and factor; largest everything else."""
        slow = lambda n: n in ("speed", FACTOR) or is_knot(n)
        return np.array([[lo if slow(n) else hi for n, lo, hi in self.cfg.box]])


def parse_schedule_box(overrides: dict) -> tuple[dict, tuple | None, tuple | None]:
    """Split --box overrides into (trajectory/increment overrides, knot (lo, hi) or None, factor (lo, hi) or
    None); `knot=LO:HI` applies to every knot. ScheduleError for a knot box not > 0 or a factor box < 0."""
    rest = dict(overrides)
    kb, fb = rest.pop("knot", None), rest.pop(FACTOR, None)
    if kb is not None and not (kb[0] > 0 and kb[0] < kb[1] and np.isfinite(kb[1])):
        raise ScheduleError(f"--box knot={kb[0]:g}:{kb[1]:g}: knots must be > 0 with lo < hi")
    if fb is not None and not (fb[0] >= 0 and fb[0] < fb[1] and np.isfinite(fb[1])):
        raise ScheduleError(f"--box off_speed_factor={fb[0]:g}:{fb[1]:g}: the factor must be >= 0 with lo < hi")
    return rest, kb, fb


def knot_boxes(k: int, knot_box=KNOT_BOX, bounds=None, speed_box=None, factor_hi: float = 1.0,
               centre: float = 1.0, quantile: float = 0.0):
    """((K,) lo, (K,) hi) of the knots: knot_box for every knot, inside the robot's limits when `bounds`
    (a planner.speed_limits.SpeedBounds) is given (module docstring; speed_box (lo, hi) m/s, factor_hi the
    top of f's box; quantile: of v_max over a knot's support instead of its minimum, SpeedBounds.max_knots:
    0 = strict). ScheduleError when the limits leave no box."""
    lo, hi = np.full(k, float(knot_box[0])), np.full(k, float(knot_box[1]))
    if bounds is None:
        return lo, hi
    ks = np.linspace(0.0, 1.0, k)
    v_lo, v_hi = (float(x) for x in speed_box)
    floor = bounds.min_knots(v_lo, ks)
    hi = np.minimum(hi, bounds.max_knots(v_hi, ks, factor_hi, quantile))
    lo = np.where(lo < hi, lo, 0.5 * hi)                 # a cap below the box's bottom: [cap / 2, cap]
    lo = np.maximum(lo, floor)
    if not np.all(lo < hi):
        j = int(np.argmax(lo >= hi))
        raise ScheduleError(f"the robot's limits leave no speed for knot {j} (at most {hi[j]:.3g} x speed "
                            f"{v_hi:g} m/s, at least {lo[j]:.3g} for the floor {bounds.v_floor:g} m/s at speed "
                            f"{v_lo:g} m/s): narrow the speed box (--box speed=LO:HI)")
    step = float(np.min(bounds.max_steps(v_hi, ks, factor_hi, quantile)))
    widest = max(float(np.max(np.maximum(hi[1:] - lo[:-1], hi[:-1] - lo[1:]))), 0.0)
    if widest > step:                                 # narrow around a common centre: |k_i - k_j| <= step
        c = float(np.clip(centre, lo.max(), hi.min())) if lo.max() <= hi.min() else float(np.median(0.5 * (lo + hi)))
        lo, hi = np.maximum(lo, c - 0.5 * step), np.minimum(hi, c + 0.5 * step)
        if not np.all(lo < hi):
            raise ScheduleError("the robot's TCP acceleration leaves no common box for the knots")
    return lo, hi


def schedule_box(path: str, overrides: dict | None, *, knots: int, pump_sync: bool, increment=None,
                 knot_box=None, factor_box=None, bounds=None, quantile: float = 0.0) -> tuple:
    """The box of a schedule sweep: sweeps.grad.make_box (trajectory parameters, the increment), then
    knot_0..knot_{K-1} (knot_boxes, with the robot's `bounds` and `quantile`) and, with pump_sync,
    off_speed_factor (factor_box, default FACTOR_BOX)."""
    check_knot_count(knots)
    box = grad.make_box(path, overrides, increment=increment)
    fb = tuple(factor_box or FACTOR_BOX)
    speed = next(((lo, hi) for n, lo, hi in box if n == "speed"), None)
    lo, hi = knot_boxes(knots, knot_box or KNOT_BOX, bounds, speed, fb[1] if pump_sync else 1.0, quantile=quantile)
    box = box + tuple((n, float(a), float(b)) for n, a, b in zip(knot_names(knots), lo, hi))
    return box + (((FACTOR, float(fb[0]), float(fb[1])),) if pump_sync else ())


def starts_and_fixed(from_dir: str, path: str, n: int, goal, box, *, knots: int, pump_sync: bool,
                     tcp_accel: float | None = None):
    """The starts of a schedule sweep from the best n rows of a dataset (sweeps.grad.starts_from_grid on the
    box's trajectory and increment part, goal: shotsim.goal.Goal), each with knots 1 and f = 1 (moved inside their boxes), and the
    fixed values of the best row (its speed_knots replaced by K ones, f = 1, tcp_accel when given).
    Returns ((n, d) starts in box order, fixed {name: value})."""
    head = tuple(b for b in box if not is_knot(b[0]) and b[0] != FACTOR)
    pts, fixed = grad.starts_from_grid(from_dir, path, n, goal, head)
    tail = [b for b in box if is_knot(b[0]) or b[0] == FACTOR]
    lo, hi = np.array([b[1] for b in tail]), np.array([b[2] for b in tail])
    one = np.clip(np.ones(len(tail)), lo + grad.EDGE * (hi - lo), hi - grad.EDGE * (hi - lo))
    starts = np.concatenate([pts, np.broadcast_to(one, (len(pts), len(tail)))], axis=1)
    fixed = {k: v for k, v in fixed.items() if k not in ("speed_knots", FACTOR)}
    fixed.update(speed_knots=(1.0,) * knots, off_speed_factor=1.0)
    if tcp_accel is not None:
        fixed["tcp_accel"] = float(tcp_accel)
    if pump_sync and not fixed.get("duty", 1.0) < 1.0:
        raise ScheduleError("--pump-sync needs a pump with flow gaps (duty < 1); the rows have duty 1: "
                            "no gaps to follow")
    return starts, fixed


def end_schedules(out_dir: str, cfg: ScheduleConfig) -> dict:
    """{run_id: Trajectory} of every end point in DIR/grad (what the robustness study evaluates)."""
    return {r["run_id"]: cfg.point_trajectory([r["end_" + n] for n in cfg.names])
            for r in grad.done_starts(out_dir).values()}


def violations(bounds, traj: Trajectory) -> dict:
    """planner.speed_limits.SpeedBounds.violations of a scheduled set (ratios, <= 1 within the limits)."""
    return bounds.violations(traj.speed, traj.speed_knots, traj.off_speed_factor, traj.tcp_accel)


def robot_bounds(sim, traj: Trajectory, *, robot: str = "irb6700"):
    """The robot's limits (planner.speed_limits.SpeedBounds) along the planned middle section of traj
    (results.executable.set_speed_bounds: the default cell). ScheduleError when the set cannot be planned."""
    from planner.search import NoSolution
    from results.executable import set_speed_bounds

    try:
        return set_speed_bounds(sim, dataclasses.replace(traj, speed_knots=(), off_speed_factor=1.0), robot=robot)
    except NoSolution as e:
        raise ScheduleError(f"the robot's limits: the set cannot be planned ({e}); use --limits box") from None


# ------------------------------------------------------------------------------------------ against the start
LOOSER_PATHS = ("straight",)     # path types compared when the start is beyond the robot's limits (no circles)
LOOSER_GRID = "examples/straight_pump_sync.toml"


def start_limits(bounds, row: dict) -> dict:
    """The robot's limits against the start (a constant-speed dataset row, knots 1, f 1): {feasible, speed_ratio
    (its speed over v_max at the worst target), slow_fraction (share of the targets above v_max), speed_mps,
    v_max_min_mps}."""
    from results.analysis import trajectory_of

    t = trajectory_of(row)
    v = bounds.violations(t.speed, (), 1.0)
    return {"feasible": bool(v["speed"] <= 1.0 + 1e-9), "speed_ratio": v["speed"], "slow_fraction": v["slow_fraction"],
            "speed_mps": float(t.speed), "v_max_min_mps": float(bounds.v_max.min())}


def executed_lining(sim, row: dict, goal) -> dict:
    """A row planned, executed in virtual time and deposited (results.executable.evaluate: the flow following
    the speed, as `shotsim plan` writes it): {run_id, planned_nstd (the row's own lining nstd at its
    increment), executed_nstd, executed_mean_cm, meets_goal_executed, executed_max_cm, concrete_m3_per_m (the
    row's pumped concrete per metre at its increment: the flow follows the speed, so the robot pumps what the
    plan pumps per metre of path)}."""
    import pyarrow as pa

    from results import analysis
    from results.executable import evaluate

    c = evaluate(sim, row, goal)
    ex = pa.Table.from_pylist([c["rows"]["executed"]])
    lin = c["executed"]["lining"]
    return {"run_id": row.get("run_id"), "planned_nstd": float(c["planned"]["lining"]["nstd"]),
            "executed_nstd": float(lin["nstd"]), "executed_mean_cm": float(lin["mean_cm"]),
            "meets_goal_executed": bool(analysis.meets(ex, goal)[0]), "executed_max_cm": float(lin["max_cm"]),
            "concrete_m3_per_m": _float_or_none(row.get("concrete_m3_per_m"))}


def _float_or_none(v):
    return None if v is None or not math.isfinite(float(v)) else float(v)


def against_start(sim, bounds, start_row: dict, end_row: dict | None, goal) -> dict:
    """The sweep's result judged against its start, both as the robot executes them (executed_lining, then
    `verdict`). Returns {result, why, start_limits (start_limits, with the robot's bounds), start, end
    (executed_lining of each; end None without one)}."""
    lim = start_limits(bounds, start_row)
    start = executed_lining(sim, start_row, goal)
    end = executed_lining(sim, end_row, goal) if end_row is not None else None
    return {**verdict(start, end, compared_key(goal)), "start_limits": lim, "start": start, "end": end}


def compared_key(goal) -> str:
    """The figure the verdict compares: what the sweep optimises (concrete_m3_per_m for a least-concrete goal,
    else the executed lining nstd)."""
    from shotsim.goal import CONCRETE

    return CONCRETE if goal.minimise == CONCRETE else "executed_nstd"


VERDICT_NAMES = {"executed_nstd": "executed lining nstd", "concrete_m3_per_m": "concrete per metre (m³/m)"}


def verdict(start: dict, end: dict | None, key: str = "executed_nstd") -> dict:
    """{result, why} of a start and the best end point (executed_lining dicts; end None when no end point
    meets the goal), compared on key (`compared_key`: the executed lining nstd, or concrete_m3_per_m for a
    least-concrete goal): result "end" when the end point meets the goal as executed with key at most the
    start's, else "start" (nothing better was found: the start is returned)."""
    if end is None:
        return {"result": "start", "why": "no end point meets the goal: the start is returned"}
    name, e, s = VERDICT_NAMES.get(key, key), end.get(key), start.get(key)
    fmt = lambda v: "n/a" if v is None else f"{v:.4f}"
    if end["meets_goal_executed"] and e is not None and s is not None and e <= s:
        return {"result": "end", "why": f"the best end point's {name} {fmt(e)} <= the start's {fmt(s)}"}
    return {"result": "start", "why": f"nothing better than the start: the best end point's {name} "
            f"{fmt(e)}" + ("" if end["meets_goal_executed"] else " (misses the goal executed)")
            + f" against the start's {fmt(s)}: the start is returned"}


def looser_paths(sim, start_row: dict, slow_fraction: float) -> list[dict]:
    """Path types (LOOSER_PATHS) whose planned section at the start's position (z_start, y0; its speed and flow)
    the robot slows less: a smaller share of the targets above v_max at the start's speed than slow_fraction
    (the start's own). [{path, slow_fraction, v_max_min_mps, v_max_median_mps, a_tcp}] (a type that cannot be
    planned there is left out)."""
    from results.analysis import trajectory_of

    t = trajectory_of(start_row)
    out = []
    for p in LOOSER_PATHS:
        if p == t.path:
            continue
        alt = Trajectory(path=p, speed=t.speed, z_start=t.z_start, y0=t.y0, dt=t.dt, period=t.period, duty=t.duty,
                         flow_high=t.flow_high, phase=t.phase)
        try:
            b = robot_bounds(sim, alt)
        except ScheduleError:
            continue
        share = b.violations(t.speed)["slow_fraction"]
        if share < slow_fraction:
            out.append({"path": p, "slow_fraction": float(share), "v_max_min_mps": float(b.v_max.min()),
                        "v_max_median_mps": float(np.median(b.v_max)), "a_tcp": float(b.a_tcp)})
    return out

@dataclasses.dataclass(frozen=True)
class ScheduleOptions:
    """The settings of a schedule sweep (`shotsim sweep schedule`'s flags): knots K, pump sync, the limits
    ("robot": the knot boxes inside the robot's limits on the planned section, with limits_quantile; "box":
    KNOT_BOX or --box knot=...), the path type (None: the best row's), starts and adam steps and learning
    rate, the box overrides {name: (lo, hi)} (trajectory, increment, "knot", off_speed_factor) and the fixed
    values {name: value}, whether the pump-error robustness of the end points is studied and whether (with the
robot's limits) the best end point is judged against the start as both are executed (`against_start`)."""

    knots: int = DEFAULT_KNOTS
    pump_sync: bool = False
    limits: str = "robot"
    limits_quantile: float = 0.0
    path: str | None = None
    starts: int = 4
    steps: int = 16
    learning_rate: float = 0.1
    box: dict = dataclasses.field(default_factory=dict)
    fixed: dict = dataclasses.field(default_factory=dict)
    robustness: bool = True
    against_start: bool = True

    def check(self, from_dir: str) -> "ScheduleOptions":
        """ScheduleError / GradError (one line) for a bad knot count, quantile, limits or --from directory."""
        import os

        check_knot_count(self.knots)
        if not 0.0 <= self.limits_quantile <= 1.0:
            raise ScheduleError(f"--limits-quantile must be in [0, 1], got {self.limits_quantile:g}")
        if self.limits not in ("robot", "box"):
            raise ScheduleError(f"--limits must be robot or box, got {self.limits!r}")
        if not os.path.isdir(from_dir):
            raise grad.GradError(f"--from {from_dir}: no such directory")
        if self.pump_sync and FACTOR in self.fixed:
            raise ScheduleError("--fixed off_speed_factor: with --pump-sync the factor is optimised (use --box)")
        return self


def _robot_limits(sim, ref, ov: dict, user: dict, say):
    """(SpeedBounds, the geometry they hold {name: value}) of the robot's limits on ref's planned section."""
    bounds = robot_bounds(sim, dataclasses.replace(ref, speed_knots=(), off_speed_factor=1.0))
    held = held_geometry(ref, ov, user)
    say("schedule robot limits hold the path geometry of the planned row: "
        + ", ".join(f"{n} {v:g}" for n, v in held.items()))
    say(f"schedule robot limits on the planned section: v_max {bounds.v_max.min():.3f}..{bounds.v_max.max():.3f} "
        f"m/s, a_tcp {bounds.a_tcp:.3f} m/s^2, v_floor {bounds.v_floor:g} m/s")
    return bounds, held


def schedule_setup(sim, from_dir: str, goal, options: ScheduleOptions, say=None) -> tuple:
    """The ScheduleConfig of a schedule sweep from the best rows of the dataset from_dir on sim (a Simulator of
    that dataset's scene) for goal (shotsim.goal.Goal): (cfg, starts (n, d), the dataset's best row for the goal
    (None when no row meets it; for a least-concrete goal the first start, sweeps.grad.least_concrete_starts,
    at its scaled speed), the robot's SpeedBounds or None). Bad settings: ScheduleError, GradError,
    ParamError (one line)."""
    from results import analysis
    from sweeps.lining import increment_box

    say = say or (lambda s: None)
    options.check(from_dir)
    ov, kbox, fbox = parse_schedule_box(options.box)
    rows = analysis.load(from_dir)
    good = analysis.candidates(rows, grad.selection_goal(goal))
    path = options.path or (good if good.num_rows else rows)["path"][0].as_py()
    user = dict(options.fixed)
    head = grad.drop_fixed(grad.make_box(path, ov), user, ov)
    fixed0 = grad.starts_from_grid(from_dir, path, options.starts, goal, head)[1]
    fixed0 = {**{k: v for k, v in fixed0.items() if k not in ("speed_knots", FACTOR)}, **user}
    base = Trajectory(path=path, **fixed0).validate()                 # ParamError: a bad fixed value
    if options.pump_sync and not base.duty < 1.0:
        raise ScheduleError("--pump-sync needs a pump with flow gaps (duty < 1); the rows have duty 1: "
                            "no gaps to follow")
    inc = ov.get(grad.INCREMENT) or increment_box(sim.scene, base, {n: (a, b) for n, a, b in head})
    best = good.slice(0, 1).to_pylist()[0] if good.num_rows else None
    if goal.minimise == CONCRETE and "concrete_m3_per_m" in rows.column_names:
        # the start of a least-concrete sweep: the least concrete row once scaled in speed to meet the rules
        scaled = grad.least_concrete_starts(analysis.filter_rows(rows, [("path", "==", path)]),
                                            grad.selection_goal(goal), 1)
        best = scaled[0] if scaled else best
    bounds = None
    if options.limits == "robot":
        ref = analysis.trajectory_of(best) if best and best["path"] == path else base
        bounds, held = _robot_limits(sim, ref, ov, user, say)
        user = {**user, **held}                    # the limits hold for this geometry only (GEOMETRY)
    box = schedule_box(path, ov, knots=options.knots, pump_sync=options.pump_sync, increment=inc, knot_box=kbox,
                       factor_box=fbox, bounds=bounds, quantile=options.limits_quantile)
    box = grad.drop_fixed(box, user)
    starts, fixed = starts_and_fixed(from_dir, path, options.starts, goal, box, knots=options.knots,
                                     pump_sync=options.pump_sync, tcp_accel=bounds.a_tcp if bounds is not None else None)
    cfg = ScheduleConfig(path=path, box=box, goal=goal, steps=options.steps, learning_rate=options.learning_rate,
                         fixed=tuple(sorted({**fixed, **user}.items())), objective_kind="lining",
                         knots=options.knots, pump_sync=options.pump_sync).check()
    return cfg, starts, best, bounds


class ScheduleRun(typing.NamedTuple):
    """What run_schedule returns: the grad.GradSummary, the ScheduleConfig, the --from dataset's best row (the
    start; None when no row meets the goal), the robot's SpeedBounds (None with limits "box"), the robustness
    table (None without the study), the against-start verdict (against_start's dict, None when not judged) and
    the result row (the best end point, or the start when the verdict returns it)."""

    summary: object
    cfg: ScheduleConfig
    base_row: dict | None
    bounds: object
    robustness: object
    verdict: dict | None
    result: dict | None


def run_schedule(sim, from_dir: str, out_dir: str, goal, options: ScheduleOptions, *, sweep_record=None, say=None,
                 on_iter=None) -> ScheduleRun:
    """A schedule sweep end to end (schedule_setup, sweeps.grad.run_grad into out_dir, then with
    options.robustness the pump-error study of the end points, sweeps.robustness, and with the robot's limits
    and options.against_start the best end point against the start, judge_against_start)."""
    from results import dataset as reader
    from results.analysis import trajectory_of
    from sweeps import lining as lining_mod
    from sweeps import robustness as rob

    say = say or (lambda s: None)
    cfg, starts, base_row, bounds = schedule_setup(sim, from_dir, goal, options, say)
    say(f"schedule {len(starts)} start(s) from the best rows of {from_dir}; {cfg.knots} knots"
        + (", pump sync" if cfg.pump_sync else ""))
    say("schedule box " + ", ".join(f"{n} [{lo:g}, {hi:g}]" for n, lo, hi in cfg.box))
    s = grad.run_grad(sim, cfg, starts, out_dir, sweep_record=sweep_record, say=say, on_iter=on_iter)
    b = s.best
    table = None
    if options.robustness:
        ends = end_schedules(out_dir, cfg)
        rows = {r["run_id"]: r for r in reader.read(out_dir).to_pylist()}
        setup = lining_mod.setup_for(sim.scene, list(ends.values()), goal=cfg.selection_goal())
        table = rob.run_robustness(sim, ends, {r: rows[r]["increment_m"] for r in ends}, setup, out_dir)
    if b is not None and bounds is not None:
        vi = violations(bounds, trajectory_of(b))
        say(f"schedule the best end point within the robot's limits: speed x{vi['speed']:.2f} of v_max at its "
            f"worst target, above v_max on {100 * vi['slow_fraction']:.1f} % of the targets (the robot slows "
            f"there: plan.json `slowdowns`), TCP acceleration x{vi['accel']:.2f}, pump ramps x{vi['ramp']:.2f}")
    v = None
    if options.against_start and bounds is not None and base_row is not None:
        v = judge_against_start(sim, bounds, base_row, b, cfg.selection_goal(), out_dir, say)
    result = b if v is None or v["result"] == "end" else base_row
    return ScheduleRun(s, cfg, base_row, bounds, table, v, result)


def judge_against_start(sim, bounds, start_row: dict, end_row, goal, out_dir: str, say) -> dict:
    """against_start (the best end point and the start, both as executed, judged by goal: a shotsim.goal.Goal),
    said in lines, with the path types of looser limits when the start is beyond the robot's
    (`looser_paths`); written to out_dir/against_start.json."""
    import os

    from results.export import write_json

    say("schedule the best end point and the start (the best row of --from) planned and executed in virtual time")
    v = against_start(sim, bounds, start_row, end_row, goal)
    lim, st = v["start_limits"], v["start"]
    if not lim["feasible"]:
        say(f"schedule the start is beyond the robot's limits: it asks {lim['speed_mps']:.3f} m/s where the robot "
            f"gives {lim['v_max_min_mps']:.3f} m/s (x{lim['speed_ratio']:.2f}, above v_max on "
            f"{100 * lim['slow_fraction']:.0f} % of the targets); compared as executed: lining nstd "
            f"{st['planned_nstd']:.4f} planned, {st['executed_nstd']:.4f} executed")
        v["looser_paths"] = looser_paths(sim, start_row, lim["slow_fraction"])
        for p in v["looser_paths"]:
            say(f"schedule looser limits: {p['path']} passes at the start's position are above v_max on "
                f"{100 * p['slow_fraction']:.0f} % of the targets at {lim['speed_mps']:.3f} m/s (v_max median "
                f"{p['v_max_median_mps']:.3f}, least {p['v_max_min_mps']:.3f} m/s; a_tcp {p['a_tcp']:.3f} m/s^2): "
                f"`shotsim sweep grid --grid {LOOSER_GRID} --out DIR`, then `shotsim sweep schedule --from DIR "
                f"--path {p['path']} --pump-sync --box speed=0.1:0.25 --box off_speed_factor=0:0.1 --steps 24 "
                f"--starts 2` (docs/sweeps.md)")
    if v["end"] is not None:
        e = v["end"]
        say(f"schedule best end point {e['run_id']}: lining nstd {e['planned_nstd']:.4f} planned, "
            f"{e['executed_nstd']:.4f} executed; start {st['run_id']}: {st['planned_nstd']:.4f} planned, "
            f"{st['executed_nstd']:.4f} executed")
    say(f"schedule result: {v['result']} ({v['why']})")
    write_json(os.path.join(out_dir, "against_start.json"), v)
    return v
