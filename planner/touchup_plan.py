"""The touch-up's passes (planner.touchup) joined into one plan for the robot, through the planner's own checks
(docs/calibrate.md "The touch-up plan"):

1. Order: the passes by their patch's centre along the tunnel (+y first, as `shotsim plan`'s sections), then
   by arc; each pass is one section of the plan, its raster (repeated back and forth `repeats` times) a
   planner.mesh_path.MeshPath, the car at the cell's offset behind the patch centre (`car_for`).
2. planner.plan.plan_paths, as every plan: IK of every target, the §3.4 correction, the linear-move graph,
   the search with lazy collision checks (planner.collision), at the pass's speed.
3. Transits (spray and pump off): after a pass the robot holds its last pose while the car moves to the next
   pass's position (that pose checked for collisions every TRANSIT_CAR_STEP_M of the car's way), then makes a
   joint move to the next pass's first pose (its joint samples, at most TRANSIT_STEP_RAD apart, checked at the
   new car position). When that collides, the transit tries via routes (transit_routes), each checked the same
   way leg by leg: a corner of joint space (some joints moved first: TRANSIT_CORNERS); then, for each standoff
   of TRANSIT_RETRACT_M, the nozzle retracted from the wall along its spray axis (IK of the last pose moved
   back, nearest solution), a joint move to the next pass's first pose retracted alike, and the approach,
   the two retracted poses joined directly, through a corner, through the arm's zero pose (upper arm up,
   forearm along the tunnel) or through the joint-space midpoint with the wrist folded; then those two safe
   poses alone. The first free route's vias are written into the plan (run before the car moves, spray off,
   as joint moves); none free raises TransitError.
4. The plan: planner.export.plan_dict with each pass's speeds (planner.touchup.Pass.knots_mps, the speed that
   follows its deficit along it) as its section's speed knots (the trajectory's speed is the fastest pass's
   top speed, each section's knots its speeds over it), the pump
   continuous while spraying (duty 1) and the flow following the TCP speed (RAPID TriggSpeed), so that
   plan.json, the RAPID module and `shotsim send` carry it as any plan.
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from planner.plan import BREAK_PENALTY
from planner.search import NoSolution

TRANSIT_CAR_STEP_M = 0.25
TRANSIT_STEP_RAD = 0.02
# joints moved first on a transit that collides as one joint move (indices, 0-based), in this order
TRANSIT_CORNERS = ((0,), (1, 2), (1,), (2,), (0, 1, 2), (3, 4, 5))
# standoffs (m) the nozzle retracts from the wall along its spray axis before a via route, in this order
TRANSIT_RETRACT_M = (0.3, 0.6)
# wrist bend (joint 5, rad) of the folded intermediate pose
TRANSIT_FOLD_RAD = 1.2


class TransitError(NoSolution):
    """No collision-free transit between two passes (one line)."""


class TouchupPlan(NamedTuple):
    """sections: [planner.plan.SectionPlan], one per pass in plan order; passes: the planner.touchup.Pass of
    each; speeds (n,) m/s each pass's top speed; leave: {section position: [(6,) rad via joints after its last target]}; transits:
    [{from, to, car_move_m, checked (configurations), vias}]; traj: the shotsim Trajectory the plan records
    (the fastest pass's speed, the pump's flow); cell, robot; lookahead_m (m or None) as plan_touchup's."""
    sections: list
    passes: list
    speeds: np.ndarray
    leave: dict
    transits: list
    traj: object
    cell: object
    robot: object
    lookahead_m: float | None = None


def car_for(cell, p) -> float:
    """The car's position (m) for a pass p: the cell's offset (its car_y for a section at y 0) behind the
    patch's centre along the tunnel."""
    return float(cell.car_y + 0.5 * (p.y_m[0] + p.y_m[1]))


def pass_mesh_path(scene, p, index: int):
    """planner.mesh_path.MeshPath of a pass: its raster run p.repeats times back and forth (the turning point
    not repeated), the frames of planner.touchup.frames, sigma the fraction of its length."""
    from planner.mesh_path import MeshPath
    from planner.touchup import frames, pass_track

    tcp, axis, sigma = pass_track(p)
    length = float(np.sum(np.linalg.norm(np.diff(tcp, axis=0), axis=1)))
    return MeshPath(frames(tcp, axis), tcp, axis, index, 0.5 * (p.y_m[0] + p.y_m[1]),
                    np.asarray(scene.axis_xz, np.float64), length, length, sigma)


def _joint_samples(qa, qb, step_rad: float = TRANSIT_STEP_RAD) -> np.ndarray:
    n = max(int(np.ceil(np.max(np.abs(qb - qa)) / step_rad)), 1)
    return qa + (qb - qa) * np.linspace(0.0, 1.0, n + 1)[:, None]


