"""The demo's site loop (`make demo` steps 7-11): what a crew does after the robot sprayed, on the demo's run.

7. the tunnel  the layer the tunnel "got": the executed log deposited with spray parameters that differ from the
               defaults (TRUE_PARAMS: less efficient, a wider spray, rebound on concrete), written as a layer
               directory `scan synth --layer` reads. It stands in for the sprayed tunnel: no later step reads it,
               only the scans of it and the executed log, as on site
8. scan        a synthetic before/after pair of laser scans of it (results.scan_files.write_synth_dir, SCAN)
9. measure     the layer per face from the two scans on the run's mesh (planner.measure, results.measure_files),
               judged over the run's steady band by the site's requirement SITE_REQUIRE (planner.compliance)
10. calibrate  the spray parameters fitted to the measured layer from the executed log (sweeps.calibrate), and the
               run predicted again with them
11. touch up   short passes over the patches that fail the requirement (planner.touchup through
               `shotsim touchup`'s touchup_dir), their layer predicted with the calibrated model, joined into a
               plan and executed in virtual time, and judged again; the executed plan deposited on the stand-in
               says whether the tunnel itself now passes

Each step prints the `shotsim` command line it stands for. `loop(...)` returns summary.json's `loop` block: the
stand-in, the requirement, one row per stage (predicted, measured, calibrated prediction, after touch-up: mean,
per-m² minimum, p5, pass/fail, concrete per metre), the per-m² errors between them, the parameters (default,
stand-in, fitted), the concrete ledger of both passes (shotsim.ledger) and each step's own record and wall time.
"""
from __future__ import annotations

import os
import shutil
import time

import numpy as np

SITE_REQUIRE = "mean>=4.5cm,min>=4.4cm/m2"   # the demo plans to 5 ± 0.5 cm; the site asks this of the sprayed layer
TRUE_PARAMS = {"efficiency": 0.88, "spread": 1.1, "rebound_concrete": 0.05}
SCAN = {"spacing_m": 0.015, "noise_mm": 3.0, "outliers": 0.02, "seed": 11}    # scan synth's flags
FOLDS = None                 # calibrate --no-validate: the hold-out fits would double the step's time
FLOW_LPS = 4.0               # touchup --flow-lps (its default)
STAND_IN = ("The tunnel's layer is a stand-in: the executed log deposited with spray parameters that differ from "
            "the defaults ({}). The scans, the measurement, the calibration and the touch-up see only the scans "
            "and the log, as on site; the stand-in is read again only to say whether the tunnel passes.")


def stand_in_text() -> str:
    return STAND_IN.format(", ".join(f"{k} {v:g}" for k, v in TRUE_PARAMS.items()))


def judged_band(run: dict, width_m: float) -> tuple:
    """(lo, hi) m of chainage the loop judges: the run's steady band, where every section whose layer reaches
    is in the run (its N increments less one section width, at least one increment), about its centre."""
    half = max(0.5 * (run["sections"] * run["increment_m"] - width_m), 0.5 * run["increment_m"])
    return run["centre_m"] - half, run["centre_m"] + half


def stage(name: str, rep: dict, *, note: str = "", concrete_m3_per_m=None) -> dict:
    """A row of the loop's table (results.run_report.loop_table) from a compliance report."""
    st = rep["stats"]
    return {"stage": name, "mean_cm": st["mean_cm"], "min_cm": st["m2_min_cm"], "p5_cm": st.get("p5_cm"),
            "passes": rep["passes"], "concrete_m3_per_m": concrete_m3_per_m, "note": note}


def ledger_record(sim, steps, h_mesh, source: str, run_m: float) -> dict:
    """The shotsim.ledger record of steps (shotsim.executed.ExecutedSteps) deposited as h_mesh (nf,) m on sim
    (its params), per metre of the run (run_m m): the layer without rebound from shotsim.calibrate's layered
    model, the kernel the loop has compiled for these steps."""
    from shotsim.calibrate import predict_layer
    from shotsim.ledger import footprint_share, ledger_of, without_rebound

    gross = predict_layer(sim, steps, without_rebound(sim.params))
    led = ledger_of(sim.scene, h_mesh, gross, float(np.sum(steps.volume)),
                    footprint_share(sim.layout.model, sim.params), source=source)
    return led.to_dict(increment_m=run_m)


