"""Benchmark and accuracy check of the calibration and the touch-up on the default 8 m tunnel (docs/calibrate.md).

    python bench/calibrate.py [--sections N] [--method gauss-newton|lbfgs] [--json OUT.json]

The executed run: N sections (default 3) at 0.6 m increments of examples/params.json (straight circles), each
executed at its constant speed (shotsim.executed.planned_log) one after the other, so that later sections spray
on the layer of the earlier ones. The "true" layer: the hidden parameters (efficiency 0.85, spread 1.15, the
crown's zone term 1.5 x 0.15, rebound on concrete 0.05) with 3 mm noise per face. Timed in this process, wall
clock, compilation included, in this order:

- baseline: one `Simulator.run` of the same trajectory on a fresh Simulator (compile + run): the ratio's unit;
- calibrate: what `shotsim calibrate` does after reading its files: the calibration Simulator, the fit, the
  in-sample prediction and the 2-fold hold-out;
- touchup: `planner.touchup.touchup` and the robot check on a 6.5 cm layer with a 1.5 cm patch of about 1 m².

Accuracy: every parameter against its hidden value, and another trajectory (v 0.4 m/s, r 0.3 m, 2 /m, at
y0 - 0.3 m) predicted with the fitted and with the default parameters against its true layer, per m² p95. The
load average is printed: a loaded machine's numbers are ratios first.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import _common  # noqa: F401  (runtime settings before jax)
import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
HIDDEN = dict(efficiency=0.85, spread=1.15, rebound_zone=0.225, rebound_concrete=0.05)


def run_steps(sim, traj, sections: int, increment: float):
    """ExecutedSteps of the sections executed one after another at constant speed."""
    from shotsim.executed import executed_steps, planned_log

    logs, t0 = [], 0.0
    for k in range(sections):
        t = dataclasses.replace(traj, y0=traj.y0 - k * increment)
        out = sim.run(t)
        n = int(out.n_steps)
        tt, p, a, s = planned_log(np.asarray(out.tcp)[:n], np.asarray(out.axis)[:n], speed=t.speed)
        logs.append((tt + t0, p, a, s))
        t0 += tt[-1] + 1.0
    t, p, a, s = (np.concatenate(x) for x in zip(*logs))
    s[np.cumsum([len(x[0]) for x in logs])[:-1] - 1] = False        # the spray off between sections
    return executed_steps(t, p, a, s, dt=traj.dt, period=traj.period, duty=traj.duty, flow_high=traj.flow_high,
                          phase=traj.phase)


def timed_baseline(scene):
    """(examples/params.json's Trajectory, a fresh Simulator of scene, the seconds of its first run: compile +
    run), the benchmarks' unit."""
    import jax

    from shotsim import Simulator, Trajectory

    with open(os.path.join(ROOT, "examples", "params.json")) as fh:
        doc = json.load(fh)
    traj = Trajectory.from_dict(doc.get("params", doc))
    t0 = time.perf_counter()
    sim0 = Simulator(scene)
    jax.block_until_ready(sim0.run(traj).heightmap)
    return traj, sim0, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sections", type=int, default=3)
    ap.add_argument("--json", default=None)
    ap.add_argument("--method", default="gauss-newton", choices=("gauss-newton", "lbfgs"))
    args = ap.parse_args(argv)

    from planner import touchup as tu
    from planner.scene_build import default_scene
    from shotsim import Simulator, SprayParams
    from shotsim.goal import Goal
    from sweeps import calibrate as cal

    load0 = os.getloadavg()
    scene = default_scene()
    traj, sim0, t_base = timed_baseline(scene)

    sim_true = Simulator(scene, cal.calibration_model())
    steps = run_steps(sim_true, traj, args.sections, 0.6)
    true = SprayParams.of(**HIDDEN)
    h = cal.predict_layer(sim_true, steps, true)
    rng = np.random.default_rng(0)
    meas = cal.Measured(h + rng.normal(0, 0.003, h.shape), np.full(h.shape, 0.003), np.ones(h.shape, bool),
                        scene.face_centroids[:, 1], scene.face_areas)

    t0 = time.perf_counter()
    sim = Simulator(scene, cal.calibration_model())
    fit = cal.fit_params(sim, steps, meas, method=args.method)
    cal.cell_errors(scene, cal.predict_layer(sim, steps, fit.params), meas.thickness_m, meas.mask)
    hold = cal.holdout(sim, steps, meas, method=args.method)
    t_cal = time.perf_counter() - t0
    print(f"baseline {t_base:.1f} s, calibrate {t_cal:.1f} s: {fit.values} held {sorted(fit.held)}", flush=True)

    other = dataclasses.replace(traj, speed=0.4, radius=0.3, frequency=2.0, y0=traj.y0 - 0.3)
    st2 = run_steps(sim, other, 1, 0.6)
    wall = scene.face_centroids[:, 2] > scene.ground_z + 0.01
    truth2 = cal.predict_layer(sim, st2, true)
    pred = {k: cal.cell_errors(scene, cal.predict_layer(sim, st2, p), truth2, wall)
            for k, p in (("fitted", fit.params), ("default", SprayParams.of()))}

    c = scene.face_centroids
    th = np.arctan2(c[:, 2] - 2.55, c[:, 0])
    layer = np.where(wall, 0.065, np.nan)
    layer[(np.abs(th - 0.6) < 0.35) & (np.abs(c[:, 1] - traj.y0) < 0.6)] = 0.015
    t0 = time.perf_counter()
    r = tu.touchup(Simulator(scene, cal.fitted_model(sim0.layout.model, fit.params), params=fit.params), layer, Goal.preset("bane-nor"), fit.params, mask=wall)
    robot = tu.robot_check(scene, r["passes"])
    t_tu = time.perf_counter() - t0

    out = {"device": _common.describe_devices(), "faces": scene.n_faces, "steps": int(steps.tcp.shape[0]),
           "load_before": load0, "load_after": os.getloadavg(),
           "baseline_s": t_base, "calibrate_s": t_cal, "touchup_s": t_tu,
           "calibrate_over_baseline": t_cal / t_base, "touchup_over_baseline": t_tu / t_base, "method": args.method,
           "values": fit.values, "se": fit.se, "held": fit.held,
           "rel_error": {k: (fit.values[k] - float(np.asarray(getattr(true, k)))) / float(np.asarray(getattr(true, k)))
                         for k in fit.free},
           "other_trajectory_per_m2": pred, "holdout": hold,
           "touchup": {"before": r["before"], "after": r["after"], "passes": len(r["passes"]),
                       **{k: r[k] for k in ("added_m3", "missing_m3", "missing_over_rebound_m3", "missing_with_rebound_m3",
                                           "in_place_m3")},
                       "robot": robot}}
    _common.emit_json(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
