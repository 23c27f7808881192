"""The touch-up planned against its plan as executed (docs/calibrate.md "The touch-up as executed").

planner.touchup predicts the layer of its passes as an ideal robot would lay them: every raster point at the
pass's speed. The robot does less: targets out of its reach from the pass's car position are dropped, a
reconfiguration break stops the spray over a stretch, the controller's zones round the row ends. So the
touch-up is closed over its own execution, for at most ROUNDS rounds:

1. Round 1: planner.touchup.touchup of the measured layer (the passes, their predicted layer).
2. The passes joined into one plan (planner.touchup_plan.plan_touchup, collisions checked as asked), executed
   in virtual time with the emulator's motion (results.executable.execute_over_layer) over the measured layer,
   the executed layer judged by the requirement.
3. If it fails, the next round plans passes over what the executed plan left short: planner.touchup.touchup
   of the executed layer (the same target rule, its own patches, the car centred behind each). Those passes
   join the earlier ones in one plan (the earlier passes keep their joint paths: plan_touchup's prior), which
   is executed and judged again (step 2).

The result is the last round's plan and its executed layer, whether or not it passes (the caller reports it);
a round that finds nothing to add (planner.touchup.TouchupError) ends the rounds, and so does one whose new
passes cannot be joined into the plan (planner.search.NoSolution: the round before is kept).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

ROUNDS = 3


class ExecutedTouchup(NamedTuple):
    """touchup: planner.touchup.touchup's dict for all rounds' passes together (passes, predicted_m: the
    measured layer plus every round's ideal deposit, after: it judged; the concrete of all passes; the missing
    volumes of round 1's deficit); plan: plan.json's dict (planner.touchup_plan.touchup_plan_dict); tp: the
    planner.touchup_plan.TouchupPlan; added_m (nf,) m mesh order: the executed plan's layer over the measured
    one; pumped_m3; run: the robot_link.offline.Execution; executed: planner.touchup.judge of the measured
    layer plus added_m; rounds: [{round, passes (added this round), targets, unreachable, joint_moves (of the
    round's joined plan), predicted (the round's own prediction: the layer it started from plus its passes'
    ideal deposit), executed (the joined plan as executed): each {mean_cm, min_m2_cm, passes}}]."""
    touchup: dict
    plan: dict
    tp: object
    added_m: np.ndarray
    pumped_m3: float
    run: object
    executed: dict
    rounds: list


def _round_record(k: int, new_passes: list, plan: dict, tp, predicted: dict, executed: dict) -> dict:
    sec, keys = tp.sections, ("mean_cm", "min_m2_cm", "passes")
    return {"round": k, "passes": len(new_passes), "targets": len(plan["targets"]),
            "unreachable": int(sum(len(s.unreachable) for s in sec)),
            "joint_moves": int(sum(len(s.joint_moves) for s in sec)),
            "predicted": {key: predicted[key] for key in keys}, "executed": {key: executed[key] for key in keys}}


def executed_touchup(sim, measured_m, goal, params, *, judged, flow_lps: float = 4.0, collisions: bool = True,
                     lookahead_m: float | None = None, rounds: int = ROUNDS, timings: dict | None = None,
                     mesh_info=None, say=None) -> ExecutedTouchup | dict:
    """The touch-up of a measured layer (nf,) m mesh order (NaN: unmeasured) on sim's scene to meet goal
    (shotsim.goal.Goal) with params (SprayParams), closed over its plan as executed (module doc). judged (nf,)
    bool: the faces the executed layer is judged on (the passes are planned on planner.touchup.touchup's own
    default faces: the wall above the floor band, measured). lookahead_m: the controller's look-ahead for the
    slow-downs (planner.touchup_plan.plan_touchup); timings and mesh_info as plan.json records them. Returns an
    ExecutedTouchup, or planner.touchup.touchup's dict alone when the layer needs no touch-up. Raises
    planner.touchup.TouchupError when round 1 finds no touch-up, and the planner's one-line errors (NoSolution,
    TransitError) when round 1's passes cannot be joined; a later round whose passes cannot be joined ends the
    rounds with the round before (its record's `plan_error` says why)."""
    from planner.search import NoSolution
    from planner.touchup import TouchupError, judge, touchup
    from planner.touchup_plan import plan_touchup, touchup_plan_dict
    from results.executable import execute_over_layer
    from shotsim.goal import judged_wall

    scene, say = sim.scene, say or (lambda *_: None)
    seen = np.isfinite(measured_m)
    layer0 = np.nan_to_num(measured_m)
    r = touchup(sim, measured_m, goal, params, flow_lps=flow_lps)
    if not r["passes"]:
        return r
    flow_lps = r["flow_lps"]                    # the pump's one set-point for every round's passes (step 5)
    passes, ideal, tp, log = list(r["passes"]), r["predicted_m"] - layer0, None, []
    new, predicted = passes, r["after"]
    for k in range(1, max(int(rounds), 1) + 1):
        try:
            tp_k = plan_touchup(scene, passes, flow_lps=flow_lps, collisions=collisions, lookahead_m=lookahead_m,
                                timings=timings, prior=tp)
        except NoSolution as e:
            if tp is None:
                raise
            log.append({"round": k, "passes": len(new), "plan_error": str(e)})
            passes, ideal = passes[:len(passes) - len(new)], ideal_before
            break
        tp = tp_k
        plan = touchup_plan_dict(tp, mesh_info=mesh_info, timings=timings)
        added, pumped, run = execute_over_layer(sim, plan, params, layer0)
        executed = judge(scene, np.where(judged, layer0 + added, np.nan), goal, judged)
        log.append(_round_record(k, new, plan, tp, predicted, executed))
        say(f"round {k}: {len(passes)} pass(es), {len(plan['targets'])} targets; executed "
            f"{'passes' if executed['passes'] else 'fails'}: mean {executed['mean_cm']:.2f} cm, per-m² min "
            f"{executed['min_m2_cm']:.2f} cm")
        if executed["passes"] or k >= rounds:
            break
        base = np.where(seen, layer0 + added, np.nan)
        try:                                    # the next round: what the executed plan left short
            more = touchup(sim, base, goal, params, flow_lps=flow_lps, flow_min_lps=flow_lps)
        except TouchupError:
            break
        if not more["passes"]:
            break
        first = 1 + max(p.patch for p in passes)
        new = [p._replace(patch=first + p.patch) for p in more["passes"]]
        passes, predicted, ideal_before = passes + new, more["after"], ideal
        ideal = ideal + more["predicted_m"] - np.nan_to_num(base)
    out = dict(r)
    out["passes"] = passes
    out["predicted_m"] = layer0 + ideal
    wall = judged_wall(scene.face_centroids[:, 2], scene.ground_z) & seen       # touchup's own faces
    out["after"] = judge(scene, np.where(wall, layer0 + ideal, np.nan), goal, wall) if len(passes) > len(r["passes"]) \
        else r["after"]
    out["added_m3"] = float(sum(p.volume_m3 for p in passes))
    out["in_place_m3"] = float(np.sum(ideal * scene.face_areas))
    return ExecutedTouchup(out, plan, tp, added, pumped, run, executed, log)