def tunnel_and_scan(d: dict, sim_dir: str, *, say, command) -> tuple:
    """Steps 7-8: the stand-in's layer of the executed run of sim_dir into d["tunnel"] (heightmap.npy, mesh.ply),
    its scan pair into d["scan"]. Returns (the run's sweeps.calibrate.RunSteps, the stand-in's Simulator,
    its layer (nf,) m mesh order, scan.json's dict)."""
    from planner.scanner import ScannerSpec
    from results.export import write_npy
    from results.scan_files import write_synth_dir
    from shotsim import Simulator
    from shotsim.calibrate import predict_layer
    from shotsim.model import SprayParams
    from sweeps import calibrate as cal

    rs = cal.run_steps(sim_dir)                                   # the executed log's steps
    true = SprayParams.of(**TRUE_PARAMS)
    sim_true = Simulator(rs.scene, cal.calibration_model(), params=true)
    h_true = predict_layer(sim_true, rs.steps, true)
    say(f"\nthe tunnel (a stand-in): the executed log deposited with "
        f"{', '.join(f'{k} {v:g}' for k, v in TRUE_PARAMS.items())} into {d['tunnel']}")
    os.makedirs(d["tunnel"])
    write_npy(os.path.join(d["tunnel"], "heightmap.npy"), h_true.astype(np.float32))
    shutil.copyfile(os.path.join(sim_dir, "mesh.ply"), os.path.join(d["tunnel"], "mesh.ply"))
    command("scan", "synth", "--layer", d["tunnel"], *(a for k, v in SCAN.items() for a in (f"--{k.replace('_', '-')}",
            f"{v:g}")), "--formats", "ply", "--out", d["scan"])
    scan, _, _ = write_synth_dir(d["scan"], rs.scene.vertices, rs.scene.faces, h_true, ScannerSpec(**SCAN),
                                 source={"mesh": os.path.join(d["tunnel"], "mesh.ply"), "layer": d["tunnel"]},
                                 formats=("ply",))
    say(f"scans    before {scan['scans']['before']['points']:,}, after {scan['scans']['after']['points']:,} points; "
        f"layer {scan['layer_volume_m3']:.3f} m³")
    return rs, sim_true, h_true, scan


def measure_step(d: dict, scan: dict, sim_dir: str, band: tuple, require: str, *, say, command) -> tuple:
    """Step 9: the layer of the scan pair on the run's mesh over the band (y lo, hi m) into d["measure"],
    judged by require. Returns (planner.measure.Measured, measure.json's dict)."""
    from planner.measure import MeasureSpec, measure_scans
    from results.measure_files import write_measure_dir
    from shotsim.goal import Goal
    from shotsim_cli.measure_cmd import _line as measure_lines

    t0 = time.perf_counter()
    mesh, before, after = os.path.join(sim_dir, "mesh.ply"), scan["files"]["before"]["ply"], scan["files"]["after"]["ply"]
    command("measure", "--before", before, "--after", after, "--mesh", mesh, f"--y-range={band[0]:.3f},{band[1]:.3f}",
            "--require", require, "--out", d["measure"])
    m = measure_scans(before, after, mesh=mesh, spec=MeasureSpec(), y_range=band)
    doc = write_measure_dir(d["measure"], m, goal=Goal.parse(require), measure_s=time.perf_counter() - t0, t0=t0)
    say("\n".join(measure_lines(doc)))
    return m, doc


