"""Benchmark and concrete figure of the touch-up on the default 8 m tunnel (docs/calibrate.md "Touch-up").

    python bench/touchup.py [--json OUT.json] [--insets]

The model: the calibration's hidden parameters (efficiency 0.85, spread 1.15, the crown's zone term 1.5 x 0.15,
rebound on concrete 0.05; bench/calibrate.py recovers them within 0.3 % except the rebound on concrete, -2.4 %)
standing in for a calibrated model.json. The measured layer: 6.5 cm with two thin patches (1.5 cm on the right
wall at y -0.6..0.6 m, 2 cm on the left wall at y 1.5..2.5 m), which fails bane-nor. Timed in this process,
wall clock, compilation included, in this order:

- baseline: one `Simulator.run` of examples/params.json on a fresh Simulator (compile + run): the ratio's unit;
- touchup: planner.touchup.touchup (patches, insets, speeds, the predicted layer judged);
- plan: planner.touchup_plan.plan_touchup + touchup_plan_dict (IK, search with collisions, transits);
- execute: results.executable.execute_over_layer (the emulator's motion in virtual time, the layered model).

The concrete: pumped (planned and executed) against the missing volume over 1 - R (R the model's rebound on each
face at a perpendicular attack over the measured layer, the strict reading) and over e (1 - R). --insets: the
same touch-up at every fixed inset of planner.touchup.INSETS_M (the trade-off: overspray against the patch's edge
left thin, as the share of the patch's area still below the requirement's minimum face by face).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import _common  # noqa: F401  (runtime settings before jax)
import numpy as np



def measured_layer(scene):
    """(layer (nf,) m, NaN below the wall; wall (nf,) bool): 6.5 cm with the two thin patches."""
    c = scene.face_centroids
    th = np.arctan2(c[:, 2] - 2.55, c[:, 0])
    wall = c[:, 2] > scene.ground_z + 0.01
    layer = np.where(wall, 0.065, np.nan)
    layer[(np.abs(th - 0.6) < 0.35) & (np.abs(c[:, 1]) < 0.6)] = 0.015
    layer[(np.abs(th - (np.pi - 0.6)) < 0.3) & (np.abs(c[:, 1] - 2.0) < 0.5)] = 0.02
    return layer, wall


def concrete(scene, r, layer, wall, goal):
    """The figures of one touch-up result r: ratios, overspray share, patch area below the minimum."""
    from planner.touchup import min_rule_cm

    a = scene.face_areas
    added = (r["predicted_m"] - np.nan_to_num(layer)) * a
    patch = np.zeros(scene.n_faces, bool)
    for p in r["passes"]:
        patch[p.faces] = True
    lo = min_rule_cm(goal)[0] / 100
    return {"pumped_m3": r["added_m3"], "missing_m3": r["missing_m3"],
            "missing_over_rebound_m3": r["missing_over_rebound_m3"],
            "missing_with_rebound_m3": r["missing_with_rebound_m3"], "in_place_m3": r["in_place_m3"],
            "ratio_strict": r["added_m3"] / r["missing_over_rebound_m3"],
            "ratio_with_efficiency": r["added_m3"] / r["missing_with_rebound_m3"],
            "overspray_share": float(added[~patch].sum() / added.sum()),
            "patch_below_min_share": float(a[patch & (r["predicted_m"] < lo)].sum() / a[patch].sum()),
            "after": r["after"], "passes": [(p.speed_mps, p.repeats, len(p.tcp)) for p in r["passes"]]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--insets", action="store_true", help="also the touch-up at every fixed inset")
    args = ap.parse_args(argv)

    from calibrate import HIDDEN, timed_baseline
    from planner import touchup as tu
    from planner.scene_build import default_scene
    from planner.touchup_plan import plan_touchup, touchup_plan_dict
    from results.executable import controller_lookahead_m, execute_over_layer
    from shotsim import Simulator, SprayParams
    from shotsim.goal import Goal
    from sweeps import calibrate as cal

    load0 = os.getloadavg()
    scene = default_scene()
    _, sim0, t_base = timed_baseline(scene)

    params = SprayParams.of(**HIDDEN)
    goal = Goal.preset("bane-nor")
    layer, wall = measured_layer(scene)
    t0 = time.perf_counter()
    sim = Simulator(scene, cal.fitted_model(sim0.layout.model, params), params=params)
    r = tu.touchup(sim, layer, goal, params, mask=wall)
    t_tu = time.perf_counter() - t0
    t0 = time.perf_counter()
    tm = {}
    tp = plan_touchup(scene, r["passes"], lookahead_m=controller_lookahead_m(), timings=tm)
    plan = touchup_plan_dict(tp, timings=tm)
    t_plan = time.perf_counter() - t0
    t0 = time.perf_counter()
    added, pumped, run = execute_over_layer(sim, plan, params, np.nan_to_num(layer))
    ex = tu.judge(scene, np.where(wall, np.nan_to_num(layer) + added, np.nan), goal, wall)
    t_ex = time.perf_counter() - t0

    out = {"device": _common.describe_devices(), "faces": scene.n_faces, "load_before": load0,
           "load_after": os.getloadavg(), "baseline_s": t_base, "touchup_s": t_tu, "plan_s": t_plan,
           "execute_s": t_ex, "touchup_plan_execute_over_baseline": (t_tu + t_plan + t_ex) / t_base,
           "before": r["before"], "planned": concrete(scene, r, layer, wall, goal),
           "plan": {"targets": len(plan["targets"]), "sections": len(plan["sections"]),
                    "transits": tp.transits, "unreachable": len(plan["unreachable"]),
                    "slowdown_share": plan["slowdowns"]["share"], "slowdown_extra_s": plan["slowdowns"]["extra_s"],
                    "timings_s": tm},
           "executed": {**ex, "pumped_m3": pumped, "ratio_strict": pumped / r["missing_over_rebound_m3"],
                        "robot_time_s": run.robot_time_s, "joint_fallbacks": run.fallbacks}}
    if args.insets:
        out["insets"] = {}
        ladder = tu.INSETS_M
        for inset in ladder:
            tu.INSETS_M = (inset,)
            try:
                out["insets"][inset] = concrete(scene, tu.touchup(sim, layer, goal, params, mask=wall), layer, wall,
                                                goal)
            except tu.TouchupError as e:
                out["insets"][inset] = {"error": str(e)}
            print(f"inset {inset}: {out['insets'][inset]}", flush=True)
        tu.INSETS_M = ladder
    _common.emit_json(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
