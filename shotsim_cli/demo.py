"""`make demo` (python -m shotsim_cli.demo): the whole job on the built-in default tunnel, one command, no input.

1. sweep    the report's Table 1 grid (straight-circles, 1000 sets) into a resumable Parquet dataset, with the
            lining of every set (the steady-state layer of a run of sections at its best increment)
2. choose   the best 5 sets by the lining under the report's goal (mean 5 ± 0.5 cm, coverage ≥ 0.9),
            each planned and executed in virtual time through the emulator's motion model and deposited
            as executed; the one whose EXECUTED lining best meets the goal (results.executable.choose)
3. schedule the speed schedule of that constant-speed choice: a schedule sweep from the sweep's best rows
            (--starts 1, 4 adam steps at lr 0.05, the knots inside the IRB 6700's speed and acceleration limits
            on the planned section, each knot capped by the median v_max over its support, no robustness
            study and no judging against the start, which the demo does itself as executed:
            sweeps.schedule.run_schedule), then the executed-aware choice of its best set. The
            scheduled set replaces the constant one when it meets the goal as executed AND its executed lining
            nstd is lower than the constant choice's (results.executable.schedule_choice, SCHEDULE_RULE;
            "planned" compares the datasets' lining instead); otherwise the constant set is kept and
            summary.json says why. --starts is the constant choice's rank among the sweep's rows (1 or 2).
4. plan     a run of N sections of the set at its increment (at least 2.4 m of tunnel and a steady middle,
            results.executable.run_geometry) as a reachable, collision-free joint path of the IRB 6700 on the
            tunnel mesh (plan.json carries the per-target scheduled speeds and the speed_schedule)
5. execute  the robot emulator (a virtual controller) connects over loopback TCP; the plan is sent in
            acknowledged batches and executed with the robot's joint speed and acceleration limits and the
            plan's corner zones (and the pump's stroke signal with pump sync)
6. predict  the planned run (simulate --sections) and the deposit re-simulated from the executed log
            (results.run_files.write_simulation)
7-11. loop  the site's loop on the run (shotsim_cli.demo_loop): the tunnel's layer from spray parameters that
            differ from the defaults (a stand-in for the sprayed tunnel), a synthetic before/after scan of it,
            measured and judged by the site's requirement, the model calibrated on it, the thin patches touched
            up and judged again; summary.json's `loop` holds every stage's numbers and both passes' ledger
12. report  one self-contained HTML page opening with what the robot runs (the final set after the schedule
            step, planned and executed side by side: results.run_report), then the sweep, the best sets, the pareto plot, the choice, the speed
            schedule (knots, factor, constant against scheduled lining), the plan and the planned and executed
            lining side by side (results.report); runs/demo/summary.json holds the numbers
            (results.executable.run_summary; its `schedule` block: the knots, the factor, constant against
            scheduled lining nstd/mean/advance, which set ran and why, and the run's planned against executed
            lining)

Every step calls the library functions its `shotsim` subcommand calls; the demo prints the equivalent command
line of each. Outputs go to $SHOTSIM_RUNS/demo/ (default ./runs/demo/); a second run reuses the finished sweep
and schedule (both datasets are resumable) and redoes the rest. Same error contract as the CLI: one
`shotsim: error:` line and exit 2 on bad input.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import sys
import time

PRESET = "table1"
EMULATOR_TIMEOUT_S = 1800.0
EXECUTABLE = 5               # candidates planned and executed for the choice (results best --executable)
SCHEDULE_STARTS = 1          # sweep schedule --starts: the best row of the sweep (the constant choice's rank 1)
SCHEDULE_STEPS = 4           # few adam iterations (the best iterate is kept; the added wall time stays ~1 min)
SCHEDULE_RULE = "executed"   # scheduled set when its executed lining nstd is lower ("planned": the dataset's)
SCHEDULE_LR = 0.05           # half the default learning rate (the default overshoots within 6 steps here)
SCHEDULE_LIMITS = "robot"    # knots inside the robot's speed and acceleration limits
SCHEDULE_QUANTILE = 0.5      # a knot's cap from the median v_max over its support (the strict cap, 0.21 m/s at
                             # the crown for dips of a fraction of each circle, holds the demo set's middle knots
                             # at k <= 0.41: the robot slows there anyway)


def say(line: str = "") -> None:
    print(line, flush=True)


def command(*argv) -> str:
    """The shotsim command line a step is equivalent to, printed before it runs."""
    text = "shotsim " + " ".join(str(a) for a in argv)
    say(f"\n$ {text}")
    return text


def sweep_step(sim, mesh_info: dict, sweep_dir: str, grid_file: str | None) -> None:
    """Step 1: the grid (PRESET, or grid_file) into sweep_dir, as `shotsim sweep grid`."""
    from sweeps.engine import run_grid
    from sweeps.grid import load
    from shotsim_cli.sweep_cmd import Progress

    src = ("--grid", grid_file) if grid_file else ("--preset", PRESET)
    command("sweep", "grid", *src, "--out", sweep_dir)
    record = {"mesh": mesh_info, "backend": "local",
              **({"grid_file": os.path.abspath(grid_file)} if grid_file else {"preset": PRESET})}
    progress = Progress(sweep_dir, argparse.Namespace(quiet=False, json=False, progress=False))
    try:
        s = run_grid(sim, load(None if grid_file else PRESET, grid_file), sweep_dir, sweep_record=record,
                     on_start=progress.on_start, on_batch=progress.on_batch)
    finally:
        progress.close()
    say(f"sweep done: {s.computed} computed, {s.skipped} skipped, {s.total} sets in {s.wall_s:.1f} s")


def best_step(sim, dataset_dir: str, k: int, params_path: str, goal) -> dict:
    """The executed-aware choice of the best k rows of dataset_dir (results best --executable K --out-params):
    the winner's params file, written to params_path and returned."""
    from results import analysis, executable

    command("results", "best", dataset_dir, "--executable", k, "--out-params", params_path)
    r = executable.choose(analysis.load(dataset_dir), goal, k, scene=sim.scene, say=say)
    say("\n".join(executable.table_lines(r)))
    return executable.write_winner(params_path, r, goal)


