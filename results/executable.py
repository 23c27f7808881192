"""Executed-aware choice (`shotsim results best DIR --executable K`, docs/results.md): what the robot sprays,
not only what was planned; and a run of sections planned, executed and summarised (the demo's steps 3-7:
`plan_to_dir`, `run_geometry`, `run_summary`, and the rule that keeps a speed schedule or the constant speed,
`schedule_choice`).

For each of the best K rows of a dataset under the goal: plan the set on the dataset's mesh (the planner
pipeline in-process: planner.plan, planner.export, the default cell of `shotsim plan`), execute the plan in
virtual time through the emulator's motion model (robot_link.offline: the same executor, Cartesian lines and
corner zones as the emulator, no sockets, no real-time wait), deposit the executed trajectory
(shotsim.executed) and compute its single-section metrics and its lining (shotsim.lining) at the row's
increment (`increment_m`; a row without one gets the increment the chooser picks for its planned layer).
The planned layer is simulated again on the same scene, so planned and executed are computed alike. The
candidates are then ranked by the goal read on their EXECUTED metrics (the lining by default).
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pyarrow as pa

from planner.plan import BREAK_PENALTY

from results import analysis
from results.analysis import NoMatchError
from shotsim.errors import InputError
from shotsim.lining import (advance_m_per_min, choose_increment, default_increments, lining_metrics, lining_plan,
                            lining_reach)
from shotsim.metrics import METRIC_NAMES, nested

LINING_KEYS = ("mean_cm", "std_cm", "nstd", "max_cm", "coverage")


def controller_lookahead_m() -> float:
    """The path length the emulated controller plans ahead, m: robot_link.motion.LOOKAHEAD - 1 vertices every
    robot_link.cartesian.STEP_M (an overestimate where the tool turns fast and the vias are closer)."""
    from robot_link.cartesian import STEP_M
    from robot_link.motion import LOOKAHEAD

    return (LOOKAHEAD - 1) * STEP_M


def plan_set(scene, traj, *, robot: str = "irb6700", sections: int = 1, increment: float = 0.0,
             collisions: bool = True, zone_m: float | None = None, flow: bool | None = None, **plan_kw) -> dict:
    """The plan.json object of one set on a scene, as `shotsim plan --params` makes it with the default
    cell (car 0.8 m behind the first section, following traj.y0) and `--breaks BREAK_PENALTY`: where no
    roll of the path has a joint path of linear moves, reconfiguration breaks (joint moves with the spray
    off, which the executed layer then shows). zone_m: the corner zone of the linear moves (default
    planner.export.ZONE_M); flow: whether the flow follows the speed (planner.export.flow_dict; None: unless
    pump sync); plan_kw: planner.plan.PlanOptions fields (method, cost, breaks, ...). The slow-downs use the
    emulated controller's look-ahead (controller_lookahead_m). Raises planner.search.NoSolution when the set
    cannot be planned."""
    from planner.export import plan_dict

    rob, cell, secs = plan_set_sections(scene, traj, robot=robot, sections=sections, increment=increment,
                                        collisions=collisions, **plan_kw)
    kw = {} if zone_m is None else {"zone_m": float(zone_m)}
    return plan_dict(rob, cell, secs, traj, flow=flow, lookahead_m=controller_lookahead_m(), **kw)


def plan_set_sections(scene, traj, *, robot: str = "irb6700", sections: int = 1, increment: float = 0.0,
                      collisions: bool = True, **plan_kw) -> tuple:
    """plan_set's planning without the export: (planner.robot.Robot, its default cell following traj.y0,
    [planner.plan.SectionPlan]), the roll about the spray axis chosen as `shotsim plan` chooses it (roll
    "fastest" with the emulated controller's look-ahead, unless plan_kw says otherwise). Raises
    planner.search.NoSolution when the set cannot be planned."""
    from planner.cell import load_cell
    from planner.plan import PlanOptions, plan_sections
    from planner.robot import load_robot

    cell = load_cell(None, robot=robot)
    cell = dataclasses.replace(cell, car_y=cell.car_y + traj.y0)
    rob = load_robot(cell.robot)
    options = PlanOptions(**{"breaks": BREAK_PENALTY, "roll": "fastest", "lookahead_m": controller_lookahead_m(),
                             **plan_kw, "sections": sections, "increment": increment, "collisions": collisions})
    secs = plan_sections(scene, traj, rob, cell, options)
    return rob, cell, secs


def set_speed_bounds(sim_or_scene, traj, *, robot: str = "irb6700", sections: int = 1, increment: float = 0.0,
                     collisions: bool = True, bounds_kw=None, **plan_kw):
    """The robot's speed limits (planner.speed_limits.SpeedBounds) along the set's middle section, planned as
    plan_set plans it (the default cell; sections at increment m, the middle one, sections // 2, bounds).
    sim_or_scene: a shotsim Simulator or Scene; bounds_kw go to planner.speed_limits.speed_bounds
    (v_floor, accel_share, lookahead_m: default the emulator's look-ahead, controller_lookahead_m; None for
    none). Raises planner.search.NoSolution when the set cannot be planned."""
    from planner.speed_limits import section_bounds

    scene = getattr(sim_or_scene, "scene", sim_or_scene)
    rob, cell, secs = plan_set_sections(scene, traj, robot=robot, sections=sections, increment=increment,
                                        collisions=collisions, **plan_kw)
    kw = {"lookahead_m": controller_lookahead_m(), **(bounds_kw or {})}
    return section_bounds(rob, cell, secs[len(secs) // 2], **kw)


def execute_plan(sim, traj, plan: dict, *, pump_period_true: float | None = None) -> tuple:
    """Execute a plan.json object in virtual time and deposit it on sim's scene: (h (nf,) sorted face order
    m, metrics dict: docs/design.md §11 names, projection_time_s (first to last sprayed log row), speeds, robot_time_s,
    joint_fallbacks; the Execution). A plan with pump sync, or pump_period_true (s, the real pump's period),
    runs with the emulated pump (robot_link.pump) and is deposited with the logged pump state."""
    from robot_link.joint_plan import plan_from_dict
    from robot_link.offline import execute
    from shotsim.executed import deposit_steps_sorted, executed_steps

    run = execute(plan_from_dict(plan), pump_period_true=pump_period_true)
    log = run.log
    steps = executed_steps(log["t_s"], log["tcp"], log["axis"], log["spray"], dt=traj.dt, period=traj.period,
                           duty=traj.duty, flow_high=traj.flow_high, phase=traj.phase, pump=log.get("pump"), rate=log.get("pump_rate"))
    h, m = deposit_steps_sorted(sim, steps)
    m.update(robot_time_s=run.robot_time_s, joint_fallbacks=run.fallbacks)
    return h, m, run


def execute_over_layer(sim, plan: dict, params, layer0_m) -> tuple:
    """A plan.json object executed in virtual time (robot_link.offline, the emulator's motion) and deposited by
    the layered model (shotsim.calibrate.predict_layer, its rebound on concrete reading the layer there) over
    layer0_m (nf,) m mesh order, with params (SprayParams): (added (nf,) m mesh order, pumped m³, the
    Execution). The pump and flow as the plan's `params` (Trajectory) and its logged pump rate."""
    from shotsim.calibrate import predict_layer

    steps, run = plan_steps(plan)
    return predict_layer(sim, steps, params, layer0_m), float(np.sum(steps.volume)), run


def plan_steps(plan: dict) -> tuple:
    """A plan.json object executed in virtual time (robot_link.offline, the emulator's motion): (its deposition
    steps, shotsim.executed.ExecutedSteps with the pump and flow of the plan's `params` and its logged pump
    rate; the Execution)."""
    from robot_link.joint_plan import plan_from_dict
    from robot_link.offline import execute
    from shotsim.executed import executed_steps

    run = execute(plan_from_dict(plan))
    log, tr = run.log, plan["params"]
    steps = executed_steps(log["t_s"], log["tcp"], log["axis"], log["spray"], dt=tr["dt"], period=tr["period"],
                           duty=tr["duty"], flow_high=tr["flow_high"], phase=tr.get("phase", 0.0),
                           pump=log.get("pump"), rate=log.get("pump_rate"))
    return steps, run


def lining_pair(sim, traj, layers, metrics, goal, increment=None) -> tuple:
    """Lining metrics of several layers of one set (layers (B, nf) sorted order, metrics: their section
    metric dicts) at one increment: `increment` (m), or else the chooser's pick for layers[0] under the
    goal over the default grid. Returns (increment_m, [lining dict per layer: LINING_KEYS])."""
    y_lo = [m["section_y_lo_m"] for m in metrics]
    y_hi = [m["section_y_hi_m"] for m in metrics]
    reach = lining_reach(y_lo, y_hi, traj.y0)
    h = np.stack([np.asarray(x, np.float32) for x in layers])
    if increment is None or not np.isfinite(increment):
        width = float(metrics[0]["section_width_m"])
        grid = default_increments(width)
        lp = lining_plan(sim, grid, centre_m=traj.y0, reach_m=reach)
        best = choose_increment(lining_metrics(lp, h[:1]), goal)
        increment = float(np.asarray(best["increment_m"])[0])
    increment = float(increment)
    lp = lining_plan(sim, [increment], centre_m=traj.y0, reach_m=reach)
    lin = lining_metrics(lp, h)
    return increment, [{k: float(np.asarray(lin[k])[b, 0]) for k in LINING_KEYS} for b in range(h.shape[0])]


def _flat_row(row: dict, m: dict, lining: dict, increment: float) -> dict:
    """The dataset row with its metric columns replaced by m's (section) and lining's (lining_*)."""
    out = dict(row)
    out.update({k: float(v) for k, v in m.items() if k in row or k.startswith(METRIC_NAMES)})
    out["projection_time_s"] = float(m["projection_time_s"])
    out.update({f"lining_{k}": v for k, v in lining.items()})
    out["increment_m"] = increment
    out[analysis.ADVANCE_COLUMN] = float(advance_m_per_min(increment, m["projection_time_s"]))
    return out


def _side(m: dict, lining: dict, increment: float, lumps: dict) -> dict:
    """The planned or executed side of a candidate (summary.json / --json shape)."""
    t = float(m["projection_time_s"])
    return {"projection_time_s": t, "section": nested(m), "section_width_m": float(m["section_width_m"]),
            "lining": dict(lining, increment_m=increment, advance_m_per_min=float(advance_m_per_min(increment, t))),
            "lumps": lumps}


def section_lumps(sim, h_sorted, ref_cm: float) -> dict:
    """shotsim.lumps.lumps of one section's layer (sorted face order, m) over the faces above ground against
    ref_cm (the lining mean), without the spot list: {k, ref_cm, threshold_cm, max_cm, max_ratio, spots,
    area_m2}."""
    from shotsim.lumps import lumps

    sc = sim.scene
    c = sc.face_centroids
    h = np.asarray(sim.to_mesh_order(np.asarray(h_sorted, np.float32)), np.float64)
    out = lumps(h, sc.faces, sc.face_areas, c, ref_m=max(ref_cm, 1e-6) / 100, mask=c[:, 2] > sc.ground_z + 1e-3,
                limit=0)
    return {k: v for k, v in out.items() if k != "largest"}


def evaluate(sim, row: dict, goal, *, plan_kw=None, shapes=None) -> dict:
    """One candidate: plan, execute, deposit and measure it. Returns {run_id, params, increment_m,
    planned, executed (each: projection_time_s, section {"1/3", "2/3", "3/3"}, section_width_m, lining, lumps:
    section_lumps of the section's layer against its lining mean),
    plan {targets, roll_deg, joint_fallbacks, robot_time_s}, seconds, rows {planned, executed} (the row
    with that side's metric columns, for ranking)}. shapes: the planned run's sizes (shared_shapes), default
    its own."""
    t0 = time.perf_counter()
    traj = analysis.trajectory_of(row)
    plan = plan_set(sim.scene, traj, **(plan_kw or {}))
    out = sim.run(traj, shapes)
    h_p = np.asarray(out.heightmap, np.float32)
    m_p = {k: float(v) for k, v in out.metrics.items()}
    h_e, m_e, run = execute_plan(sim, traj, plan)
    inc = row.get("increment_m")
    inc, (lin_p, lin_e) = lining_pair(sim, traj, [h_p, h_e], [m_p, m_e], goal, None if inc is None else float(inc))
    return {"run_id": row.get("run_id"), "params": traj.to_dict(), "increment_m": inc,
            "planned": _side(m_p, lin_p, inc, section_lumps(sim, h_p, lin_p["mean_cm"])),
            "executed": _side(m_e, lin_e, inc, section_lumps(sim, h_e, lin_e["mean_cm"])),
            "plan": {"targets": len(plan["targets"]), "roll_deg": [s["roll_deg"] for s in plan["sections"]],
                     "breaks": int(plan["search"]["joint_moves"]),
                     "joint_fallbacks": int(m_e["joint_fallbacks"]), "robot_time_s": float(m_e["robot_time_s"])},
            "seconds": time.perf_counter() - t0,
            "rows": {"planned": _flat_row(row, m_p, lin_p, inc), "executed": _flat_row(row, m_e, lin_e, inc)}}


def shared_shapes(sim, trajs) -> list:
    """One shotsim Shapes per trajectory, shared by all sets of one path type and points per circle, so
    that the K planned runs compile once per kind, not once per set (None where a kind cannot be sized:
    its sets then size themselves and report their own error)."""
    from shotsim import ParamError

    kinds: dict = {}
    for i, t in enumerate(trajs):
        kinds.setdefault((t.path, int(t.points_per_circle)), []).append(i)
    out = [None] * len(trajs)
    for idx in kinds.values():
        try:
            common = sim.common_shapes([trajs[i] for i in idx])
        except ParamError:
            continue
        for i in idx:
            out[i] = common
    return out


def choose(table: pa.Table, goal, k: int, *, scene=None, say=None, plan_kw=None) -> dict:
    """The executed-aware choice among the best k rows of `table` under `goal` (analysis.candidates; raises
    NoMatchError when no row meets the goal as planned). Returns {winner: the candidate whose executed
    metrics best meet the goal (the best-scored one when none meets it), winner_row: its dataset row,
    meets_goal: whether the winner's executed metrics meet the goal, candidates: every candidate in the
    order of their executed rank, each with executed_rank, planned_rank, meets_goal, score; skipped: the
    rows that cannot be planned, with the reason}. NoMatchError when none of them can be planned."""
    from shotsim import Simulator

    if k < 1:
        raise InputError(f"--executable must be at least 1, got {k}")
    say = say or (lambda s: None)
    best = analysis.candidates(table, goal)
    if best.num_rows == 0:
        analysis.select(table, goal)                         # raises NoMatchError with the counts
    rows = best.slice(0, k).to_pylist()
    if scene is None:
        scene = analysis.scene_for(rows[0][analysis.DATASET_COLUMN])
    sim = Simulator(scene)
    from planner.search import NoSolution

    cands, kept, skipped = [], [], []
    shapes = shared_shapes(sim, [analysis.trajectory_of(r) for r in rows])
    for i, row in enumerate(rows):
        try:
            c = evaluate(sim, row, goal, plan_kw=plan_kw, shapes=shapes[i])
        except NoSolution as e:
            skipped.append({"run_id": row.get("run_id"), "planned_rank": i + 1, "reason": str(e)})
            say(f"candidate {i + 1}/{len(rows)} {row.get('run_id')}: cannot be planned ({e})")
            continue
        c["planned_rank"] = i + 1
        cands.append(c)
        kept.append(row)
        say(f"candidate {i + 1}/{len(rows)} {row.get('run_id')}: {c['plan']['targets']} targets, "
            f"{c['plan']['breaks']} breaks, executed in {c['plan']['robot_time_s']:.0f} s robot time "
            f"({c['seconds']:.1f} s)")
    if not cands:
        raise NoMatchError(f"none of the best {len(rows)} rows can be planned: {skipped[0]['reason']}")
    ex = pa.Table.from_pylist([c["rows"]["executed"] for c in cands])
    score, meets = analysis.score(ex, goal), analysis.meets(ex, goal)
    order = sorted(range(len(cands)), key=lambda i: (not meets[i], not np.isfinite(score[i]),
                                                     score[i] if np.isfinite(score[i]) else 0.0, i))
    for r, i in enumerate(order):
        cands[i].update(executed_rank=r + 1, meets_goal=bool(meets[i]), score=float(score[i]))
    ranked = [cands[i] for i in order]
    return {"winner": ranked[0], "winner_row": kept[order[0]], "meets_goal": bool(meets[order[0]]),
            "candidates": ranked, "skipped": skipped, "goal": goal.describe()}


def table_lines(result: dict) -> list[str]:
    """Planned against executed for every candidate (spray time s, lining mean cm, lining nstd; the
    single-section mean and nstd), in executed rank order."""
    head = (f"{'rank':>4} {'plan':>4}  {'run_id':<14}{'Δy m':>6}  {'time s':>13}  {'lining mean cm':>15}  "
            f"{'lining nstd':>13}  {'section nstd':>13}  goal")
    lines = [head, " " * 36 + "planned/executed (each column)"]
    for c in result["candidates"]:
        p, e = c["planned"], c["executed"]
        pair = lambda a, b, w, d: f"{a:{w}.{d}f}/{b:<{w}.{d}f}"
        lines.append(f"{c['executed_rank']:>4} {c['planned_rank']:>4}  {str(c['run_id'])[:13]:<14}"
                     f"{c['increment_m']:>6.2f}  {pair(p['projection_time_s'], e['projection_time_s'], 6, 0)}  "
                     f"{pair(p['lining']['mean_cm'], e['lining']['mean_cm'], 7, 2)}  "
                     f"{pair(p['lining']['nstd'], e['lining']['nstd'], 6, 3)}  "
                     f"{pair(p['section']['3/3']['nstd'], e['section']['3/3']['nstd'], 6, 3)}  "
                     f"{'meets' if c['meets_goal'] else 'misses'}")
    return lines


def write_winner(path: str, result: dict, goal) -> dict:
    """Write the winner as a params file (analysis.summary of its row, the format `shotsim simulate
    --params` and `shotsim plan --params` read) with an `executable` object added: the goal, whether the
    executed layer meets it, and the winner's planned and executed sides."""
    from results.export import write_json

    s = analysis.summary(result["winner_row"], goal)
    w = result["winner"]
    s["executable"] = {"goal": result["goal"], "meets_goal": result["meets_goal"], "increment_m": w["increment_m"],
                       "planned": w["planned"], "executed": w["executed"], "plan": w["plan"],
                       "candidates": len(result["candidates"])}
    write_json(path, s)
    return s


# ------------------------------------------------------------------------------------------ a run of sections
RUN_MIN_M = 2.4              # a demo run covers at least this much tunnel (N increments)
LUMP_K = 1.5                 # lumps of a run: spots above this many times the lining mean (shotsim.lumps)
SCHEDULE_RULES = ("executed", "planned")


def plan_to_dir(scene, traj, out_dir: str, *, sections: int = 1, increment: float = 0.0, mesh_info=None,
                **plan_kw) -> dict:
    """Plan a run of `sections` sections of traj at `increment` m on scene as `shotsim plan --params --sections
    --increment --breaks BREAK_PENALTY` does with the default cell (plan_set_sections) and write its files
    (planner.export.PLAN_FILES) into out_dir. Returns the plan.json object."""
    from planner.export import plan_dict, write_plan
    from results.render import render_plan_png

    rob, cell, secs = plan_set_sections(scene, traj, sections=sections, increment=increment, **plan_kw)
    plan = plan_dict(rob, cell, secs, traj, mesh_info=mesh_info)
    title = traj.describe()
    write_plan(out_dir, plan, secs, rob, title=title, picture=lambda png: render_plan_png(png, scene, plan, title=title))
    return plan


def run_geometry(increment: float, width: float, y0: float, *, min_length_m: float = RUN_MIN_M) -> dict:
    """A run of sections at the chosen increment: N sections covering at least min_length_m of tunnel (N
    increments) and enough for a steady middle period (every section whose layer reaches the middle window is
    in the run: N >= 2 ceil((W/2 + Δy/2) / Δy) + 1, docs/lining.md), centred on the chosen set's y0 (first
    section at y0 + (N - 1) Δy / 2). Returns {sections, increment_m, y0_first_m, centre_m}."""
    steady = 2 * math.ceil((0.5 * width + 0.5 * increment) / increment - 1e-9) + 1
    n = max(math.ceil(min_length_m / increment - 1e-9), steady, 2)
    return {"sections": int(n), "increment_m": float(increment), "y0_first_m": y0 + 0.5 * (n - 1) * increment,
            "centre_m": float(y0)}


def run_side(scene, h_mesh, run: dict, projection_time_s: float) -> dict:
    """One side (planned or executed) of a run of sections from its combined layer h (nf,) m mesh order:
    projection_time_s (spray time of the whole run), section (the "3/3" metrics of the run's layer as one
    section), lining (shotsim.lining.run_lining_metrics over the middle period, the window of one increment
    around the run's centre) with advance_m_per_min (N increments in the run's spray time), lumps
    (shotsim.lumps.lumps of the whole layer above ground against LUMP_K x the lining mean)."""
    from shotsim.lining import run_lining_metrics
    from shotsim.lumps import lumps
    from shotsim.metrics import section_metrics

    c = scene.face_centroids
    h = np.asarray(h_mesh, np.float32)
    sec = {k: float(v) for k, v in section_metrics(h, c[:, 1], c[:, 2], scene.ground_z).items()}
    lin = run_lining_metrics(h, c[:, 1], c[:, 2], scene.ground_z, run["increment_m"], centre_m=run["centre_m"])
    lining = {k: float(np.asarray(lin[k])) for k in LINING_KEYS}
    lining.update(increment_m=run["increment_m"],
                  advance_m_per_min=run["sections"] * run["increment_m"] / projection_time_s * 60.0)
    above = c[:, 2] > scene.ground_z + 1e-3
    lm = lumps(h, scene.faces, scene.face_areas, c, ref_m=lining["mean_cm"] / 100, k=LUMP_K, mask=above)
    return {"projection_time_s": float(projection_time_s), "section": {k: sec[k] for k in LINING_KEYS},
            "lining": lining, "lumps": lm}


def spray_time_s(log_path: str) -> float:
    """Seconds of an executed log with the spray on (robot time)."""
    from robot_link.emulator import read_log

    a = read_log(log_path)
    return float(np.sum(np.diff(a["t_s"])[a["spray"][:-1]]))


def run_summary(scene, chosen: dict, run: dict, h_planned, h_executed, *, planned_time_s: float,
                executed_time_s: float, plan: dict | None = None) -> dict:
    """A run's summary (the demo's summary.json): chosen (the params file's params with increment_m and
    run_id), run, planned and executed (run_side of the combined layers, mesh order, m) and their
    difference (lining mean relative, lining nstd, spray time relative); with the run's plan (plan.json's
    dict) its flow (plan.json `flow`), rolls_deg (per section) and slowdowns (without the stretch list)."""
    planned = run_side(scene, h_planned, run, planned_time_s)
    executed = run_side(scene, h_executed, run, executed_time_s)
    diff = {"lining_mean_rel": executed["lining"]["mean_cm"] / planned["lining"]["mean_cm"] - 1.0,
            "lining_nstd": executed["lining"]["nstd"] - planned["lining"]["nstd"],
            "projection_time_rel": executed["projection_time_s"] / planned["projection_time_s"] - 1.0}
    out = {"chosen": dict(chosen["params"], increment_m=run["increment_m"], run_id=chosen.get("run_id")),
           "run": run, "planned": planned, "executed": executed, "difference": diff,
           "executable": chosen.get("executable")}
    if plan is not None:
        sd = plan.get("slowdowns") or {}
        out.update(flow=plan.get("flow"), rolls_deg=[s["roll_deg"] for s in plan["sections"]],
                   slowdowns={k: v for k, v in sd.items() if k != "stretches"})
    return out


# ------------------------------------------------------------------------------------------ schedule or constant
def set_record(doc: dict) -> dict:
    """{run_id, params, lining (the dataset's), executed_lining, meets_goal_executed} of a params file written by
    write_winner (a constant or a scheduled choice)."""
    ex = doc.get("executable") or {}
    return {"run_id": doc.get("run_id"), "params": doc["params"], "lining": doc.get("lining"),
            "executed_lining": (ex.get("executed") or {}).get("lining"), "meets_goal_executed": ex.get("meets_goal")}


def _nstd(rec: dict | None, key: str):
    return ((rec or {}).get(key) or {}).get("nstd")


def _num(v, prec: int) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{prec}f}"


def schedule_choice(block: dict, scheduled: dict | None, rule: str = "executed", why_none: str = "") -> dict:
    """Whether a run uses the scheduled set or keeps the constant one. block: {constant: set_record of the
    constant choice, ...} (returned with the decision added); scheduled: the scheduled choice's params file
    (write_winner's dict), or None when there is none (why_none says why).

    The rule "executed" (default) uses the scheduled set when it meets the goal as executed and its executed
    lining nstd is lower than the constant choice's executed one; "planned" when its planned (dataset) lining
    nstd is lower. Adds used, why, the scheduled set's speed_knots, off_speed_factor, tcp_accel, pump_sync
    (f != 1), scheduled (set_record), gain_rel and gain_rel_executed (1 - scheduled / constant lining nstd)."""
    if rule not in SCHEDULE_RULES:
        raise InputError(f"the schedule rule must be one of {', '.join(SCHEDULE_RULES)}, got {rule!r}")
    if scheduled is None:
        return dict(block, used=False, why=f"constant speed kept: {why_none}", scheduled=None)
    sch, sp, const = set_record(scheduled), scheduled["params"], block["constant"]
    gain = lambda key: (1.0 - _nstd(sch, key) / _nstd(const, key)
                        if _nstd(sch, key) is not None and _nstd(const, key) else None)
    key = "executed_lining" if rule == "executed" else "lining"
    c, v = _nstd(const, key), _nstd(sch, key)
    meets = sch["meets_goal_executed"] if rule == "executed" else True     # write_winner: the goal, planned
    used = bool(meets) and c is not None and v is not None and v < c
    why = (f"scheduled: {rule} lining nstd {v:.4f} < constant {c:.4f} and the goal is met {rule}" if used else
           f"constant speed kept: the scheduled set's {rule} lining nstd {_num(v, 4)} "
           + ("does not meet the goal as executed" if not meets else f"is not lower than the constant choice's {_num(c, 4)}")
           + f" (planned {_num(_nstd(sch, 'lining'), 4)} against {_num(_nstd(const, 'lining'), 4)})")
    return dict(block, used=used, why=why, speed_knots=list(sp.get("speed_knots") or ()),
                off_speed_factor=float(sp.get("off_speed_factor", 1.0)), tcp_accel=float(sp.get("tcp_accel", 2.0)),
                pump_sync=float(sp.get("off_speed_factor", 1.0)) != 1.0, gain_rel=gain("lining"),
                gain_rel_executed=gain("executed_lining"), scheduled=sch)


def schedule_summary(choice: dict, summary: dict, plan: dict) -> dict:
    """A run's `schedule` block: schedule_choice's dict plus `set` (which set the run is: "scheduled" or
    "constant"), the plan's speed_schedule (None for a constant set) and its linear moves' TCP speed range
    (speed_mps_min/max, m/s), and `run` {planned, executed: the run's lining mean_cm, nstd, coverage,
    advance_m_per_min} (summary: run_summary's)."""
    v = [t["speed_mps"] for t in plan["targets"] if t.get("spray") and t.get("motion") != "joint"]
    keys = ("mean_cm", "nstd", "coverage", "advance_m_per_min")
    run = {side: {k: summary[side]["lining"][k] for k in keys} for side in ("planned", "executed")}
    return dict(choice, set="scheduled" if choice["used"] else "constant",
                plan_speed_schedule=plan.get("speed_schedule"), speed_mps_min=min(v) if v else None,
                speed_mps_max=max(v) if v else None, run=run)