def calibrate_and_touch_up(d: dict, sim_dir: str, rs, require: str, *, say, command,
                           collisions: bool = True) -> tuple:
    """Steps 10-11: the model fitted to d["measure"] from the executed run (into d["calibrate"]), the touch-up
    planned with it (into d["touchup"]; collisions: check its plan for collisions; where no collision-free plan
    is found, the one-line reason is kept as touchup.json-like doc's `plan_error` and the plan is made without
    the checks, which the summary says). Returns
    (sweeps.calibrate.Calibration, touchup.json's dict, planner.touchup.touchup's result)."""
    from shotsim.errors import InputError
    from shotsim.goal import Goal
    from shotsim.model_file import read_model_file
    from shotsim_cli.touchup_cmd import touchup_dir
    from sweeps.calibrate import calibrate_dir

    command("calibrate", "--measured", d["measure"], "--run", sim_dir, "--out", d["calibrate"],
            *(("--no-validate",) if FOLDS is None else ("--folds", FOLDS)))
    c = calibrate_dir(sim_dir, d["measure"], d["calibrate"], folds=FOLDS, steps=rs, say=say)
    fit = c.fit
    say("calibrated " + ", ".join(f"{k} {v:.4g}" + (f" ± {fit.se[k]:.2g}" if k in fit.se else " (held)")
                                  for k, v in fit.values.items()))
    model_json = os.path.join(d["calibrate"], "model.json")
    goal, plan_error = Goal.parse(require), None
    for check in ((True, False) if collisions else (False,)):
        command("touchup", "--measured", d["measure"], "--model", model_json, "--require", require, "--out",
                d["touchup"], *(() if check else ("--no-collisions",)))
        try:
            doc, tu, _ = touchup_dir(d["measure"], d["touchup"], goal, *read_model_file(model_json),
                                     flow_lps=FLOW_LPS, collisions=check, say=say)
            break
        except InputError as e:            # no collision-free plan of the passes: said, and planned without
            if not check:
                raise
            plan_error = str(e)
            say(f"touch-up plan with collision checks: {plan_error}; planned again without them")
            shutil.rmtree(d["touchup"], ignore_errors=True)
    doc["plan_error"] = plan_error
    k = doc["concrete"]
    say(f"touch-up {len(tu['passes'])} passes at {k['flow_lps']:.2f} L/s: {1000 * k['added_m3']:.1f} L pumped for "
        f"{1000 * k['missing_m3']:.1f} L missing; predicted after: {'passes' if tu['after']['passes'] else 'FAILS'} {goal.describe()}")
    return c, doc, tu


def both_passes(rs, sim_true, h_true, c, tu_dir: str, tu, measured_m, run_m: float) -> tuple:
    """The concrete ledger of both passes (the run; the touch-up's plan in tu_dir executed in virtual time) with
    the fitted model and on the stand-in, per metre of the run (run_m m), and the stand-in's layer after the
    executed touch-up and the measured one's with the fitted model, (nf,) m each (without a touch-up: the stand-in's
    and the measured layer)."""
    import json

    from results.executable import plan_steps
    from shotsim.calibrate import predict_layer

    sim_fit = c.sim.with_params(c.fit.params)
    ledger = {"pass 1, stand-in": ledger_record(sim_true, rs.steps, h_true, "pass 1 (the tunnel, stand-in)", run_m),
              "pass 1, calibrated": ledger_record(sim_fit, rs.steps, c.fitted_m, "pass 1 (fitted model)", run_m)}
    if not tu["passes"]:
        return ledger, h_true, np.nan_to_num(measured_m)
    with open(os.path.join(tu_dir, "plan.json"), encoding="utf-8") as fh:
        steps, _ = plan_steps(json.load(fh))
    h_fit = predict_layer(sim_fit, steps, c.fit.params, np.nan_to_num(measured_m))
    h_on_true = predict_layer(sim_true, steps, sim_true.params, h_true)
    ledger["touch-up, calibrated"] = ledger_record(sim_fit, steps, h_fit, "touch-up (fitted model)", run_m)
    ledger["touch-up, stand-in"] = ledger_record(sim_true, steps, h_on_true, "touch-up (the tunnel, stand-in)", run_m)
    return ledger, h_true + h_on_true, np.nan_to_num(measured_m) + h_fit


