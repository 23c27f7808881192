"""`shotsim touchup`: plan a second pass over the thin patches of a measured layer (planner.touchup,
docs/calibrate.md "Touch-up").

    shotsim touchup --measured DIR [--model FILE] [--require RULES|PRESET|FILE.toml] --out DIR [--flow-lps Q]
                    [--no-collisions]

--measured: a `shotsim measure` output (its mesh.ply is the scene); --model: the (calibrated) spray model.

The touch-up is closed over its plan as executed (results.touchup_rounds): where the plan executed by the
emulator's motion model leaves the layer short of the requirement, the shortfall is planned again and joined
into the plan, for at most results.touchup_rounds.ROUNDS rounds.

Outputs in DIR: passes.csv (pass, tcp_x, tcp_y, tcp_z, axis_x, axis_y, axis_z, speed_mps, repeats: the TCP
path of every pass, all rounds, with the programmed speed of the move ending at each point on its first
traversal), predicted.npy ((nf,) float32 m, the layer after the touch-up, mesh face order),
the plan for the robot (planner.touchup_plan: the passes joined into one plan through the planner's checks;
the files of `shotsim plan`: plan.json, joints.csv, Shotcrete.mod, report.txt; `shotsim send DIR` sends it),
executed.npy (the layer after the plan executed by the emulator's motion model, robot_link.offline) and
touchup.json (before, after and executed judged by the requirement, the passes, the concrete, the robot check,
the plan, the rounds) last. Without a pass (the layer already passes) there is no plan.
"""
from __future__ import annotations

import os

from shotsim_cli import output
from shotsim_cli.args import add_require_arguments, check_out_dir, require_from_args
from shotsim_cli.model_flags import add_model_argument, model_from_args

OUTPUT_FILES = ("passes.csv", "predicted.npy", "touchup.json")
PLAN_OUTPUT_FILES = ("plan.json", "joints.csv", "Shotcrete.mod", "report.txt", "executed.npy")


def add_arguments(p) -> None:
    p.add_argument("--measured", required=True, metavar="DIR", help="the measured layer (shotsim measure's DIR)")
    add_require_arguments(p, design=False)
    p.set_defaults(require="bane-nor")              # the touch-up needs a minimum: bane-nor's unless given
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    add_model_argument(p)
    p.add_argument("--flow-lps", type=float, default=4.0, metavar="Q", help="pump flow of the touch-up passes, L/s "
                   "(default: %(default)s), turned down to a quarter of it where the deficits are too shallow for "
                   "the passes' top speed (touchup.json's concrete.flow_lps)")
    p.add_argument("--no-collisions", action="store_true", help="skip the robot's collision checks")
    output.add_json_argument(p, "touchup.json")
    output.add_quiet_argument(p, "the after line")


def _write_passes(path: str, passes) -> None:
    import csv

    import numpy as np

    from planner.touchup import pass_polyline
    from shotsim.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="ascii") as fh:
        w = csv.writer(fh)
        w.writerow(("pass", "tcp_x", "tcp_y", "tcp_z", "axis_x", "axis_y", "axis_z", "speed_mps", "repeats"))
        for k, p in enumerate(passes):
            speed = pass_polyline(p)[2]
            speed = np.r_[speed[:1], speed[:len(p.tcp) - 1]]          # the move ending at each point, 1st traversal
            for q, a, v in zip(p.tcp, p.axis, speed):
                w.writerow([k] + [f"{x:.6f}" for x in (*q, *a)] + [f"{v:.4f}", p.repeats])


def _plan_and_execute(out_dir, measured_dir, scene, sim, mesh_info, th, goal, params, mask, *, flow_lps,
                      collisions, say) -> tuple:
    """The touch-up closed over its plan as executed (results.touchup_rounds: the passes joined into a plan,
    executed in virtual time over the measured layer, the shortfall planned again), the plan's files and
    executed.npy written into out_dir: (planner.touchup.touchup's dict of all the passes, touchup.json's
    `robot`, `executed`, `plan` and `rounds` entries; without passes: `executed`, `plan` None)."""
    import numpy as np

    from planner.export import write_plan
    from results.executable import controller_lookahead_m
    from results.export import write_npy
    from results.touchup_rounds import executed_touchup

    timings = {}
    ex = executed_touchup(sim, th, goal, params, judged=mask, flow_lps=flow_lps, collisions=collisions,
                          lookahead_m=controller_lookahead_m(), timings=timings, mesh_info=mesh_info, say=say)
    if isinstance(ex, dict):                              # the layer passes already: no plan
        return ex, {"robot": [], "executed": None, "plan": None, "rounds": []}
    tp, run, plan = ex.tp, ex.run, ex.plan
    write_plan(out_dir, plan, tp.sections, tp.robot, title=f"touch-up of {measured_dir}")
    layer0 = np.nan_to_num(th)
    write_npy(os.path.join(out_dir, "executed.npy"), (layer0 + ex.added_m).astype(np.float32))
    say(f"plan     {len(plan['targets'])} targets in {len(tp.sections)} pass(es), "
        f"{len(tp.transits)} transit(s); executed in {run.robot_time_s:.1f} s robot time")
    robot = [{"patch": int(p.patch), "targets": int(len(sp.q) + len(sp.unreachable)),
              "reachable": float(len(sp.q) / max(len(sp.q) + len(sp.unreachable), 1)),
              "reachable_corrected": float(len(sp.q) / max(len(sp.q) + len(sp.unreachable), 1)),
              "car_y_m": float(sp.car_y)} for p, sp in zip(tp.passes, tp.sections)]
    a = scene.face_areas
    return ex.touchup, {
        "robot": robot, "rounds": ex.rounds,
        "executed": {**ex.executed, "pumped_m3": ex.pumped_m3, "in_place_m3": float(np.sum(ex.added_m * a)),
                     "robot_time_s": float(run.robot_time_s), "joint_fallbacks": int(run.fallbacks)},
        "plan": {"targets": len(plan["targets"]), "sections": len(tp.sections), "transits": tp.transits,
                 "unreachable": len(plan["unreachable"]), "joint_moves": plan["search"]["joint_moves"],
                 "slowdowns": {k: v for k, v in plan["slowdowns"].items() if k != "stretches"}}}


