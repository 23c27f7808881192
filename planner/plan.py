"""The planner pipeline (the report's §3.3-3.6, docs/design.md §8), per section: the mesh path (planner.mesh_path) -> §3.5
wrist rule and §3.4 orientation correction (planner.reach) -> linear-move graph of IK solutions -> search with
lazy collision checks (planner.search, planner.collision). The result, one `SectionPlan` per section, becomes
the execution plan and its files (plan.json, joints.csv, Shotcrete.mod, report.txt) in planner.export.
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import time
from typing import NamedTuple

import numpy as np

from planner.reach import beyond_reach
from planner.search import NoSolution

# cost (rad of joint travel) of a reconfiguration break where the demo's and the touch-up's plans allow them
# (only where no linear move exists)
BREAK_PENALTY = 100.0
from shotsim.errors import InputError

log = logging.getLogger(__name__)

# when no joint path exists for the path's own frames (say a move through the wrist singularity), the whole
# section is tried again turned about the spray axis by these offsets (deg), in this order
ROLL_OFFSETS_DEG = (0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0, 120.0, -120.0, 150.0, -150.0, 180.0)
# roll "fastest": the offsets compared on the first section (the one whose joint path is slowed least by the
# robot's limits at the planned speeds: planner.speed_limits, docs/planner.md "Roll about the spray axis")
ROLL_CHOICES_DEG = (0.0, 60.0, -60.0, 120.0, -120.0, 180.0)
ROLLS = ("first", "fastest")


class Unreachable(NoSolution):
    """No target of a section is reachable by the robot in any orientation tried: turning the path about the
    spray axis cannot help (the other NoSolution failures may be solved by a roll offset)."""


class SectionPlan(NamedTuple):
    """One section's result. index; y0 (m); car_y (m); W_T_base (4, 4); W_T_tcp (n, 4, 4) targets kept (the
    reachable ones, corrected); q (n, 6) rad; joint_moves: indices (into the n targets) reached by a
    reconfiguration break; correction (n,) str kind per target; unreachable (m, 3) m positions dropped;
    search: planner.search.SearchResult; roll_deg: the turn of every target about its spray axis the plan
    needed (ROLL_OFFSETS_DEG; 0 for the path's own frames); sigma: (n,) the underlying fraction of each
    target kept (planner.mesh_path.MeshPath.sigma: where a speed schedule's k(sigma) is read), or None."""

    index: int
    y0: float
    car_y: float
    W_T_base: np.ndarray
    W_T_tcp: np.ndarray
    q: np.ndarray
    joint_moves: tuple
    correction: np.ndarray
    unreachable: np.ndarray
    search: object
    roll_deg: float = 0.0
    sigma: np.ndarray | None = None


class _Timed:
    """Wraps a collide function and sums its wall time."""

    def __init__(self, fn):
        self.fn, self.seconds = fn, 0.0

    def __call__(self, q):
        t0 = time.perf_counter()
        try:
            return self.fn(q)
        finally:
            self.seconds += time.perf_counter() - t0


def collision_checker(robot, cell, scene, car_y):
    """A (n, 6) -> (n,) bool collision function from planner.collision.CollisionWorld (robot links and tool
    against car, rails and the tunnel mesh), or None when that module is not available."""
    try:
        from planner.collision import CollisionWorld
    except ImportError:
        return None
    import trimesh

    mesh = scene if isinstance(scene, trimesh.Trimesh) else trimesh.Trimesh(scene.vertices, scene.faces,
                                                                            process=False)
    return CollisionWorld(robot, cell, mesh, car_y=car_y).in_collision


@dataclasses.dataclass(frozen=True, kw_only=True)
class PlanOptions:
    """How plan_sections plans (`shotsim plan`'s flags): sections s = 0..sections-1 at y0 - s increment (m),
    the car at cell.car_y - s increment; the search method ("optimal" or "dfs") and its cost; breaks: the
    penalty of a reconfiguration break (joint move with the spray off; None: none allowed); collisions: check
    them (planner.collision); the §3.5 wrist rule (min_wrist_z, m; None: only where a target is unreachable)
    and the §3.4 correction's steps (roll_step_deg, tilt_step_deg, max_tilt_deg); g0: the path frame's first
    axis hint (planner.mesh_path); roll: "first" keeps the first offset of ROLL_OFFSETS_DEG that plans,
    "fastest" plans the first section at every ROLL_CHOICES_DEG offset and keeps the one with the fewest
    reconfiguration breaks and then the least time the robot's limits add at the planned speed (`roll_cost`;
    lookahead_m, m, as planner.speed_limits.speed_bounds), and tries it first on every further section."""

    sections: int = 1
    increment: float = 0.0
    method: str = "optimal"
    cost: str = "travel"
    breaks: float | None = None
    collisions: bool = True
    min_wrist_z: float | None = None
    roll_step_deg: float = 15.0
    tilt_step_deg: float = 5.0
    max_tilt_deg: float = 30.0
    g0: tuple = (0.0, 1.0, 0.0)
    roll: str = "first"
    lookahead_m: float | None = None


def plan_sections(scene, traj, robot, cell, options: PlanOptions | None = None, *, wall=None,
                  timings: dict | None = None, **overrides) -> list[SectionPlan]:
    """The planner pipeline for every section: mesh path -> §3.5 wrist rule + §3.4 correction -> linear-move
    graph (IK of every segment sample) -> search with lazy collision checks.

    scene: shotsim Scene (mesh + ground level). options: PlanOptions (default PlanOptions()), with overrides
    (its field names) replacing fields. wall: the scene's planner.mesh_path.Wall if already built. timings (dict,
    updated): seconds per stage 'path', 'ik', 'correction', 'collisions' (waiting for the coal world, built in
    a background thread from the start, plus every lazy query), 'search' (linear-move graph + search, without
    the queries) and, with roll "fastest", 'roll' (the other offsets planned and compared). Raises
    planner.search.NoSolution (an InputError, one line) when no plan exists, InputError for a bad roll.
    """
    from planner.mesh_path import Wall, section_paths

    o = _checked(dataclasses.replace(options or PlanOptions(), **overrides))
    tm = _stage_timings(timings)
    car_ys = [cell.car_y - s * o.increment for s in range(int(o.sections))]
    with _collision_worlds(robot, cell, scene, car_ys, o.collisions) as worlds:   # built meanwhile
        t0 = time.perf_counter()
        wall = wall or Wall.from_scene(scene)
        paths = section_paths(wall, traj, sections=o.sections, increment=o.increment, ground_z=scene.ground_z,
                              g0=o.g0)
        tm["path"] += time.perf_counter() - t0
        return _plan_paths(paths, car_ys, [traj.speed] * len(paths), robot, cell, o, worlds, tm)


def plan_paths(scene, paths, car_ys, robot, cell, options: PlanOptions | None = None, *, speeds,
               timings: dict | None = None) -> list[SectionPlan]:
    """The planner pipeline from given mesh paths on: §3.5 wrist rule + §3.4 correction -> linear-move graph ->
    search with lazy collision checks, one SectionPlan per path (plan_sections' steps after the path).

    paths: [planner.mesh_path.MeshPath] (its `section` is the SectionPlan's index); car_ys: the car's position
    along the tunnel for each path, m; speeds: the TCP speed of each path's linear moves, m/s (the time cost and
    the roll choice read it). options: PlanOptions (its sections / increment unused). timings as plan_sections.
    Raises planner.search.NoSolution (one line) when a path has no plan, InputError for a bad roll."""
    o = _checked(options or PlanOptions())
    if not (len(paths) == len(car_ys) == len(speeds)):
        raise ValueError(f"{len(paths)} paths, {len(car_ys)} car positions, {len(speeds)} speeds")
    tm = _stage_timings(timings)
    with _collision_worlds(robot, cell, scene, car_ys, o.collisions) as worlds:
        return _plan_paths(paths, car_ys, speeds, robot, cell, o, worlds, tm)


def _checked(o: PlanOptions) -> PlanOptions:
    if o.roll not in ROLLS:
        raise InputError(f"roll must be one of {', '.join(ROLLS)}, got {o.roll!r}")
    return o


def _stage_timings(timings: dict | None) -> dict:
    tm = timings if timings is not None else {}
    for k in ("path", "ik", "correction", "collisions", "search"):
        tm.setdefault(k, 0.0)
    return tm


@contextlib.contextmanager
def _collision_worlds(robot, cell, scene, car_ys, collisions: bool):
    """[future of collision_checker] per car position, built in a background thread (the coal worlds: BVH of
    the whole mesh) while the caller goes on; None without collision checks."""
    from concurrent.futures import ThreadPoolExecutor

    if not collisions:
        yield None
        return
    pool = ThreadPoolExecutor(max_workers=1)
    worlds = [pool.submit(collision_checker, robot, cell, scene, float(y)) for y in car_ys]
    try:
        yield worlds
    finally:
        for f in worlds:
            f.cancel()
        pool.shutdown(wait=True)


def _plan_paths(paths, car_ys, speeds, robot, cell, o: PlanOptions, worlds, tm):
    out, order = [], ROLL_OFFSETS_DEG
    for i, mp in enumerate(paths):
        car_y, speed, world = float(car_ys[i]), float(speeds[i]), None if worlds is None else worlds[i]
        failure, sp = None, None
        plan_at = lambda r, b: _plan_section(mp, _rolled(mp.W_T_tcp, r), car_y, r, robot, cell, speed,
                                             dataclasses.replace(o, breaks=b), world, tm)
        if o.roll == "fastest" and not out:
            sp = _fastest_roll(plan_at, robot, cell, speed, o.breaks, o.lookahead_m, tm)
            if sp is not None:
                order = (sp.roll_deg,) + tuple(r for r in ROLL_OFFSETS_DEG if r != sp.roll_deg)
        # the spray is axisymmetric: turning every target about its z is free. With breaks allowed, every roll
        # is tried without breaks first (a break stops the spray), then with them
        passes = [None, o.breaks] if o.breaks is not None else [None]
        for brk, roll in ((b, r) for b in passes for r in order if sp is None):
            try:
                sp = plan_at(roll, brk)
                break
            except Unreachable:
                raise
            except NoSolution as e:
                failure = failure or e
        if sp is None:
            raise NoSolution(f"section {mp.section}: {failure} (also with every roll offset of the path "
                             f"{', '.join(f'{r:g}' for r in ROLL_OFFSETS_DEG[1:])} deg)"
                             + ("" if o.breaks is not None or o.method != "optimal" else
                                "; try --breaks (joint-move reconfigurations) or another car position")) from None
        if sp.roll_deg:
            log.info("section %d: planned with the path rolled %g deg about the spray axis", mp.section, sp.roll_deg)
        out.append(sp)
    return out


def roll_cost(robot, cell, sp, speed: float, lookahead_m: float | None = None) -> float:
    """The time (s) the robot's joint limits add to a planned section sp at the TCP speed (m/s): the sum over
    its linear moves of dl / min(speed, v_max) - dl / speed (planner.speed_limits.section_bounds)."""
    from planner.speed_limits import section_bounds

    if len(sp.q) < 2:
        return 0.0
    b = section_bounds(robot, cell, sp, lookahead_m=lookahead_m)
    lin = np.ones(len(sp.q), bool)
    lin[0] = False
    lin[np.asarray(sp.joint_moves, int)] = False
    dl = np.r_[0.0, np.diff(b.l)] * lin
    return float(np.sum(dl / np.minimum(speed, b.v_max) - dl / speed))


def _fastest_roll(plan_at, robot, cell, speed, breaks, lookahead_m, tm):
    """The first section planned at every ROLL_CHOICES_DEG offset (without breaks where one plans so, else
    with them), the one with the fewest breaks and then the least roll_cost; None when none plans."""
    from planner.search import NoSolution

    t0, best = time.perf_counter(), None
    for brk in ([None, breaks] if breaks is not None else [None]):
        for r in ROLL_CHOICES_DEG:
            try:
                sp = plan_at(r, brk)
            except NoSolution:
                continue
            key = (len(sp.joint_moves), roll_cost(robot, cell, sp, speed, lookahead_m))
            log.info("roll %g deg: %d breaks, +%.1f s at the robot's limits", r, *key)
            if best is None or key < best[0]:
                best = (key, sp)
        if best is not None:
            break
    tm["roll"] = tm.get("roll", 0.0) + time.perf_counter() - t0
    return None if best is None else best[1]


def _rolled(W_T_tcp, roll_deg: float) -> np.ndarray:
    """(n, 4, 4) poses turned by roll_deg about their own z (the spray axis): positions and axes unchanged."""
    if not roll_deg:
        return W_T_tcp
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    Rz = np.eye(4)
    Rz[:2, :2] = [[c, -s], [s, c]]
    return W_T_tcp @ Rz


def _plan_section(mp, T_path, car_y, roll, robot, cell, speed, o: PlanOptions, world, tm) -> "SectionPlan":
    """One section with the path's frames T_path rolled by roll deg, its breaks o.breaks (this pass's), at the
    TCP speed (m/s); world: the future of its collision function (None: no checks)."""
    from planner.ik import ik_tcp
    from planner.reach import correct_poses
    from planner.search import linear_graph, search

    t0 = time.perf_counter()
    res = ik_tcp(robot, cell, T_path, car_y)
    tm["ik"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    T = T_path.copy()
    kind = np.full(len(T), "none", dtype=object)
    reach = res.valid.any(axis=1)
    far = beyond_reach(robot, cell, T[:, :3, 3], car_y)
    need = ~far if o.min_wrist_z is not None else (~reach & ~far)
    reach &= ~far
    if need.any():
        c = correct_poses(robot, cell, T[need], roll_step_deg=o.roll_step_deg, tilt_step_deg=o.tilt_step_deg,
                          max_tilt_deg=o.max_tilt_deg, min_wrist_z=o.min_wrist_z, car_y=car_y)
        T[need], kind[need], reach[need] = c.W_T_tcp, c.kind, c.reachable
    kind[far] = "unreachable"
    tm["correction"] += time.perf_counter() - t0
    if not reach.any():
        raise Unreachable(f"section {mp.section} (y0 {mp.y0:.3f} m): none of the {len(T)} targets is reachable "
                         f"by the {robot.name} with the car at y {car_y:.3f} m, in any orientation tried")
    t0 = time.perf_counter()
    collide = _Timed(world.result()) if world is not None else None
    if collide is not None and collide.fn is None:
        collide = None
        log.warning("planner.collision is not available: no collision checks")
    tm["collisions"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    g = linear_graph(lambda X: ik_tcp(robot, cell, X, car_y), T[reach], speed=speed, v_max=robot.v_max)
    c0 = collide.seconds if collide is not None else 0.0
    try:
        r = search(g, o.method, cost=o.cost, collide=collide, breaks=o.breaks, v_max=robot.v_max)
    finally:
        dc = (collide.seconds - c0) if collide is not None else 0.0
        tm["collisions"] += dc
        tm["search"] += time.perf_counter() - t0 - dc
    jm = tuple(int(k) for k in r.joint_moves)
    return SectionPlan(mp.section, mp.y0, car_y, cell.W_T_base(car_y), T[reach], r.q, jm,
                       kind[reach].astype(str), mp.points[~reach], r, float(roll),
                       None if mp.sigma is None else np.asarray(mp.sigma)[reach])