def loop(root: str, sim_dir: str, run: dict, width_m: float, planned_h, executed_h, *, say, command,
         require: str = SITE_REQUIRE, collisions: bool = True) -> dict:
    """Steps 7-11 on the demo's run. sim_dir: its `simulate --executed` directory; run:
    results.executable.run_geometry; width_m: a section's width; planned_h, executed_h: the planned and the
    executed run's layers (nf,) m mesh order (default model); require: the site's requirement (rules);
    collisions: check the touch-up's passes for collisions (touchup --no-collisions when False).
    Writes root/{tunnel (the stand-in's heightmap.npy and mesh.ply), scan, measure, calibrate, touchup} (a
    previous demo's replaced)."""
    from planner.compliance import judge_layer
    from shotsim.goal import Goal
    from shotsim.model import SprayParams
    from sweeps.calibrate import cell_errors

    d = {k: os.path.join(root, k) for k in ("tunnel", "scan", "measure", "calibrate", "touchup")}
    for v in d.values():
        shutil.rmtree(v, ignore_errors=True)
    band, run_m, times = judged_band(run, width_m), run["sections"] * run["increment_m"], {}
    t = time.monotonic()
    rs, sim_true, h_true, scan = tunnel_and_scan(d, sim_dir, say=say, command=command)
    times["tunnel_scan"], t = time.monotonic() - t, time.monotonic()
    m, meas_doc = measure_step(d, scan, sim_dir, band, require, say=say, command=command)
    times["measure"], t = time.monotonic() - t, time.monotonic()
    c, tu_doc, tu = calibrate_and_touch_up(d, sim_dir, rs, require, say=say, command=command, collisions=collisions)
    times["calibrate"], times["touchup"] = c.doc["calibrate_s"], time.monotonic() - t - c.doc["calibrate_s"]
    t = time.monotonic()
    measured, scene, goal, fit = m.layer.thickness_m, rs.scene, Goal.parse(require), c.fit
    ledger, h_after_true, h_after_fit = both_passes(rs, sim_true, h_true, c, d["touchup"], tu, measured, run_m)
    jl = lambda h: judge_layer(goal, np.asarray(h, np.float64), scene.vertices, scene.faces, scene.axis_xz, m.judged)
    per_m = lambda key: ((ledger.get(key) or {}).get("per_metre") or {}).get("concrete_m3_per_m") or 0.0
    first, both = per_m("pass 1, calibrated"), per_m("pass 1, calibrated") + per_m("touch-up, calibrated")
    tunnel_passes = jl(h_true)["passes"]
    stages = [
        stage("predicted: the plan (default model)", jl(planned_h), note="simulate --sections"),
        stage("predicted: the executed log (default model)", jl(executed_h), concrete_m3_per_m=first,
              note="simulate --executed"),
        stage("measured: the scans", jl(measured), concrete_m3_per_m=first,
              note=f"the stand-in tunnel itself: {'pass' if tunnel_passes else 'FAIL'}"),
        stage("calibrated prediction: the executed log (fitted model)", jl(c.fitted_m), concrete_m3_per_m=first,
              note=", ".join(f"{k} {v:.3g}" for k, v in fit.values.items() if k in fit.free)),
        stage("after touch-up: predicted (fitted model)", jl(tu["predicted_m"]), concrete_m3_per_m=both,
              note=f"{len(tu['passes'])} passes at {tu['flow_lps']:.2f} L/s, {1000 * tu['added_m3']:.1f} L pumped; "
                   "m³/m: both passes"),
        stage("after touch-up: the plan as executed (fitted model)", jl(h_after_fit), concrete_m3_per_m=both,
              note="the passes joined into a plan, executed in virtual time" + (
                  f" (planned WITHOUT collision checks: {tu_doc['plan_error']})" if tu_doc.get("plan_error") else "")),
        stage("after touch-up: the tunnel (stand-in)", jl(h_after_true), concrete_m3_per_m=both,
              note="the executed plan deposited on the stand-in"),
    ]
    err = lambda a, b: cell_errors(scene, np.nan_to_num(a), b, m.judged & np.isfinite(b))
    errors = {"measured_vs_tunnel": err(measured, h_true), "default_vs_measured": err(executed_h, measured),
              "calibrated_vs_measured": err(c.fitted_m, measured), "calibrated_vs_tunnel": err(c.fitted_m, h_true)}
    times["judge"] = time.monotonic() - t
    value = lambda p: {k: float(np.asarray(getattr(p, k))) for k in fit.values}
    return {"requirement": require, "stand_in": stand_in_text(), "true_params": TRUE_PARAMS,
            "judged_y_m": list(band), "stages": stages, "errors": errors, "ledger": ledger,
            "params": {"default": value(SprayParams.of()), "stand_in": value(sim_true.params), "fitted": fit.values,
                       "free": list(fit.free), "held": fit.held, "se": fit.se},
            "scan": {k: scan[k] for k in ("spec", "layer_volume_m3", "scans")},
            "measure": {k: meas_doc.get(k) for k in ("compliance", "registration", "layer")},
            "calibration": {k: c.doc.get(k) for k in ("fit", "in_sample", "validation", "calibrate_s")},
            "touchup": {k: tu_doc.get(k) for k in ("before", "after", "executed", "concrete", "passes", "robot", "plan",
                                                   "rounds", "plan_error", "target_cm")},
            "outputs": {k: {"dir": v, "files": sorted(os.listdir(v))} for k, v in d.items()},
            "wall_s": times}