def schedule_rank(sweep_dir: str, run_id) -> int | None:
    """1-based rank of run_id among the rows of sweep_dir meeting the default goal (the order a schedule sweep
    takes its starts in: results.analysis.candidates), None when it is not among them."""
    from results import analysis

    ids = analysis.candidates(analysis.load(sweep_dir))["run_id"].to_pylist()
    return ids.index(run_id) + 1 if run_id in ids else None


def schedule_step(sim, mesh_info: dict, sweep_dir: str, out_dir: str, params_path: str, const: dict, goal) -> dict:
    """Step 3: a schedule sweep from the sweep's best rows (the constant choice among them: --starts its rank,
    at least SCHEDULE_STARTS, at most 2) into out_dir, then the executed-aware choice of its best set into
    params_path, and the decision (results.executable.schedule_choice, SCHEDULE_RULE). const: the constant
    choice's params file. A dataset of another schedule configuration in out_dir is replaced (the demo's own
    directory). Returns summary.json's `schedule` block before the run (its command, settings, decision)."""
    from results import executable
    from results.analysis import NoMatchError
    from sweeps.dataset import SweepDirError
    from sweeps.grad import GradError
    from sweeps.schedule import ScheduleOptions, run_schedule

    rank = schedule_rank(sweep_dir, const.get("run_id"))
    starts = min(max(SCHEDULE_STARTS, rank or 1), 2)
    options = ScheduleOptions(starts=starts, steps=SCHEDULE_STEPS, learning_rate=SCHEDULE_LR, limits=SCHEDULE_LIMITS,
                              limits_quantile=SCHEDULE_QUANTILE, robustness=False, against_start=False)
    text = command("sweep", "schedule", "--from", sweep_dir, "--starts", starts, "--steps", SCHEDULE_STEPS, "--lr",
                   f"{SCHEDULE_LR:g}", "--limits", SCHEDULE_LIMITS, "--limits-quantile", f"{SCHEDULE_QUANTILE:g}",
                   "--no-robustness", "--no-against-start", "--out", out_dir)
    block = {"command": text, "starts": starts, "steps": SCHEDULE_STEPS, "lr": SCHEDULE_LR, "limits": SCHEDULE_LIMITS,
             "limits_quantile": SCHEDULE_QUANTILE, "rule": SCHEDULE_RULE, "constant_rank": rank,
             "from_constant": rank is not None and rank <= starts, "constant": executable.set_record(const)}
    record = {"mesh": mesh_info, "from": sweep_dir, "limits": SCHEDULE_LIMITS, "limits_quantile": SCHEDULE_QUANTILE}
    try:
        try:
            run_schedule(sim, sweep_dir, out_dir, goal, options, sweep_record=record, say=say)
        except SweepDirError as e:                 # another configuration's schedule: this demo's dir, redo it
            say(f"schedule {e}: replaced")
            _clear(out_dir)
            run_schedule(sim, sweep_dir, out_dir, goal, options, sweep_record=record, say=say)
        _clear_file(params_path)
        scheduled = best_step(sim, out_dir, 1, params_path, goal)
    except (GradError, NoMatchError) as e:          # the limits leave no box / no end point meets the goal
        return executable.schedule_choice(block, None, SCHEDULE_RULE, why_none=str(e))
    return executable.schedule_choice(block, scheduled, SCHEDULE_RULE)