def run(args) -> int:
    import math

    from shotsim.errors import InputError

    goal = require_from_args(args)
    model, params = model_from_args(args)
    if not (math.isfinite(args.flow_lps) and args.flow_lps > 0):
        raise InputError(f"--flow-lps must be a flow > 0 L/s, got {args.flow_lps}")
    check_out_dir(args.out)
    doc, r, _ = touchup_dir(args.measured, args.out, goal, model, params, flow_lps=args.flow_lps,
                            collisions=not args.no_collisions, say=output.say_for(args))
    if args.json:
        output.emit_json(doc)
        return 0
    c = doc["concrete"]
    b, a, ex = r["before"], r["after"], doc["executed"]
    verdict = lambda j: f"{'passes' if j['passes'] else 'fails'} {doc['require']}: mean {j['mean_cm']:.2f} cm, " \
                        f"per-m² min {j['min_m2_cm']:.2f} cm"
    lines = [f"after    {verdict(a)} (before: {'passes' if b['passes'] else 'fails'}, mean {b['mean_cm']:.2f}, "
             f"min {b['min_m2_cm']:.2f} cm)",
             f"passes   {len(r['passes'])} over the thin patches: {c['added_m3']:.3f} m³ pumped for {c['missing_m3']:.3f} "
             f"m³ missing ({c['missing_over_rebound_m3']:.3f} m³ with its rebound, "
             f"{c['missing_with_rebound_m3']:.3f} m³ with the efficiency's loss too)",
             "robot    " + ", ".join(f"pass {x['patch']}: {100 * x['reachable_corrected']:.0f} % of {x['targets']} "
                                     "targets planned" for x in doc["robot"])]
    if ex is not None:
        lines.append(f"executed {verdict(ex)}; {ex['pumped_m3']:.3f} m³ pumped")
    print(lines[0] if args.quiet else "\n".join(lines))
    return 0


def touchup_dir(measured_dir: str, out_dir: str, goal, model, params, *, flow_lps: float = 4.0,
                collisions: bool = True, say=None) -> tuple:
    """Plan the touch-up of the measured layer in measured_dir (`shotsim measure`'s DIR: its mesh.ply the scene,
    the faces it judged) to meet goal (a shotsim.goal.Goal) with the spray model (model, params), join its
    passes into a plan and execute it, and write out_dir's files (module docstring; touchup.json last).
    Returns (touchup.json's dict, planner.touchup.touchup's result, the Simulator)."""
    import numpy as np

    from planner.scene_cache import load_scene_for
    from results.export import write_json, write_npy
    from shotsim import Simulator
    from shotsim.errors import InputError
    from sweeps.calibrate import read_measured

    mesh = os.path.join(measured_dir, "mesh.ply")
    if not os.path.isfile(mesh):
        raise InputError(f"{measured_dir}: no mesh.ply (the output of shotsim measure)")
    scene, info = load_scene_for(mesh, say=say)
    meas = read_measured(measured_dir, scene)
    sim = Simulator(scene, model, params=params)
    th = np.where(meas.mask & meas.judged, meas.thickness_m, np.nan)
    mask = meas.mask & meas.judged                 # measure's judged faces: above the floor band already
    os.makedirs(out_dir, exist_ok=True)
    r, ran = _plan_and_execute(out_dir, measured_dir, scene, sim, info, th, goal, params, mask, flow_lps=flow_lps,
                               collisions=collisions, say=say)
    _write_passes(os.path.join(out_dir, "passes.csv"), r["passes"])
    write_npy(os.path.join(out_dir, "predicted.npy"), r["predicted_m"].astype(np.float32))
    doc = {"measured": os.path.abspath(measured_dir), "require": goal.describe(), "before": r["before"],
           "after": r["after"], "executed": ran["executed"], "target_cm": float(r["target_m"].max() * 100),
           "concrete": {k: r[k] for k in ("added_m3", "missing_m3", "missing_with_rebound_m3", "in_place_m3",
                                          "missing_over_rebound_m3", "flow_lps")},
           "passes": [{"patch": p.patch, "faces": int(len(p.faces)), "targets": int(len(p.tcp)),
                       "speed_mps": p.speed_mps, "speed_min_mps": float(p.knots_mps.min()), "repeats": p.repeats,
                       "volume_m3": p.volume_m3,
                       "missing_m3": p.missing_m3, "y_m": list(p.y_m), "s_m": list(p.s_m)} for p in r["passes"]],
           "robot": ran["robot"], "plan": ran["plan"], "rounds": ran["rounds"],
           "files": list(OUTPUT_FILES) + (list(PLAN_OUTPUT_FILES) if r["passes"] else [])}
    c = doc["concrete"]
    c["ratio"] = c["added_m3"] / c["missing_with_rebound_m3"] if c["missing_with_rebound_m3"] else None
    c["ratio_strict"] = c["added_m3"] / c["missing_over_rebound_m3"] if c["missing_over_rebound_m3"] else None
    write_json(os.path.join(out_dir, "touchup.json"), doc)
    return doc, r, sim
