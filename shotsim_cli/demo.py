"""`make demo` (python -m shotsim_cli.demo): the whole job on the built-in default tunnel, one command, no input.

1. sweep    the report's Table 1 grid (straight-circles, 1000 sets) into a resumable Parquet dataset
2. best     the set of least normalised std under the report's constraints (mean 5 ± 0.5 cm, coverage ≥ 0.9)
3. plan     that set as a reachable, collision-free joint path of the IRB 6700 on the tunnel mesh
4. execute  the robot emulator (a virtual controller) connects over loopback TCP; the plan is sent in
            acknowledged batches and executed with the robot's joint speed and acceleration limits
5. predict  the deposit re-simulated from the executed log, next to the planned one
6. report   one self-contained HTML page: the sweep, the best sets, plots, the plan and the executed result

Every step goes through the same code as its `shotsim` subcommand (the flags are shown), so what the demo does
the CLI does. Outputs go to $SHOTSIM_RUNS/demo/ (default ./runs/demo/); a second run reuses the finished sweep
(the dataset is resumable) and redoes the rest. Same error contract as the CLI: one `shotsim: error:` line and
exit 2 on bad input.
"""
from __future__ import annotations

import html
import json
import math
import os
import sys
import time

PRESET = "table1"
# SHOTSIM_DEMO_GRID=FILE.toml runs the demo on a smaller grid (a subset of Table 1, say) instead of the preset
GRID_ENV = "SHOTSIM_DEMO_GRID"
EMULATOR_TIMEOUT_S = 600.0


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
    from shotsim_cli.send_cmd import Bar

    plan = load_plan(plan_dir)
    print(f"\n$ shotsim send {plan_dir} --role server --port 0  &  shotsim robot emulate --role client "
          f"--plan {plan_dir} --time-scale 0 --log {log_path}", flush=True)
    bar = Bar(plan.n)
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


def extra_sections(plan_dir: str, sim_dir: str) -> list:
    """(title, html) sections of the report for the plan and the as-executed prediction."""
    from results.report import img_tag

    with open(os.path.join(plan_dir, "report.txt"), encoding="utf-8") as f:
        plan_txt = f.read()
    with open(os.path.join(sim_dir, "executed", "metrics.json"), encoding="utf-8") as f:
        ex = json.load(f)
    with open(os.path.join(sim_dir, "metrics.json"), encoding="utf-8") as f:
        planned = json.load(f)
    rows = [("planned", planned["sections"], planned["projection_time_s"]),
            ("replayed at constant speed", ex["replay_constant_speed"]["sections"],
             ex["replay_constant_speed"]["projection_time_s"]),
            ("as executed", ex["executed"]["sections"], ex["executed"]["projection_time_s"])]
    cells = "".join(f"<tr><td>{html.escape(n)}</td><td>{_num(s['3/3']['mean_cm'], 2)}</td>"
                    f"<td>{_num(s['3/3']['nstd'], 3)}</td><td>{_num(s['1/3']['nstd'], 3)}</td>"
                    f"<td>{_num(s['3/3']['coverage'], 3)}</td><td>{_num(t, 1)}</td></tr>" for n, s, t in rows)
    table = ("<table><tr><th>deposit</th><th>mean cm</th><th>nstd</th><th>nstd 1/3</th><th>coverage</th>"
             f"<th>spray time s</th></tr>{cells}</table>")
    return [
        ("Robot plan (IRB 6700 on the rail car)",
         img_tag(open(os.path.join(plan_dir, "path.png"), "rb").read(), "planned path on the wall") + _pre(plan_txt)),
        ("As executed on the robot emulator",
         "<p>The emulator slows the TCP at corners (joint speed and acceleration limits), so the layer it lays "
         "differs from the constant-speed plan.</p>" + table
         + img_tag(open(os.path.join(sim_dir, "executed", "heightmap.png"), "rb").read(), "executed heightmap")),
    ]


def _num(v, prec):
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{prec}f}"


def demo() -> int:
    from results.analysis import Goal
    from results.report import build_report

    root = os.path.join(runs_root(), "demo")
    sweep_dir = os.path.join(root, "sweep")
    best = os.path.join(root, "best.json")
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
    timed("best", shotsim, "results", "best", sweep_dir, "--out-params", best)
    for d in (plan_dir, sim_dir):                  # plan and simulate refuse to overwrite a previous demo's output
        _clear(d)
    timed("plan", shotsim, "plan", "--params", best, "--out", plan_dir)
    ex = timed("execute", execute_on_emulator, plan_dir, log_path)
    timed("simulate", shotsim, "simulate", "--params", best, "--executed", log_path, "--out", sim_dir)
    print(f"\n$ shotsim results report {sweep_dir} --out {report}   (plus the plan and the executed result)")
    rep = timed("report", lambda: build_report(sweep_dir, report, Goal(),
                                               title="shotsim demo: default tunnel, Table 1 grid",
                                               extra_sections=extra_sections(plan_dir, sim_dir)))
    with open(best, encoding="utf-8") as f:
        chosen = json.load(f)
    p, s = chosen["params"], chosen["sections"]["3/3"]
    print("\n" + "=" * 78)
    print(f"best set   {p['path']}, v {p['speed']:g} m/s, r {p['radius']:g} m, λ {p['frequency']:g}/m: mean "
          f"{s['mean_cm']:.2f} cm, nstd {s['nstd']:.3f}, coverage {s['coverage']:.3f} ({chosen.get('goal', '')})")
    print(f"executed   {ex['executed']}/{ex['points']} points on the emulator in {ex['robot_time_s']:.0f} s robot time")
    print("timings    " + ", ".join(f"{k} {v:.1f} s" for k, v in steps.items())
          + f"; total {time.monotonic() - t0:.1f} s")
    print("outputs")
    for label, path in (("dataset", sweep_dir), ("best set", best), ("plan", plan_dir), ("executed log", log_path),
                        ("simulation", sim_dir), ("report", report)):
        print(f"  {label:<13}{path}")
    print(f"open {os.path.abspath(rep['path'])} in a browser")
    return 0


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
