"""`shotsim send PLAN_DIR`: send a plan's joint targets to the robot controller (robot_link.sender).

The PC is the server (the controller connects, as in the report) or the client; the plan is checked against
the robot's joint limits and the jump bound before anything is sent. Shows a progress bar on stderr (points
executed, acknowledged as its postfix; shotsim_cli.output.bar: on a terminal, or with --progress) and prints a
summary line (--json: one JSON object on stdout instead).
"""
from __future__ import annotations

import argparse
import math
import sys
import time

from shotsim_cli import output


def add_link_arguments(p, *, peer: str) -> None:
    """--protocol, --role, --host, --port: the connection flags both ends of the link share (peer: what the
    other end is called in the --role help)."""
    p.add_argument("--protocol", choices=("native", "simple-message"), default="native",
                   help="wire protocol (default: %(default)s; docs/protocol.md)")
    p.add_argument("--role", choices=("server", "client"), default="server",
                   help=f"server: wait for the {peer} to connect (default); client: connect to it")
    p.add_argument("--host", default="127.0.0.1", metavar="ADDR", help="address to listen on / connect to (default: %(default)s; "
                   "only loopback unless this says otherwise)")
    p.add_argument("--port", type=int, default=11000, metavar="PORT", help="TCP port (default: %(default)s)")


def add_arguments(p) -> None:
    p.add_argument("plan_dir", metavar="PLAN_DIR", help="directory with plan.json (or the plan.json file)")
    add_link_arguments(p, peer="controller")
    p.add_argument("--points-per-batch", dest="batch", type=int, default=10, metavar="N",
                   help="points per acknowledged batch, 1..50 (default: %(default)s)")
    p.add_argument("--batch", dest="batch", type=int, default=argparse.SUPPRESS, help=argparse.SUPPRESS)  # old name
    p.add_argument("--timeout", type=float, default=3600.0, metavar="S",
                   help="give up after this many seconds (default: %(default)s)")
    from robot_link.joint_plan import DEFAULT_MAX_JUMP_RAD

    p.add_argument("--max-jump-deg", type=float, default=round(math.degrees(DEFAULT_MAX_JUMP_RAD), 6), metavar="DEG",
                   help="largest joint change between consecutive points, deg (default: %(default)s)")
    p.add_argument("--no-wait", action="store_true", help="finish when all points are acknowledged, without "
                   "waiting for their execution")
    p.add_argument("--state-port", type=int, metavar="PORT", help="simple-message: the controller's state port "
                   "(JOINT_POSITION, ROBOT_STATUS topics; abb_driver: 11002) to follow execution on; with --role "
                   "server the port to listen on for it. Without it the send ends when END_TRAJECTORY is "
                   "acknowledged")
    output.add_output_arguments(p, what="the summary (plan_id, points, acked, executed, batches, reconnects, wall_s)")


class LinkBar:
    """The Sender's progress callback (acked, executed, n; -1 = none yet) as a bar of executed points with
    `acked A/N` as its postfix (shotsim_cli.output.bar: nothing drawn under -q / --json or off a terminal
    without --progress)."""

    def __init__(self, args, n: int, desc: str = "send"):
        self.bar = output.bar(args, n, desc, "pt")

    def __call__(self, acked: int, executed: int, n: int) -> None:
        output.set_bar(self.bar, executed + 1, n, postfix=f"acked {acked + 1}/{n}")

    def end(self) -> None:
        self.bar.close()


def run(args) -> int:
    from robot_link.joint_plan import load_plan
    from robot_link.sender import Sender

    if args.state_port is not None and args.protocol != "simple-message":
        raise ValueError("--state-port is for --protocol simple-message (the native link reports progress itself)")
    if args.state_port is not None and not 0 <= args.state_port <= 65535:
        raise ValueError(f"--state-port must be 0..65535, got {args.state_port}")
    plan = load_plan(args.plan_dir)
    bar = LinkBar(args, plan.n)
    sender = Sender(plan, protocol=args.protocol, role=args.role, host=args.host, port=args.port, batch=args.batch,
                    timeout_s=args.timeout, wait_executed=not args.no_wait, progress=bar,
                    max_jump_rad=math.radians(args.max_jump_deg), state_port=args.state_port)
    where = f"listening on {args.host}:{sender.port}" if args.role == "server" else f"connecting to {args.host}:{args.port}"
    if sender.state_port is not None:
        where += f", state port {sender.state_port}"
    if not args.quiet:
        print(f"send     {plan.n} points of plan {plan.plan_id} ({args.protocol}), {where}", file=sys.stderr)
    t0 = time.monotonic()
    try:
        s = sender.run()
    finally:
        bar.end()
    observed = args.protocol == "native" or sender.state_port is not None
    executed = f"{s.executed + 1} executed" if observed else "execution not followed (no --state-port)"
    wall = time.monotonic() - t0
    if args.json:
        output.emit_json({"plan_id": plan.plan_id, "protocol": args.protocol, "points": s.points,
                          "acked": s.acked + 1, "executed": s.executed + 1 if observed else None,
                          "batches": s.batches, "reconnects": s.reconnects, "wall_s": round(wall, 3)})
        return 0
    print(f"sent {s.acked + 1}/{s.points} points acknowledged, {executed}, {s.batches} batches, "
          f"{s.reconnects} reconnects, {wall:.1f} s")
    return 0
