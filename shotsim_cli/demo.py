"""`make demo` (python -m shotsim_cli.demo): the whole job on the built-in default tunnel, one command, no input.

1. sweep    the report's Table 1 grid (straight-circles, 1000 sets) into a resumable Parquet dataset, with the
            lining of every set (the steady-state layer of a run of sections at its best increment)
2. choose   the best 5 sets by the lining under the report's constraints (mean 5 ± 0.5 cm, coverage ≥ 0.9),
            each planned and executed in virtual time through the emulator's motion model and deposited
            as executed; the one whose EXECUTED lining best meets the goal (results best --executable 5)
3. plan     a run of N sections of that set at its increment (at least 2.4 m of tunnel and a steady middle)
            as a reachable, collision-free joint path of the IRB 6700 on the tunnel mesh
4. execute  the robot emulator (a virtual controller) connects over loopback TCP; the plan is sent in
            acknowledged batches and executed with the robot's joint speed and acceleration limits and the
            plan's corner zones
5. predict  the planned run (simulate --sections) and the deposit re-simulated from the executed log
6. report   one self-contained HTML page: the sweep, the best sets, the pareto plot, the choice, the plan and
            the planned and executed lining side by side; runs/demo/summary.json holds the numbers

Every step goes through the same code as its `shotsim` subcommand (the flags are shown), so what the demo does
the CLI does. Outputs go to $SHOTSIM_RUNS/demo/ (default ./runs/demo/); a second run reuses the finished sweep
(the dataset is resumable) and redoes the rest. Same error contract as the CLI: one `shotsim: error:` line and
exit 2 on bad input.
"""
from __future__ import annotations

import argparse
import html
import json
import math
import os
import sys
import time

PRESET = "table1"
# SHOTSIM_DEMO_GRID=FILE.toml runs the demo on a smaller grid (a subset of Table 1, say) instead of the preset
GRID_ENV = "SHOTSIM_DEMO_GRID"
EMULATOR_TIMEOUT_S = 1800.0
EXECUTABLE = 5               # candidates planned and executed for the choice (results best --executable)
RUN_MIN_M = 2.4              # the executed run covers at least this much tunnel (N increments)


def runs_root() -> str:
    return os.environ.get("SHOTSIM_RUNS") or "runs"


def shotsim(*argv) -> None:
    """Run one `shotsim` subcommand in this process (parser and run() of the CLI); raise on a non-zero exit."""
    import importlib

    from shotsim_cli.main import COMMANDS, build_parser

    argv = [str(a) for a in argv]
    print(f"\n$ shotsim {' '.join(argv)}", flush=True)
    args = build_parser(argv).parse_args(argv)
    rc = int(importlib.import_module(f"shotsim_cli.{COMMANDS[args.command][0]}").run(args) or 0)
    if rc:
        raise RuntimeError(f"shotsim {argv[0]} exited {rc}")


def execute_on_emulator(plan_dir: str, log_path: str) -> dict:
    """Send plan_dir's plan to a robot emulator over loopback TCP and write the executed log.

    The PC side listens (as in the report) on an ephemeral port of 127.0.0.1; the emulator connects as the
    controller, runs the points as fast as the host allows (its log keeps the robot's time) and writes
    log_path (robot_link.emulator.LOG_COLUMNS). Returns a summary dict."""
    from robot_link.emulator import Emulator
    from robot_link.joint_plan import load_plan
    from robot_link.sender import Sender
    from shotsim_cli.send_cmd import LinkBar

    plan = load_plan(plan_dir)
    print(f"\n$ shotsim send {plan_dir} --role server --port 0  &  shotsim robot emulate --role client "
          f"--plan {plan_dir} --time-scale 0 --log {log_path}", flush=True)
    bar = LinkBar(argparse.Namespace(), plan.n)          # drawn on a terminal (shotsim_cli.output.bar)
    sender = Sender(plan, role="server", host="127.0.0.1", port=0, progress=bar)
    em = Emulator(role="client", host="127.0.0.1", port=sender.port, plan=plan, time_scale=math.inf)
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
    print(f"executed {out['executed']}/{out['points']} points in {out['robot_time_s']:.1f} s robot time "
          f"({out['wall_s']:.1f} s wall, {out['batches']} batches); log {log_path}: {rows} rows")
    return out