def execute_on_emulator(plan_dir: str, log_path: str) -> dict:
    """Send plan_dir's plan to a robot emulator over loopback TCP and write the executed log.

    The PC side listens (as in the report) on an ephemeral port of 127.0.0.1; the emulator connects as the
    controller, runs the points as fast as the host allows (its log keeps the robot's time) and writes
    log_path (robot_link.emulator.LOG_COLUMNS). Returns a summary dict."""
    from robot_link.emulator import Emulator
    from robot_link.joint_plan import load_plan
    from robot_link.options import EmulatorOptions, SenderOptions
    from robot_link.sender import Sender
    from shotsim_cli.send_cmd import LinkBar

    plan = load_plan(plan_dir)
    say(f"\n$ shotsim send {plan_dir} --role server --port 0  &  shotsim robot emulate --role client "
        f"--plan {plan_dir} --time-scale 0 --log {log_path}")
    bar = LinkBar(argparse.Namespace(), plan.n)          # drawn on a terminal (shotsim_cli.output.bar)
    sender = Sender(plan, SenderOptions(role="server", host="127.0.0.1", port=0), progress=bar)
    em = Emulator(EmulatorOptions(role="client", host="127.0.0.1", port=sender.port, time_scale=math.inf), plan=plan)
    t0 = time.monotonic()
    em.start()
    try:
        s = sender.run()
        finished = em.wait(EMULATOR_TIMEOUT_S)
    finally:
        bar.end()
        em.stop()
        sender.close()
        rows = em.write_log(log_path)
    if not finished:
        raise RuntimeError(f"the emulator did not finish the plan within {EMULATOR_TIMEOUT_S:.0f} s")
    out = {"points": plan.n, "acked": s.acked + 1, "executed": len(em.ex.reached), "batches": s.batches,
           "reconnects": s.reconnects, "robot_time_s": float(em.ex.t), "wall_s": time.monotonic() - t0,
           "log_rows": rows}
    say(f"executed {out['executed']}/{out['points']} points in {out['robot_time_s']:.1f} s robot time "
        f"({out['wall_s']:.1f} s wall, {out['batches']} batches); log {log_path}: {rows} rows")
    return out


def run_step(sim, mesh_info: dict, chosen: dict, root: str) -> tuple:
    """Steps 4-6 for the chosen params file: the run's geometry, its plan, the emulator and the planned and
    executed simulations. Returns (run geometry, emulator summary, results.run_files.SimulationFiles)."""
    from results import executable
    from results.export import write_json
    from results.run_files import write_simulation
    from results.runs import SimulateOptions
    from shotsim import Trajectory

    plan_dir, sim_dir, log_path = (os.path.join(root, n) for n in ("plan", "simulate", "executed.csv"))
    inc = float(chosen["executable"]["increment_m"])
    run = executable.run_geometry(inc, float(chosen["section_width_m"]), float(chosen["params"]["y0"]))
    traj = dataclasses.replace(Trajectory.from_dict(chosen["params"]), y0=run["y0_first_m"]).validate()
    write_json(os.path.join(root, "run.json"), dict(chosen, params=traj.to_dict()))   # the run's params file
    n, dy = run["sections"], f"{inc:g}"
    for d in (plan_dir, sim_dir):                  # plan and simulate refuse to overwrite a previous demo's output
        _clear(d)
    command("plan", "--params", os.path.join(root, "run.json"), "--sections", n, "--increment", dy,
            "--breaks", f"{executable.BREAK_PENALTY:g}", "--out", plan_dir)
    executable.plan_to_dir(sim.scene, traj, plan_dir, sections=n, increment=inc, mesh_info=mesh_info)
    ex = execute_on_emulator(plan_dir, log_path)
    command("simulate", "--params", os.path.join(root, "run.json"), "--sections", n, "--increment", dy,
            "--executed", log_path, "--out", sim_dir)
    files = write_simulation(sim, traj, sim_dir, mesh_info=mesh_info, say=say,
                             options=SimulateOptions(increment=inc, sections=n, executed_log=log_path))
    return run, ex, files


