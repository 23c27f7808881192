"""`shotsim robot emulate`: a virtual robot controller (robot_link.emulator) for tests and dry runs.

It speaks the native protocol or Simple Message as server (default, like abb_driver on port 11000) or as
client (connecting to `shotsim send --role server`), executes with the robot's joint speed and acceleration
limits and writes the executed trajectory to --log (CSV: t_s, seq, j1..j6, tcp_*, axis_*, spray).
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
    e.add_argument("--fault-plan", metavar="SPEC", help="faults to inject, comma-separated: drop-after:N, "
                   "drop-every:N, delay-ack:MS, garbage-after:N")
    e.add_argument("--plan", metavar="PLAN_DIR", help="plan.json whose tool and section base poses place the TCP "
                   "in the world frame for the log (the controller's tool and work object); default: base frame, "
                   "flange")
    e.add_argument("--robot", default="irb6700", help="robot model for limits and kinematics (default: %(default)s)")
    e.add_argument("--time-scale", type=float, default=1.0, help="robot seconds per wall second; 0 = as fast as "
                   "possible (default: %(default)s)")
    e.add_argument("--capacity", type=int, default=64, help="points buffered ahead (default: %(default)s)")
    e.add_argument("--timeout", type=float, default=3600.0, help="stop after this many seconds (default: %(default)s)")


def run(args) -> int:
    from robot_link.emulator import Emulator
    from robot_link.faults import parse_fault_plan
    from robot_link.joint_plan import load_plan

    faults = parse_fault_plan(args.fault_plan)
    plan = load_plan(args.plan) if args.plan else None
    if args.time_scale < 0 or not math.isfinite(args.time_scale):
        raise ValueError(f"--time-scale must be >= 0, got {args.time_scale}")
    em = Emulator(protocol=args.protocol, role=args.role, host=args.host, port=args.port, robot=args.robot, plan=plan,
                  faults=faults, time_scale=args.time_scale or math.inf, capacity=args.capacity)
    where = f"listening on {args.host}:{em.port}" if args.role == "server" else f"connecting to {args.host}:{args.port}"
    print(f"emulate  {em.lim.name} ({args.protocol}), {where}", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    em.start()
    try:
        finished = em.wait(args.timeout)
    finally:
        em.stop()
        if args.log:
            rows = em.write_log(args.log)
            print(f"log      {args.log}: {rows} rows", file=sys.stderr)
    print(f"executed {len(em.ex.reached)} points in {em.ex.t:.2f} s robot time ({time.monotonic() - t0:.1f} s wall), "
          f"{em.sessions} connections, {em.faults.drops} injected drops, {em.refused} refused"
          + ("" if finished else ", timed out"))
    return 0 if finished else 1