def _retracted(robot, flange_T_tcp, q, back_m: float):
    """(6,) rad: the IK solution nearest q (largest joint change least) of q's TCP pose moved back_m (m) against
    its spray axis (the tool's z), or None where that pose is out of reach."""
    from planner.ik import ik_all

    T = robot.base_T_tcp(q, flange_T_tcp)
    T[:3, 3] -= back_m * T[:3, 2]
    r = ik_all(robot, T @ np.linalg.inv(flange_T_tcp))
    if not r.valid[0].any():
        return None
    sol = r.q[0][r.valid[0]]
    return sol[np.argmin(np.max(np.abs(sol - q), axis=1))].copy()


def _park(robot, qa, qb) -> list:
    """The safe intermediate poses of a transit between qa and qb (6,) rad: the arm's zero pose (upper arm up,
    forearm along the tunnel) and the joint-space midpoint with the wrist folded (TRANSIT_FOLD_RAD), each
    within the joint limits."""
    mid = 0.5 * (qa + qb)
    mid[3], mid[4] = 0.0, TRANSIT_FOLD_RAD
    return [np.clip(q, robot.q_lower, robot.q_upper) for q in (np.zeros(6), mid)]


def _corner(qa, qb, joints) -> np.ndarray:
    qc = qa.copy()
    qc[list(joints)] = qb[list(joints)]
    return qc


def transit_routes(q_last, q_next, robot=None, flange_T_tcp=None):
    """The via lists [[(6,) rad]] a transit from q_last to q_next tries, in order (module doc, step 3): the
    direct joint move, each corner of TRANSIT_CORNERS, then (with robot and flange_T_tcp) for each standoff
    of TRANSIT_RETRACT_M the retract from the wall along the spray axis and the approach to q_next's, joined
    directly, through a corner, or through a safe intermediate pose (_park); and the safe poses alone."""
    yield []
    for c in TRANSIT_CORNERS:
        yield [_corner(q_last, q_next, c)]
    if robot is None:
        return
    for back in TRANSIT_RETRACT_M:
        ra, rb = _retracted(robot, flange_T_tcp, q_last, back), _retracted(robot, flange_T_tcp, q_next, back)
        if ra is None or rb is None:
            continue
        yield [ra, rb]
        for c in TRANSIT_CORNERS:
            yield [ra, _corner(ra, rb, c), rb]
        for qp in _park(robot, ra, rb):
            yield [ra, qp, rb]
    for qp in _park(robot, q_last, q_next):
        yield [qp]


def _route_free(q_last, q_next, vias, collide_here, collide_there, car_from, car_to, world_at):
    """(free, checked) of one route: the joint samples of q_last -> vias... at car_from, the last pose held at
    every TRANSIT_CAR_STEP_M of the car's way, the joint samples of the move to q_next at car_to."""
    pts, checked = [q_last] + list(vias), 0
    for qa, qb in zip(pts[:-1], pts[1:]):
        s = _joint_samples(qa, qb)
        checked += len(s)
        if collide_here(s).any():
            return False, checked
    if abs(car_to - car_from) > 1e-9:
        n = max(int(np.ceil(abs(car_to - car_from) / TRANSIT_CAR_STEP_M)), 1)
        for y in np.linspace(car_from, car_to, n + 1)[1:-1]:
            checked += 1
            if world_at(float(y))(pts[-1][None])[0]:
                return False, checked
    s = _joint_samples(pts[-1], q_next)
    return not collide_there(s).any(), checked + len(s)


def _transit(q_last, q_next, collide_here, collide_there, car_from: float, car_to: float, world_at, what: str,
             robot=None, flange_T_tcp=None):
    """(vias [(6,) rad], checked) of the transit from q_last (car at car_from) to q_next (car at car_to):
    step 3 of the module doc, the first free route of transit_routes. collide_*: (n, 6) -> (n,) bool at the
    two car positions (None: unchecked, the direct move); world_at(car_y): the collision function at a car
    position between them."""
    if collide_here is None:
        return [], 0
    checked, tried = 0, 0
    for vias in transit_routes(q_last, q_next, robot, flange_T_tcp):
        pts = [q_last] + vias + [q_next]
        if any(np.allclose(a, b) for a, b in zip(pts[:-1], pts[1:])) and vias:
            continue                                              # a degenerate via: another route's
        tried += 1
        ok, n = _route_free(q_last, q_next, vias, collide_here, collide_there, car_from, car_to, world_at)
        checked += n
        if ok:
            return [np.asarray(v, float) for v in vias], checked
    raise TransitError(f"no collision-free transit {what} (car from y {car_from:.3f} to {car_to:.3f} m): the direct "
                       f"joint move and every via route tried ({tried}) collide")


