"""The execution plan (the report's §3.7, docs/design.md §8) from planner.plan's sections, and its files: plan.json,
joints.csv, Shotcrete.mod (ABB RAPID, planner.rapid) and report.txt; `write_plan` writes them all (and
path.png when given a picture function, e.g. results.render.render_plan_png).

Execution: per section, the first target is reached by a joint move with the spray off, every further target by
a linear move with the spray on; a reconfiguration break (optimal search with breaks) is a joint move with the
spray off too. Between sections the car moves along the rails (the robot is at rest, spray off). A joint move
whose largest joint change exceeds `max_via_step_rad` gets joint-space via points (targets with `via: true`,
motion "joint", spray off) so that no two consecutive targets differ by more than that.
A section may end with transit vias (execution_targets' `leave`: joint-move targets with `via: true` after its
last target, the car still at its position, planner.touchup_plan's checked transits).

plan.json (read by robot_link.joint_plan): `format`, `version`, `robot`; `base_pose` (4x4 row-major, WRF -> robot
base of the first section); `tool` (4x4, flange -> TCP); `joint_names`; `targets`: [{`pose` (4x4 TCP pose in
the WRF), `joints` [6 rad], `motion` "joint" | "linear", `spray` bool (spray on during the move that ends at
this target), `speed_mps` (TCP speed of that move), `zone_m`, `section`, `via`, `correction`}]; `sections`:
[{`index`, `car_y`, `base_pose`, `y0`, `targets`, `unreachable`}]; `search`: {`method`, `cost_name`, `cost`,
`travel_rad`, `time_s`, `seconds`, `joint_moves`, `checks`, `resolves`}; `unreachable`: [[x, y, z] m, ...];
`params` (the Trajectory), `mesh`, `timings_s`; a scheduled Trajectory (speed knots or pump sync, docs/model.md
"Speed schedules") adds `speed_schedule` (`speed_schedule_dict`) and its linear moves' `speed_mps` are
speed * k(sigma) at each target's underlying fraction sigma (SectionPlan.sigma); an unscheduled plan is unchanged.
A per-section schedule (plan_dict's section_knots, sweeps.section_schedule) gives every section its own knots:
`speed_schedule.section_knots` (one list per section) and each section's targets at its own k_s(sigma).
`flow` (`flow_dict`): whether the pump's stroke rate follows the TCP speed (RAPID TriggSpeed, planner.rapid) and
its settings (shotsim.flow_follow.FlowFollow); `slowdowns` (planner.slowdowns): where the robot's joint limits
keep the TCP below the planned speed.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import time

import numpy as np

from planner.rapid import rapid_modules
from planner.slowdowns import slowdown_lines
from shotsim.atomic import write_text
from shotsim.errors import InputError

PLAN_FORMAT = "shotsim-plan"
PLAN_VERSION = 1
APPROACH_SPEED_MPS = 0.5      # TCP speed written for joint moves (the controller limits them by joint speed)
ZONE_M = 0.05                 # corner zone of linear moves (m): ABB z50; measured in BENCHMARKS.md (executed vs planned)
MAX_VIA_STEP_RAD = math.radians(30.0)
PLAN_FILES = ("plan.json", "joints.csv", "Shotcrete.mod", "report.txt", "path.png")   # + ShotcreteS<k>.mod when split


# ------------------------------------------------------------------------------------------ plan.json
def _mat(T) -> list:
    return [[float(x) for x in row] for row in np.asarray(T, float)]


def target_speeds(sp, speed: float, knots=()) -> np.ndarray:
    """(n,) m/s TCP speed of the linear move ending at each target of SectionPlan sp: speed * k(sigma) with
    k the piecewise-linear knot factor (shotsim.schedule.knot_factor) at the target's underlying fraction
    sp.sigma; no knots: speed everywhere (the float itself, so an unscheduled plan is unchanged)."""
    n = len(sp.q)
    if not len(knots):
        return np.full(n, float(speed))
    if sp.sigma is None:
        raise ValueError(f"section {sp.index}: a speed schedule needs the targets' sigma (SectionPlan.sigma)")
    from shotsim.schedule import knot_factor

    k = np.asarray(knot_factor(np.asarray(knots, np.float64), np.asarray(sp.sigma, np.float64)), np.float64)
    return float(speed) * k.reshape(n)


def knots_of(knots, position: int) -> tuple:
    """The knots of the section at `position` in the plan: knots is one tuple for every section, or a sequence of
    per-section tuples (a per-section schedule, sweeps.section_schedule)."""
    if len(knots) and isinstance(knots[0], (list, tuple, np.ndarray)):
        if position >= len(knots):
            raise InputError(f"per-section knots for {len(knots)} sections, but the plan has section {position}")
        return tuple(float(v) for v in knots[position])
    return tuple(knots)


def speed_schedule_dict(traj) -> dict | None:
    """plan.json's `speed_schedule` of a scheduled Trajectory (None when unscheduled): speed_knots (list, k
    at sigma_j = j / (K - 1)), off_speed_factor f (speed factor in the pump's gaps), tcp_accel (m/s^2), the
    nominal pump (period_s, duty, phase_s as shotsim.flow: flow on while ((t + phase) mod period) < duty
    period) and pump_sync (f != 1: the controller follows the pump's stroke signal, planner.rapid)."""
    knots = tuple(getattr(traj, "speed_knots", ()) or ())
    f = float(getattr(traj, "off_speed_factor", 1.0))
    if not knots and f == 1.0:
        return None
    return {"speed_knots": [float(k) for k in knots], "off_speed_factor": f,
            "tcp_accel": float(getattr(traj, "tcp_accel", 2.0)),
            "pump": {"period_s": float(traj.period), "duty": float(traj.duty), "phase_s": float(traj.phase)},
            "pump_sync": f != 1.0}


def flow_dict(traj, follows_speed: bool | None = None, settings=None) -> dict:
    """plan.json's `flow`: {follows_speed, and with it the shotsim.flow_follow.FlowFollow fields}.
    follows_speed None: on unless the trajectory has pump sync (the pump's strokes lead the robot there: the two
    exclude each other); True beside pump sync raises InputError. settings: a FlowFollow (default its defaults)."""
    from shotsim.flow_follow import FlowFollow

    sync = float(getattr(traj, "off_speed_factor", 1.0)) != 1.0
    if follows_speed and sync:
        raise InputError("flow follows speed and pump sync (off_speed_factor != 1) exclude each other")
    on = (not sync) if follows_speed is None else bool(follows_speed)
    return {"follows_speed": on, **(FlowFollow(*(settings or FlowFollow())).check().as_dict() if on else {})}


def execution_targets(sections, *, speed: float, approach_speed: float = APPROACH_SPEED_MPS,
                      zone_m: float = ZONE_M, max_via_step_rad: float = MAX_VIA_STEP_RAD,
                      robot=None, flange_T_tcp=None, knots=(), leave=None) -> list[dict]:
    """The ordered target list of the plan (see module doc). sections: [SectionPlan]. Via points need robot
    and flange_T_tcp (for their poses); without them joint moves are not split. knots: the speed schedule's
    k(sigma) knots (target_speeds; () = the constant speed), or one tuple per section (knots_of). leave:
    {section position: [(6,) rad]}: joint-move vias after that section's last target, before the car moves
    (a checked transit's corners, planner.touchup_plan)."""
    out = []
    prev_q = None

    def vias(sp, q, upto: bool):
        """The joint-space via points of the joint move prev_q -> q (spray off), q itself too when upto."""
        n = int(np.ceil(np.max(np.abs(q - prev_q)) / max_via_step_rad))
        for i in range(1, n + int(upto)):
            qv = prev_q + (q - prev_q) * i / n
            out.append({"pose": _mat(sp.W_T_base @ robot.base_T_tcp(qv, flange_T_tcp)),
                        "joints": qv.tolist(), "motion": "joint", "spray": False,
                        "speed_mps": approach_speed, "zone_m": zone_m, "section": sp.index, "via": True,
                        "correction": "none"})

    for i_sec, sp in enumerate(sections):
        jm = set(int(k) for k in sp.joint_moves)
        v_lin = target_speeds(sp, speed, knots_of(knots, i_sec))
        for k in range(len(sp.q)):
            joint = k == 0 or k in jm
            q = np.asarray(sp.q[k], float)
            if joint and prev_q is not None and robot is not None:
                vias(sp, q, False)
            out.append({"pose": _mat(sp.W_T_tcp[k]), "joints": q.tolist(),
                        "motion": "joint" if joint else "linear", "spray": not joint,
                        "speed_mps": approach_speed if joint else float(v_lin[k]),
                        "zone_m": 0.0 if joint else zone_m, "section": sp.index, "via": False,
                        "correction": str(sp.correction[k])})
            prev_q = q
        for q in (leave or {}).get(i_sec, ()):       # transit vias before the car moves on (spray off)
            q = np.asarray(q, float)
            if robot is None:
                raise ValueError("transit vias (leave) need robot and flange_T_tcp for their poses")
            vias(sp, q, True)
            prev_q = q
    return out


def plan_dict(robot, cell, sections, traj, *, mesh_info=None, timings=None, flow: bool | None = None,
              lookahead_m: float | None = None, section_knots=None, **kw) -> dict:
    """The plan.json object (module doc). flow: whether the flow follows the speed (flow_dict; None: unless
    pump sync). lookahead_m: the controller's look-ahead for the slow-downs (planner.speed_limits.speed_bounds;
    None: unbounded). section_knots: one knot tuple per section (a per-section schedule; replaces traj's
    speed_knots, recorded as speed_schedule.section_knots). kw go to execution_targets."""
    from dataclasses import asdict

    knots = tuple(getattr(traj, "speed_knots", ()) or ())
    if section_knots is not None:
        knots = tuple(tuple(float(v) for v in k) for k in section_knots)
        if len(knots) != len(sections):
            raise InputError(f"per-section knots for {len(knots)} sections, but the plan has {len(sections)}")
    targets = execution_targets(sections, speed=traj.speed, robot=robot, flange_T_tcp=cell.flange_T_tcp,
                                knots=knots, **kw)
    unreach = [p.tolist() for sp in sections for p in np.asarray(sp.unreachable).reshape(-1, 3)]
    s0 = sections[0].search
    sched = speed_schedule_dict(traj)
    if section_knots is not None:
        sched = {**(sched or speed_schedule_dict(dataclasses.replace(traj, speed_knots=knots[0]))),
                 "speed_knots": list(knots[0]), "section_knots": [list(k) for k in knots]}
    return {
        "format": PLAN_FORMAT, "version": PLAN_VERSION,
        "robot": robot.name,
        "base_pose": _mat(sections[0].W_T_base),
        "tool": _mat(cell.flange_T_tcp),
        "joint_names": list(robot.joint_names),
        "targets": targets,
        "sections": [{"index": sp.index, "y0": sp.y0, "car_y": sp.car_y, "roll_deg": sp.roll_deg,
                      "base_pose": _mat(sp.W_T_base),
                      "targets": int(len(sp.q)), "unreachable": int(len(sp.unreachable)),
                      "search": _search_dict(sp.search)} for sp in sections],
        "search": {**_search_dict(s0),
                   "cost": float(sum(sp.search.cost for sp in sections)),
                   "travel_rad": float(sum(sp.search.travel for sp in sections)),
                   "time_s": float(sum(sp.search.time_s for sp in sections)),
                   "seconds": float(sum(sp.search.seconds for sp in sections)),
                   "joint_moves": int(sum(len(sp.joint_moves) for sp in sections))},
        "unreachable": unreach,
        "params": asdict(traj),
        "cell": cell.to_dict() if hasattr(cell, "to_dict") else {},
        "mesh": mesh_info or {},
        "timings_s": {k: float(v) for k, v in (timings or {}).items()},
        "flow": flow_dict(traj, flow),
        "slowdowns": _slowdowns(robot, cell, sections, traj, targets, knots, lookahead_m),
        **({"speed_schedule": sched} if sched is not None else {}),
    }


def _slowdowns(robot, cell, sections, traj, targets, knots, lookahead_m) -> dict:
    """planner.slowdowns.plan_slowdowns of the planned speeds (speed k(sigma) max(1, f), as the schedule's bounds
    read them), with the plan.json index of every section target (via points skipped)."""
    from planner.slowdowns import plan_slowdowns

    m = max(1.0, float(getattr(traj, "off_speed_factor", 1.0)))
    at = [i for i, t in enumerate(targets) if not t["via"]]
    index_of, k = [], 0
    for sp in sections:
        index_of.append(at[k:k + len(sp.q)])
        k += len(sp.q)
    speeds = [m * target_speeds(sp, traj.speed, knots_of(knots, i)) for i, sp in enumerate(sections)]
    return plan_slowdowns(robot, cell, sections, speeds,
                          index_of=index_of, lookahead_m=lookahead_m)


def _search_dict(r) -> dict:
    return {"method": r.method, "cost_name": r.cost_name, "cost": float(r.cost), "travel_rad": float(r.travel),
            "time_s": float(r.time_s), "seconds": float(r.seconds), "joint_moves": [int(k) for k in r.joint_moves],
            "checks": int(r.checks), "resolves": int(r.resolves)}


# ------------------------------------------------------------------------------------------ joints.csv
CSV_COLUMNS = ("index", "section", "motion", "spray", "speed_mps", "via", "j1", "j2", "j3", "j4", "j5", "j6",
               "x", "y", "z", "ax", "ay", "az")


def joints_csv(plan: dict) -> str:
    """joints.csv text: one row per target; joints in rad, TCP position (m) and attack axis in the WRF."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for i, t in enumerate(plan["targets"]):
        P = np.asarray(t["pose"])
        w.writerow([i, t["section"], t["motion"], int(t["spray"]), f"{t['speed_mps']:.6g}", int(t["via"])]
                   + [f"{v:.9f}" for v in t["joints"]] + [f"{v:.6f}" for v in P[:3, 3]]
                   + [f"{v:.6f}" for v in P[:3, 2]])
    return buf.getvalue()


def read_joints_csv(path: str) -> dict:
    """joints.csv back as arrays: joints (n, 6), xyz (n, 3), section (n,), motion (n,) str, spray (n,) bool."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {"joints": np.array([[float(r[f"j{i}"]) for i in range(1, 7)] for r in rows]),
            "xyz": np.array([[float(r[c]) for c in "xyz"] for r in rows]),
            "section": np.array([int(r["section"]) for r in rows]),
            "motion": np.array([r["motion"] for r in rows]),
            "spray": np.array([r["spray"] == "1" for r in rows])}


# ------------------------------------------------------------------------------------------ report.txt, files
def report_text(plan: dict, sections, *, title: str = "") -> str:
    """Human summary: targets, corrections, unreachable positions, search, timings."""
    t = plan["targets"]
    n_lin = sum(x["motion"] == "linear" for x in t)
    lines = [f"shotsim plan: {title}".rstrip(": "), f"robot {plan['robot']}, {len(plan['sections'])} section(s), "
             f"{len(t)} targets ({n_lin} linear moves with spray, {len(t) - n_lin} joint moves without)"]
    for sp in sections:
        kinds, counts = np.unique(sp.correction, return_counts=True)
        corr = ", ".join(f"{k} {c}" for k, c in zip(kinds, counts))
        r = sp.search
        lines += [f"section {sp.index}: y0 {sp.y0:.3f} m, car at y {sp.car_y:.3f} m, {len(sp.q)} targets",
                  f"  corrections: {corr}",
                  f"  unreachable positions (dropped): {len(sp.unreachable)}"]
        for p in np.asarray(sp.unreachable).reshape(-1, 3)[:20]:
            lines.append(f"    x {p[0]:.3f}  y {p[1]:.3f}  z {p[2]:.3f} m")
        if len(sp.unreachable) > 20:
            lines.append(f"    ... {len(sp.unreachable) - 20} more (plan.json 'unreachable')")
        lines += [f"  search {r.method}: cost {r.cost:.4g} ({r.cost_name}), joint travel {r.travel:.3f} rad, "
                  f"time {r.time_s:.1f} s, {r.seconds * 1e3:.0f} ms, {r.checks} collision queries, "
                  f"{r.resolves} re-solves",
                  f"  reconfiguration breaks (joint moves, spray off): {len(sp.joint_moves)}"
                  + (f" at targets {', '.join(map(str, sp.joint_moves[:20]))}" if sp.joint_moves else "")]
        q = np.asarray(sp.q)
        lines.append("  joint range used (deg): " + ", ".join(
            f"j{j + 1} {math.degrees(q[:, j].min()):.0f}..{math.degrees(q[:, j].max()):.0f}" for j in range(6)))
    lines += slowdown_lines(plan.get("slowdowns"))
    if plan.get("timings_s"):
        lines.append("timings (s): " + ", ".join(f"{k} {v:.3f}" for k, v in plan["timings_s"].items()))
    return "\n".join(lines) + "\n"


def write_plan(out_dir: str, plan: dict, sections, robot, *, title: str = "", picture=None) -> list[str]:
    """Write every plan file into out_dir (created): joints.csv, the RAPID module(s) (Shotcrete.mod, and one
    ShotcreteS<k>.mod per section when planner.rapid splits a large plan), report.txt, path.png when
    `picture` is given (a function of the PNG's path that draws it, e.g. results.render.render_plan_png
    bound to the scene and plan) and plan.json last, with the export time added to its `timings_s`.
    Each file is written atomically; a previous plan's plan.json and section modules are removed first.
    Returns the paths written."""
    t0 = time.perf_counter()
    os.makedirs(out_dir, exist_ok=True)
    for name in os.listdir(out_dir):
        if name == "plan.json" or (name.startswith("ShotcreteS") and name.endswith(".mod")):
            os.unlink(os.path.join(out_dir, name))
    paths = []
    for name, text in (("joints.csv", joints_csv(plan)), *rapid_modules(plan, robot).items(),
                       ("report.txt", report_text(plan, sections, title=title))):
        paths.append(os.path.join(out_dir, name))
        write_text(paths[-1], text)
    if picture is not None:
        paths.append(os.path.join(out_dir, "path.png"))
        picture(paths[-1])
    paths.append(os.path.join(out_dir, "plan.json"))
    plan.setdefault("timings_s", {})["export"] = time.perf_counter() - t0
    write_text(paths[-1], json.dumps(plan, separators=(",", ":"), allow_nan=False) + "\n")
    return paths