def _pre(text: str) -> str:
    return f"<pre>{html.escape(text)}</pre>"


def run_geometry(increment: float, width: float, y0: float) -> dict:
    """The demo's run of sections at the chosen increment: N sections covering at least RUN_MIN_M of tunnel
    (N increments) and enough for a steady middle period (every section whose layer reaches the middle
    window is in the run: N >= 2 ceil((W/2 + Δy/2) / Δy) + 1, docs/lining.md), centred on the chosen set's
    y0 (first section at y0 + (N - 1) Δy / 2). Returns {sections, increment_m, y0_first_m, centre_m}."""
    steady = 2 * math.ceil((0.5 * width + 0.5 * increment) / increment - 1e-9) + 1
    n = max(math.ceil(RUN_MIN_M / increment - 1e-9), steady, 2)
    return {"sections": int(n), "increment_m": float(increment), "y0_first_m": y0 + 0.5 * (n - 1) * increment,
            "centre_m": float(y0)}


def run_side(scene, h_mesh, run: dict, projection_time_s: float) -> dict:
    """planned / executed side of summary.json from a run's combined layer h (nf,) m mesh order:
    projection_time_s (spray time of the whole run), section (the "3/3" metrics of the run's layer as one
    section), lining (shotsim.lining.run_lining_metrics over the middle period, the window of one increment
    around the run's centre) with advance_m_per_min (N increments in the run's spray time)."""
    import numpy as np

    from shotsim.lining import run_lining_metrics
    from shotsim.metrics import section_metrics

    c = scene.face_centroids
    h = np.asarray(h_mesh, np.float32)
    sec = {k: float(v) for k, v in section_metrics(h, c[:, 1], c[:, 2], scene.ground_z).items()}
    lin = run_lining_metrics(h, c[:, 1], c[:, 2], scene.ground_z, run["increment_m"], centre_m=run["centre_m"])
    lining = {k: float(np.asarray(lin[k])) for k in ("mean_cm", "std_cm", "nstd", "max_cm", "coverage")}
    lining.update(increment_m=run["increment_m"],
                  advance_m_per_min=run["sections"] * run["increment_m"] / projection_time_s * 60.0)
    return {"projection_time_s": float(projection_time_s),
            "section": {k: sec[k] for k in ("mean_cm", "std_cm", "nstd", "max_cm", "coverage")}, "lining": lining}


def spray_time_s(log_path: str) -> float:
    """Seconds of an executed log with the spray on (robot time)."""
    import numpy as np

    from robot_link.emulator import read_log

    a = read_log(log_path)
    return float(np.sum(np.diff(a["t_s"])[a["spray"][:-1]]))


def _side_by_side(cells) -> str:
    return "<table><tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr></table>"