def demo() -> int:
    from planner.scene_cache import load_scene_for
    from results import executable
    from results.export import write_json
    from results.report import build_report, run_sections_html
    from results.run_report import answer_section
    from shotsim import Goal, Simulator
    from shotsim_cli.demo_loop import loop as site_loop
    from shotsim_cli.runtime import demo_grid, runs_root

    root = os.path.join(runs_root(), "demo")
    sweep_dir, sched_dir = os.path.join(root, "sweep"), os.path.join(root, "schedule")
    best_path, sched_path = os.path.join(root, "best.json"), os.path.join(root, "schedule.json")
    report = os.path.join(root, "report.html")
    os.makedirs(root, exist_ok=True)
    t0, steps, goal = time.monotonic(), {}, Goal.preset("report")

    def timed(name, fn, *a, **kw):
        t = time.monotonic()
        r = fn(*a, **kw)
        steps[name] = time.monotonic() - t
        return r

    scene, mesh_info = load_scene_for(None)
    sim = Simulator(scene)
    timed("sweep", sweep_step, sim, mesh_info, sweep_dir, demo_grid())
    const = timed("best", best_step, sim, sweep_dir, EXECUTABLE, best_path, goal)
    sched = timed("schedule", schedule_step, sim, mesh_info, sweep_dir, sched_dir, sched_path, const, goal)
    sched["wall_s"] = steps["schedule"]
    say(f"schedule   {sched['why']}")
    chosen = _read_json(sched_path) if sched["used"] else const
    run, ex, files = timed("run", run_step, sim, mesh_info, chosen, root)
    plan = _read_json(os.path.join(root, "plan", "plan.json"))
    summary = executable.run_summary(scene, chosen, run, files.sections_layer, files.executed_layer,
                                     planned_time_s=run["sections"] * float(files.metrics["projection_time_s"]),
                                     executed_time_s=executable.spray_time_s(os.path.join(root, "executed.csv")),
                                     plan=plan)
    summary["executable"] = const.get("executable")
    summary["schedule"] = executable.schedule_summary(sched, summary, plan)
    summary["emulator"] = ex
    summary["ledger"] = {"planned": files.metrics.get("ledger"), "executed": (files.executed or {}).get("ledger")}
    summary["loop"] = timed("loop", site_loop, root, os.path.join(root, "simulate"), run,
                            float(chosen["section_width_m"]), files.sections_layer, files.executed_layer,
                            say=say, command=command)
    write_json(os.path.join(root, "summary.json"), summary)
    command("results", "report", sweep_dir, "--out", report)
    say("   (plus the choice, the schedule, the plan and the executed run)")
    rep = timed("report", lambda: build_report(
        sweep_dir, report, goal, title="shotsim demo: default tunnel, Table 1 grid, lining by execution",
        lead=answer_section(summary),
        extra_sections=run_sections_html(os.path.join(root, "plan"), os.path.join(root, "simulate"), summary, const,
                                         executable_k=EXECUTABLE)))
    print_outcome(run, ex, summary)
    say("timings    " + ", ".join(f"{k} {v:.1f} s" for k, v in steps.items()) + f"; total {time.monotonic() - t0:.1f} s")
    say("outputs")
    for label, path in (("dataset", sweep_dir), ("chosen set", best_path), ("schedule", sched_dir),
                        ("scheduled set", sched_path), ("run params", os.path.join(root, "run.json")),
                        ("plan", os.path.join(root, "plan")), ("executed log", os.path.join(root, "executed.csv")),
                        ("simulation", os.path.join(root, "simulate")),
                        *((f"loop {k}", v["dir"]) for k, v in summary["loop"]["outputs"].items()),
                        ("summary", os.path.join(root, "summary.json")), ("report", report)):
        say(f"  {label:<14}{path}")
    say(f"open {os.path.abspath(rep['path'])} in a browser")
    return 0