def plan_touchup(scene, passes, *, robot: str = "irb6700", flow_lps: float = 4.0, collisions: bool = True,
                 lookahead_m: float | None = None, timings: dict | None = None,
                 breaks: float | None = BREAK_PENALTY, prior: TouchupPlan | None = None) -> TouchupPlan:
    """The touch-up plan of passes [planner.touchup.Pass] on scene (module doc, steps 1-3); lookahead_m: the
    controller's look-ahead (m) the slow-downs are read with (planner.speed_limits; None: unbounded); breaks:
    the penalty of a reconfiguration break inside a pass (a joint move with the spray off, only where no linear
    move exists: planner.plan.PlanOptions; None: none allowed); prior: an earlier TouchupPlan with the same
    options whose passes (the same objects) keep their joint paths (only the other passes are planned; the
    order and the transits are made again). Raises
    planner.search.NoSolution (one line) when a pass has no joint path, TransitError when two passes cannot be
    joined, ValueError without passes."""
    from planner.cell import load_cell
    from planner.plan import PlanOptions, collision_checker, plan_paths
    from planner.robot import load_robot
    from shotsim import Trajectory

    if not passes:
        raise ValueError("a touch-up plan needs at least one pass")
    cell = load_cell(None, robot=robot)
    rob = load_robot(cell.robot)
    order = sorted(passes, key=lambda p: (-0.5 * (p.y_m[0] + p.y_m[1]), 0.5 * (p.s_m[0] + p.s_m[1])))
    paths = [pass_mesh_path(scene, p, k) for k, p in enumerate(order)]
    car_ys = [car_for(cell, p) for p in order]
    speeds = np.array([p.speed_mps for p in order], np.float64)
    cell0 = dataclasses.replace(cell, car_y=car_ys[0])
    options = PlanOptions(collisions=collisions, lookahead_m=lookahead_m, breaks=breaks)
    known = [] if prior is None else list(zip(prior.passes, prior.sections))
    done = {k: next((sp for q, sp in known if q is p), None) for k, p in enumerate(order)}
    new = [k for k in range(len(order)) if done[k] is None]
    if new:
        planned = plan_paths(scene, [paths[k] for k in new], [car_ys[k] for k in new], rob, cell0, options,
                             speeds=speeds[new], timings=timings)
        done.update(zip(new, planned))
    sections = [done[k]._replace(index=k) for k in range(len(order))]
    worlds = {}

    def world_at(y):
        if y not in worlds:
            worlds[y] = collision_checker(rob, cell0, scene, y) if collisions else None
        return worlds[y]

    leave, transits = {}, []
    for k in range(len(sections) - 1):
        a, b = sections[k], sections[k + 1]
        vias, checked = _transit(np.asarray(a.q[-1], float), np.asarray(b.q[0], float), world_at(a.car_y),
                                 world_at(b.car_y), a.car_y, b.car_y, world_at,
                                 f"from pass {k} to pass {k + 1}", rob, cell0.flange_T_tcp)
        if vias:
            leave[k] = vias
        transits.append({"from": k, "to": k + 1, "car_move_m": float(b.car_y - a.car_y), "checked": int(checked),
                         "vias": len(vias), "collisions_checked": bool(collisions)})
    traj = Trajectory(speed=float(speeds.max()), y0=float(paths[0].y0), period=1.0, duty=1.0,
                      flow_high=float(flow_lps), dt=0.2)
    return TouchupPlan(sections, order, speeds, leave, transits, traj, cell0, rob, lookahead_m)


def touchup_plan_dict(tp: TouchupPlan, *, mesh_info=None, timings=None) -> dict:
    """plan.json of a TouchupPlan (module doc, step 4): planner.export.plan_dict with each section's speed knots
    (its pass's knots_mps over the plan's speed) and the transit vias, plus `touchup`: {passes: [{section, patch,
    speed_mps (its top speed), speed_min_mps, repeats, car_y}], transits}."""
    from planner.export import plan_dict

    knots = [np.asarray(p.knots_mps, np.float64) / tp.traj.speed for p in tp.passes]
    plan = plan_dict(tp.robot, tp.cell, tp.sections, tp.traj, mesh_info=mesh_info, timings=timings,
                     lookahead_m=tp.lookahead_m, section_knots=knots, leave=tp.leave)
    plan["touchup"] = {"passes": [{"section": i, "patch": int(p.patch), "speed_mps": float(p.speed_mps),
                                   "speed_min_mps": float(np.min(p.knots_mps)),
                                   "repeats": int(p.repeats), "car_y": float(sp.car_y),
                                   "targets": int(len(sp.q)), "unreachable": int(len(sp.unreachable))}
                                  for i, (p, sp) in enumerate(zip(tp.passes, tp.sections))],
                       "transits": tp.transits}
    return plan