def extra_sections(plan_dir: str, sim_dir: str, summary: dict, best: dict) -> list:
    """(title, html) sections of the report: the executed-aware choice, the plan, and the run's planned and
    executed lining side by side (heightmaps and metrics)."""
    from results.report import img_tag

    with open(os.path.join(plan_dir, "report.txt"), encoding="utf-8") as f:
        plan_txt = f.read()
    ex = best.get("executable") or {}
    run, p, e = summary["run"], summary["planned"], summary["executed"]
    rows = [("spray time s", "projection_time_s", None, 1)] + \
        [(f"run (3/3) {k}", "section", k, 3) for k in ("mean_cm", "nstd", "coverage")] + \
        [(f"lining {k}", "lining", k, 3) for k in ("mean_cm", "nstd", "max_cm", "coverage", "advance_m_per_min")]
    val = lambda side, key, k: side[key] if k is None else side[key][k]
    cells = "".join(f"<tr><td>{html.escape(n)}</td><td>{_num(val(p, key, k), d)}</td><td>{_num(val(e, key, k), d)}</td></tr>"
                    for n, key, k, d in rows)
    table = f"<table><tr><th></th><th>planned</th><th>executed</th></tr>{cells}</table>"
    maps = _side_by_side([img_tag(os.path.join(sim_dir, "sections", "heightmap.png"), "planned run"),
                          img_tag(os.path.join(sim_dir, "executed", "heightmap.png"), "executed run")])
    choice = (f"<p>{html.escape(str(ex.get('candidates', '?')))} candidates planned and executed in virtual time "
              f"(<code>shotsim results best --executable {EXECUTABLE}</code>), ranked by {html.escape(ex.get('goal', ''))} "
              f"as executed; chosen {html.escape(str(best.get('run_id')))} at Δy {_num(run['increment_m'], 2)} m "
              f"(executed single section: lining mean {_num(ex.get('executed', {}).get('lining', {}).get('mean_cm'), 2)} "
              f"cm, nstd {_num(ex.get('executed', {}).get('lining', {}).get('nstd'), 3)}).</p>")
    head = (f"<p>{run['sections']} sections at Δy {_num(run['increment_m'], 2)} m, centred on y {_num(run['centre_m'], 2)} "
            "m; the lining is measured over the middle period (one increment around the centre). Planned: "
            "<code>simulate --sections</code>; executed: the plan sent over loopback TCP to the robot emulator "
            "(joint limits, corner zones, docs/protocol.md) and the deposit re-simulated from its log.</p>")
    return [
        ("Executed-aware choice", choice),
        ("Robot plan (IRB 6700 on the rail car)",
         img_tag(os.path.join(plan_dir, "path.png"), "planned path on the wall") + _pre(plan_txt)),
        ("The lining: planned and executed run side by side", head + table + maps),
    ]


def _num(v, prec):
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{prec}f}"


def _write_run_params(best_path: str, out_path: str, run: dict) -> None:
    """The chosen params file with y0 moved to the run's first section."""
    from results.export import write_json

    with open(best_path, encoding="utf-8") as f:
        doc = json.load(f)
    doc["params"] = dict(doc["params"], y0=run["y0_first_m"])
    write_json(out_path, doc)


