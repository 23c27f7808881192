"""`shotsim robot emulate`: a virtual robot controller (robot_link.emulator) for tests and dry runs.

It speaks the native protocol or Simple Message as server (default, like abb_driver on port 11000, with its
state port, default port + 2) or as client (connecting to `shotsim send --role server`), executes with the
robot's joint speed and acceleration limits and writes each executed job to --log (CSV: t_s, seq, j1..j6,
tcp_*, axis_*, spray). `--serve N|forever` serves successive jobs (default 1); then each job has its own CSV,
FILE-job1.csv, FILE-job2.csv, ...
"""
from __future__ import annotations

import math
import sys
import time


def add_arguments(p) -> None:
    from shotsim_cli.send_cmd import add_link_arguments

    sub = p.add_subparsers(dest="robot_command", metavar="SUBCOMMAND", required=True)
    e = sub.add_parser("emulate", help="run a virtual controller", description=__doc__.splitlines()[0])
    add_link_arguments(e, peer="PC (shotsim send --role client)")
    e.add_argument("--log", metavar="FILE.csv", help="write the executed trajectory here")
    e.add_argument("--fault-plan", metavar="FAULTS", help="faults to inject, comma-separated: drop-after:N, "
                   "drop-every:N, delay-ack:MS, garbage-after:N")
    e.add_argument("--plan", metavar="PLAN_DIR", help="plan.json whose tool and section base poses place the TCP "
                   "in the world frame for the log (the controller's tool and work object); default: base frame, "
                   "flange")
    e.add_argument("--robot", default="irb6700", metavar="NAME", help="robot model for limits and kinematics (default: %(default)s)")
    e.add_argument("--time-scale", type=float, default=1.0, metavar="X", help="robot seconds per wall second; 0 = as fast as "
                   "possible (default: %(default)s)")
    e.add_argument("--capacity", type=int, default=64, metavar="N", help="points buffered ahead (default: %(default)s)")
    e.add_argument("--timeout", type=float, default=3600.0, metavar="S", help="stop after this many seconds (default: %(default)s)")
    e.add_argument("--serve", default="1", metavar="N|forever", help="jobs to serve before exiting: a count or "
                   "'forever'; a job ends with END_TRAJECTORY / STOP (native: BYE / STOP), not with a disconnect "
                   "(default: %(default)s)")
    e.add_argument("--state-port", type=int, metavar="PORT", help="simple-message: the state port publishing "
                   "JOINT_POSITION and ROBOT_STATUS (server: --port + 2 unless given, any free port with --port 0; "
                   "client: connect to it only when given; -1: none)")
    e.add_argument("--state-period", type=float, default=0.1, metavar="S", help="seconds between two state "
                   "publications (default: %(default)s)")


def parse_serve(text: str) -> int | None:
    """--serve: a positive count, or None for 'forever'."""
    if str(text).strip().lower() == "forever":
        return None
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"--serve must be a positive number of jobs or 'forever', got {text!r}")
    return n


def run(args) -> int:
    from robot_link.emulator import Emulator
    from robot_link.faults import parse_fault_plan
    from robot_link.joint_plan import load_plan

    faults = parse_fault_plan(args.fault_plan)
    serve = parse_serve(args.serve)
    plan = load_plan(args.plan) if args.plan else None
    if args.time_scale < 0 or not math.isfinite(args.time_scale):
        raise ValueError(f"--time-scale must be >= 0, got {args.time_scale}")
    if args.state_port is not None and args.protocol != "simple-message":
        raise ValueError("--state-port is for --protocol simple-message (the native link reports progress itself)")
    if args.state_port is not None and not -1 <= args.state_port <= 65535:
        raise ValueError(f"--state-port must be -1 (none) or 0..65535, got {args.state_port}")
    if not args.state_period > 0 or not math.isfinite(args.state_period):
        raise ValueError(f"--state-period must be > 0, got {args.state_period}")
    em = Emulator(protocol=args.protocol, role=args.role, host=args.host, port=args.port, robot=args.robot, plan=plan,
                  faults=faults, time_scale=args.time_scale or math.inf, capacity=args.capacity, serve=serve,
                  state_port=args.state_port, state_period_s=args.state_period,
                  on_job=(lambda job: _write_job(em, job, args.log, serve)) if args.log else None)
    where = f"listening on {args.host}:{em.port}" if args.role == "server" else f"connecting to {args.host}:{args.port}"
    print(f"emulate  {em.lim.name} ({args.protocol}), {where}", file=sys.stderr, flush=True)
    if em.state_port is not None:
        print(f"state    JOINT_POSITION + ROBOT_STATUS every {args.state_period:g} s, "
              f"{'on' if args.role == 'server' else 'to'} {args.host}:{em.state_port}", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    em.start()
    try:
        finished = em.wait(args.timeout)
    finally:
        em.stop()
        if args.log and em.ex.rows and (not em.jobs or em.jobs[-1].number != em.job):
            _write_job(em, None, args.log, serve)                 # the unfinished job, as far as it went
    points = sum(j.points for j in em.jobs)
    print(f"executed {points} points in {len(em.jobs)} job(s), {sum(j.rows[-1][0] for j in em.jobs if j.rows):.2f} s "
          f"robot time ({time.monotonic() - t0:.1f} s wall), {em.sessions} connections, {em.faults.drops} injected "
          f"drops, {em.refused} refused" + ("" if finished else ", timed out"))
    return 0 if finished else 1


def _write_job(em, job, path: str, serve) -> None:
    """Log one job (None: the current, unfinished one) to its CSV (robot_link.emulator.job_log_path)."""
    from robot_link.emulator import job_log_path

    out = job_log_path(path, job.number if job is not None else em.job, serve)
    rows = em.write_log(out, job)
    print(f"log      {out}: {rows} rows" + ("" if job is not None else " (job not finished)"), file=sys.stderr,
          flush=True)