def _read_json(path: str) -> dict:
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def _num(v, prec):
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{prec}f}"


def print_outcome(run: dict, ex: dict, summary: dict) -> None:
    """The demo's closing lines: the constant choice, the schedule, the run, planned and executed lining."""
    sc = summary["schedule"]
    say("\n" + "=" * 78)
    for label in ("constant", "scheduled"):
        rec = sc.get(label)
        if rec is None:
            continue
        p, lin, exl = rec["params"], rec["lining"] or {}, rec["executed_lining"] or {}
        knots = (" knots [" + ", ".join(f"{k:.3f}" for k in p.get("speed_knots") or ()) + f"], off factor "
                 f"{p.get('off_speed_factor', 1.0):.3f}") if label == "scheduled" else ""
        say(f"{label:<11}{p['path']}, v {p['speed']:.4g} m/s, r {p['radius']:.4g} m, λ {p['frequency']:.4g}/m at "
            f"Δy {_num(lin.get('increment_m'), 4)} m{knots}; lining nstd {_num(lin.get('nstd'), 4)} planned, "
            f"{_num(exl.get('nstd'), 4)} executed, mean {_num(lin.get('mean_cm'), 2)} cm, advance "
            f"{_num(lin.get('advance_m_per_min'), 3)} m/min")
    say(f"schedule   {sc['why']} ({sc['wall_s']:.0f} s)")
    say(f"run        {sc['set']} set, {run['sections']} sections, {ex['executed']}/{ex['points']} points on the "
        f"emulator in {ex['robot_time_s']:.0f} s robot time" + (", pump sync" if sc["used"] and sc["pump_sync"] else ""))
    for name in ("planned", "executed"):
        side = summary[name]
        lm = side["lumps"]
        say(f"{name:<11}lining mean {side['lining']['mean_cm']:.2f} cm, nstd {side['lining']['nstd']:.3f}, "
            f"coverage {side['lining']['coverage']:.3f}; spray {side['projection_time_s']:.0f} s; run (3/3) mean "
            f"{side['section']['mean_cm']:.2f} cm, nstd {side['section']['nstd']:.3f}; max {lm['max_cm']:.1f} cm = "
            f"{lm['max_ratio']:.2f} x the lining mean, {lm['spots']} spot(s) above {lm['k']:g} x")
    fl, sd = summary.get("flow") or {}, summary.get("slowdowns") or {}
    say(f"robot      slowed below the planned speed on {100 * sd.get('share', 0.0):.1f} % of the path "
        f"(+{sd.get('extra_s', 0.0):.0f} s); the pump's flow "
        + ("follows the TCP speed (TriggSpeed)" if fl.get("follows_speed") else "does not follow the TCP speed"))
    say(f"difference executed - planned: lining mean {summary['difference']['lining_mean_rel']:+.1%}, "
        f"lining nstd {summary['difference']['lining_nstd']:+.3f}")
    lp = summary["loop"]
    say(f"site loop  {lp['requirement']} over y {lp['judged_y_m'][0]:.2f}..{lp['judged_y_m'][1]:.2f} m "
        f"(the tunnel: a stand-in, {', '.join(f'{k} {v:g}' for k, v in lp['true_params'].items())})")
    for st in lp["stages"]:
        verdict = "pass" if st["passes"] else "FAIL"
        say(f"  {st['stage']:<56} mean {_num(st['mean_cm'], 2)} cm, per-m² min {_num(st['min_cm'], 2)} cm: {verdict}")


def _clear(d: str) -> None:
    if os.path.isdir(d):
        shutil.rmtree(d)


def _clear_file(path: str) -> None:
    if os.path.exists(path):
        os.remove(path)


def main(argv=None) -> int:
    from shotsim_cli.main import guarded, setup_logging
    from shotsim_cli.runtime import apply as apply_runtime

    apply_runtime()
    setup_logging(0)
    return guarded(demo)


if __name__ == "__main__":
    sys.exit(main())