def demo() -> int:
    from planner.scene_cache import load_scene_for
    from results.analysis import Goal
    from results.executable import BREAK_PENALTY
    from results.export import write_json
    from results.report import build_report

    root = os.path.join(runs_root(), "demo")
    sweep_dir = os.path.join(root, "sweep")
    best = os.path.join(root, "best.json")
    run_params = os.path.join(root, "run.json")
    plan_dir = os.path.join(root, "plan")
    sim_dir = os.path.join(root, "simulate")
    log_path = os.path.join(root, "executed.csv")
    report = os.path.join(root, "report.html")
    os.makedirs(root, exist_ok=True)
    t0 = time.monotonic()
    steps = {}

    def timed(name, fn, *a):
        t = time.monotonic()
        r = fn(*a)
        steps[name] = time.monotonic() - t
        return r

    grid = ("--grid", os.environ[GRID_ENV]) if os.environ.get(GRID_ENV) else ("--preset", PRESET)
    timed("sweep", shotsim, "sweep", "grid", *grid, "--out", sweep_dir)
    timed("best", shotsim, "results", "best", sweep_dir, "--executable", EXECUTABLE, "--out-params", best)
    with open(best, encoding="utf-8") as f:
        chosen = json.load(f)
    inc = float(chosen["executable"]["increment_m"])
    run = run_geometry(inc, float(chosen["section_width_m"]), float(chosen["params"]["y0"]))
    _write_run_params(best, run_params, run)
    n, dy = str(run["sections"]), f"{inc:g}"
    for d in (plan_dir, sim_dir):                  # plan and simulate refuse to overwrite a previous demo's output
        _clear(d)
    timed("plan", shotsim, "plan", "--params", run_params, "--sections", n, "--increment", dy,
          "--breaks", f"{BREAK_PENALTY:g}", "--out", plan_dir)
    ex = timed("execute", execute_on_emulator, plan_dir, log_path)
    timed("simulate", shotsim, "simulate", "--params", run_params, "--sections", n, "--increment", dy,
          "--executed", log_path, "--out", sim_dir)
    scene, _ = load_scene_for(None)
    summary = timed("summary", make_summary, scene, chosen, run, sim_dir, log_path)
    summary["emulator"] = ex
    write_json(os.path.join(root, "summary.json"), summary)
    print(f"\n$ shotsim results report {sweep_dir} --out {report}   (plus the choice, the plan and the executed run)")
    rep = timed("report", lambda: build_report(sweep_dir, report, Goal(),
                                               title="shotsim demo: default tunnel, Table 1 grid, lining by execution",
                                               extra_sections=extra_sections(plan_dir, sim_dir, summary, chosen)))
    p = chosen["params"]
    pl, exs = summary["planned"], summary["executed"]
    print("\n" + "=" * 78)
    print(f"chosen     {p['path']}, v {p['speed']:g} m/s, r {p['radius']:g} m, λ {p['frequency']:g}/m at Δy {inc:g} m "
          f"({chosen['executable']['goal']}, as executed)")
    print(f"run        {run['sections']} sections, {ex['executed']}/{ex['points']} points on the emulator in "
          f"{ex['robot_time_s']:.0f} s robot time")
    for name, side in (("planned", pl), ("executed", exs)):
        print(f"{name:<11}lining mean {side['lining']['mean_cm']:.2f} cm, nstd {side['lining']['nstd']:.3f}, "
              f"coverage {side['lining']['coverage']:.3f}; spray {side['projection_time_s']:.0f} s; run (3/3) mean "
              f"{side['section']['mean_cm']:.2f} cm, nstd {side['section']['nstd']:.3f}")
    print(f"difference executed - planned: lining mean {summary['difference']['lining_mean_rel']:+.1%}, "
          f"lining nstd {summary['difference']['lining_nstd']:+.3f}")
    print("timings    " + ", ".join(f"{k} {v:.1f} s" for k, v in steps.items())
          + f"; total {time.monotonic() - t0:.1f} s")
    print("outputs")
    for label, path in (("dataset", sweep_dir), ("chosen set", best), ("run params", run_params), ("plan", plan_dir),
                        ("executed log", log_path), ("simulation", sim_dir), ("summary", os.path.join(root, "summary.json")),
                        ("report", report)):
        print(f"  {label:<13}{path}")
    print(f"open {os.path.abspath(rep['path'])} in a browser")
    return 0


def make_summary(scene, chosen: dict, run: dict, sim_dir: str, log_path: str) -> dict:
    """summary.json: chosen (params + increment_m), run, planned and executed (run_side), difference."""
    import numpy as np

    with open(os.path.join(sim_dir, "metrics.json"), encoding="utf-8") as f:
        single = json.load(f)
    h_p = np.load(os.path.join(sim_dir, "sections", "heightmap.npy"))
    h_e = np.load(os.path.join(sim_dir, "executed", "heightmap.npy"))
    planned = run_side(scene, h_p, run, run["sections"] * float(single["projection_time_s"]))
    executed = run_side(scene, h_e, run, spray_time_s(log_path))
    diff = {"lining_mean_rel": executed["lining"]["mean_cm"] / planned["lining"]["mean_cm"] - 1.0,
            "lining_nstd": executed["lining"]["nstd"] - planned["lining"]["nstd"],
            "projection_time_rel": executed["projection_time_s"] / planned["projection_time_s"] - 1.0}
    return {"chosen": dict(chosen["params"], increment_m=run["increment_m"], run_id=chosen.get("run_id")),
            "run": run, "planned": planned, "executed": executed, "difference": diff,
            "executable": chosen.get("executable")}


def _clear(d: str) -> None:
    import shutil

    if os.path.isdir(d):
        shutil.rmtree(d)


def main(argv=None) -> int:
    from shotsim_cli.main import guarded, setup_logging, use_all_cores

    use_all_cores()
    setup_logging(0)
    return guarded(demo)


if __name__ == "__main__":
    sys.exit(main())
