"""Planner benchmark: the full pipeline (mesh path -> IK -> correction -> collisions -> search -> export) for a
straight path and a zigzag-circles path (v 0.4, r 0.2, lambda 2, H = V = 0.1) on the default tunnel.

    .venv/bin/python bench/planner.py [--repeats 3] [--car-y -0.8] [--breaks PENALTY] [--search optimal]

Per stage, the best of --repeats runs, and the best wall time of a whole run (each run redoes everything but
loading the cached scene and robot):
path = ray-cast mesh path (incl. the embree BVH); ik = IK of the targets; correction = §3.4 search for the
targets without a solution; collisions = building the coal world + every lazy query; search = the linear-move
graph (IK of every segment sample) + the search itself; export = plan.json, joints.csv, RAPID, report, PNG.
Baseline in the same run: eager collision checking (every node and every edge sample of the graph, as a
search that checks before it expands would), estimated from the measured per-configuration query cost.
Report (§5, not rerun here): 10 s (straight) and 440 s (zigzag-circles) on a 4-core 1.8 GHz machine.
Ends with `straight_s=<total> zigzag_circles_s=<total>`.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
import time

import _common  # noqa: F401  (sys.path)

import numpy as np  # noqa: E402

CASES = {
    "straight": dict(path="straight", speed=0.5),
    "zigzag-circles": dict(path="zigzag-circles", speed=0.4, radius=0.2, frequency=2.0, h_dist=0.1, v_dist=0.1),
}
STAGES = ("path", "ik", "correction", "collisions", "search", "export")


def run_once(scene, traj, robot, cell, args, out_dir):
    from planner.export import plan_dict, write_plan
    from planner.plan import plan_sections
    from results.render import render_plan_png

    tm = {}
    t0 = time.perf_counter()
    secs = plan_sections(scene, traj, robot, cell, method=args.search, breaks=args.breaks, timings=tm)
    plan = plan_dict(robot, cell, secs, traj, timings=tm)
    write_plan(out_dir, plan, secs, robot, title=traj.path,
               picture=lambda png: render_plan_png(png, scene, plan, title=traj.path))
    tm["export"] = plan["timings_s"]["export"]
    tm["wall"] = time.perf_counter() - t0
    return tm, secs


def eager_estimate(scene, traj, robot, cell, secs):
    """Seconds an eager check of every node and edge sample would take (per-config cost x count)."""
    from planner.ik import ik_tcp
    from planner.plan import collision_checker
    from planner.search import linear_graph

    sp = secs[0]
    g = linear_graph(lambda X: ik_tcp(robot, cell, X, sp.car_y), sp.W_T_tcp, speed=traj.speed, v_max=robot.v_max)
    n_nodes = sum(len(q) for q in g.q)
    n_samples = sum(int(s[:, 1:-1].shape[0] * s[:, 1:-1].shape[1]) for s in g.samples)
    collide = collision_checker(robot, cell, scene, sp.car_y)
    q = np.concatenate(g.q)
    sample = q[np.random.default_rng(0).choice(len(q), size=min(1500, len(q)), replace=False)]
    t0 = time.perf_counter()
    collide(sample)
    per = (time.perf_counter() - t0) / len(sample)
    return per * (n_nodes + n_samples), n_nodes + n_samples, per


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--car-y", type=float, default=-0.8, help="car position (m); the default cell's 0 puts the "
                    "section plane through joint 1 (shoulder singularity at the crown: no linear-only path)")
    ap.add_argument("--breaks", type=float, default=None, help="allow reconfiguration breaks at this penalty "
                    "(default: linear moves only)")
    ap.add_argument("--search", default="optimal")
    args = ap.parse_args()
    from planner.cell import load_cell
    from planner.robot import load_robot
    from planner.scene_build import default_scene
    from shotsim import Trajectory

    scene = default_scene()
    robot = load_robot("irb6700")
    cell = dataclasses.replace(load_cell(robot="irb6700"), car_y=args.car_y)
    print(f"default tunnel: {scene.n_faces} faces; robot {robot.name}, car at y {args.car_y} m; "
          f"search {args.search}, breaks {args.breaks}; best of {args.repeats}; {os.cpu_count()} CPU cores")
    totals = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, kw in CASES.items():
            traj = Trajectory(**kw).validate()
            best = {k: float("inf") for k in STAGES}
            best_total = float("inf")
            for _ in range(args.repeats):
                tm, secs = run_once(scene, traj, robot, cell, args, os.path.join(tmp, name))
                for k in STAGES:
                    best[k] = min(best[k], tm[k])
                best_total = min(best_total, tm["wall"])
            sp = secs[0]
            r = sp.search
            eager_s, n_cfg, per = eager_estimate(scene, traj, robot, cell, secs)
            print(f"\n{name}: {len(sp.q)} targets, {len(sp.unreachable)} unreachable, corrected "
                  f"{int(np.sum(sp.correction != 'none'))}, breaks {len(sp.joint_moves)}, cost {r.cost:.3f} "
                  f"({r.cost_name}), lazy collision queries {r.checks}")
            print(f"  {'stage':<12}{'best s':>9}")
            for k in STAGES:
                print(f"  {k:<12}{best[k]:>9.3f}")
            print(f"  {'total':<12}{best_total:>9.3f}  (wall of the best run; the stages' bests sum to "
                  f"{sum(best.values()):.3f})")
            print(f"  baseline: eager collision checks of all {n_cfg} graph configurations ~ {eager_s:.1f} s "
                  f"({per * 1e3:.2f} ms each) vs lazy {r.checks} -> x{eager_s / max(best['collisions'], 1e-9):.1f} "
                  "on the collision stage")
            totals[name] = best_total
            from planner.plan import collision_checker
            t0 = time.perf_counter()
            collision_checker(robot, cell, scene, sp.car_y)
            print(f"  coal world build alone (runs in a background thread during path + search): "
                  f"{time.perf_counter() - t0:.3f} s")
    print(f"\nstraight_s={totals['straight']:.2f} zigzag_circles_s={totals['zigzag-circles']:.2f}")


if __name__ == "__main__":
    main()
