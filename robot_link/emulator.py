"""A virtual robot controller speaking the native protocol or Simple Message, as server or client.

It buffers points (at most `capacity` not yet executed), acknowledges them, executes them in time with the
robot's joint speed and acceleration limits (robot_link.motion; linear moves follow the straight TCP line
through robot_link.cartesian, joint moves interpolate joints), reports progress and logs the executed
trajectory. A batch is committed only when complete and within limits, so after a dropped connection the
sender resumes from the last acknowledged point and no point is skipped or repeated.

Threads: one for the connection(s), one for the motion; the shared state is guarded by `self.cond`.
time_scale: robot seconds per wall second (inf: as fast as the CPU goes, and then the robot also waits for
a full look-ahead instead of braking when the buffer runs low, so the log does not depend on link timing).
The logged t_s is always robot time.
"""
from __future__ import annotations

import csv
import logging
import math
import threading
import time

import numpy as np

from robot_link import protocol as P
from robot_link import simple_message as SM
from robot_link.cartesian import linear_vias
from robot_link.faults import GARBAGE, FaultPlan
from robot_link.link import DEFAULT_HOST, DEFAULT_PORT, Endpoint, LinkClosed, LinkTimeout
from robot_link.motion import CORNER_S, LOOKAHEAD, TICK_S, Executor
from robot_link.joint_plan import DEFAULT_MAX_JUMP_RAD, limit_violation, robot_limits

log = logging.getLogger(__name__)
LOG_COLUMNS = ("t_s", "seq", "j1", "j2", "j3", "j4", "j5", "j6", "tcp_x", "tcp_y", "tcp_z", "axis_x", "axis_y",
               "axis_z", "spray")
DEFAULT_CAPACITY = 64


class _Drop(Exception):
    """Fault injection: drop the connection now."""


def _refuse_native(sock):
    sock.sendall(P.encode(P.Msg("ERR", (409, "busy: another controller link is active"))))


class Emulator:
    def __init__(self, *, protocol: str = "native", role: str = "server", host: str = DEFAULT_HOST,
                 port: int = DEFAULT_PORT, robot: str = "irb6700", plan=None, faults: FaultPlan | None = None,
                 time_scale: float = 1.0, capacity: int = DEFAULT_CAPACITY, max_jump_rad: float = DEFAULT_MAX_JUMP_RAD,
                 tick_s: float = TICK_S, lookahead: int = LOOKAHEAD, corner_s: float = CORNER_S,
                 retry_s: float = 0.05, idle_timeout_s: float = P.IDLE_TIMEOUT_S, exit_when_done: bool = True,
                 cartesian: bool = True):
        if protocol not in ("native", "simple-message"):
            raise ValueError(f"protocol must be native or simple-message, got {protocol!r}")
        self.protocol, self.role = protocol, role
        self.lim = robot_limits(plan.robot if plan is not None else robot)
        self.plan = plan              # robot_link.joint_plan.Plan: its tool and section bases place the log
        self.tool = plan.tool if plan is not None else np.eye(4)
        fk = lambda q: (self.lim.fk(q) @ self.tool)[..., :3, 3]
        self.ex = Executor(self.lim.v_max, self.lim.a_max, fk_tcp=fk, tick_s=tick_s, lookahead=lookahead,
                           corner_s=corner_s)
        self.faults = faults or FaultPlan()
        self.time_scale = float(time_scale)
        self.capacity, self.max_jump_rad = int(capacity), float(max_jump_rad)
        self.cartesian, self.joint_fallbacks = cartesian, 0
        self.idle_timeout_s, self.exit_when_done = float(idle_timeout_s), exit_when_done
        self.cond = threading.Condition()
        self.plan_id = None
        self.n_total = None           # known end (HELLO n_points, or Simple Message END_TRAJECTORY)
        self.acked = -1               # last committed seq
        self.stopped = False
        self.errors = []              # (code, text) sent to the peer
        self.sessions = 0
        self.refused = 0
        self._stop = threading.Event()
        self.finished = threading.Event()
        refuse = self._refuse if protocol == "native" else self._refuse_silent
        self.endpoint = Endpoint(role, host, port, retry_s=retry_s, refuse=refuse)
        self.port = self.endpoint.port
        self._threads = []

    # ------------------------------------------------------------------------------------- lifecycle
    def start(self) -> "Emulator":
        for fn in (self._io_loop, self._motion_loop):
            t = threading.Thread(target=fn, daemon=True, name=f"emulator-{fn.__name__}")
            t.start()
            self._threads.append(t)
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5.0)
        self.endpoint.close()

    def wait(self, timeout: float) -> bool:
        return self.finished.wait(timeout)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _refuse(self, sock):
        self.refused += 1
        _refuse_native(sock)

    def _refuse_silent(self, sock):
        self.refused += 1

    @property
    def done(self) -> bool:
        return self.n_total is not None and self.ex.n_targets == self.n_total and self.ex.done

    @property
    def last_executed(self) -> int:
        return self.ex.reached[-1] if self.ex.reached else -1

    # ------------------------------------------------------------------------------------- motion
    def _motion_loop(self):
        fast = math.isinf(self.time_scale)
        wall0, t_robot0 = time.monotonic(), 0.0
        while not self._stop.is_set():
            with self.cond:
                end_known = self.n_total is not None and self.ex.n_targets == self.n_total
                moving = self.ex.n > 0 and not self.ex.done
                if self.ex.ready(end_known) or (moving and not fast):
                    self.ex.tick()
                    t_robot = self.ex.t
                    self.cond.notify_all()
                elif not fast and self.ex.n > 0:
                    self.ex.t += self.ex.dt              # standing still: robot time passes
                    t_robot = self.ex.t
                else:
                    self.cond.wait(0.01)
                    wall0, t_robot0 = time.monotonic(), self.ex.t
                    continue
            if not fast:
                lag = wall0 + (t_robot - t_robot0) / self.time_scale - time.monotonic()
                if lag > 0:
                    time.sleep(lag)

    # ------------------------------------------------------------------------------------- commit
    def _commit(self, points) -> tuple:
        """points: list of (seq, joints (6,), linear, speed m/s or None, zone m, spray, section, duration s or
        None). Returns (ok, code, text). Refuses the whole run on a limit violation or a full buffer."""
        q = np.array([p[1] for p in points], dtype=np.float64)
        with self.cond:
            prev = self.ex.q[-1] if self.ex.n else None
            v = limit_violation(q, self.lim, previous=prev, max_jump_rad=self.max_jump_rad, first_index=points[0][0])
            if v is not None:
                return False, 422, v[1]
            if self.ex.n_targets - len(self.ex.reached) + len(points) > self.capacity:
                return False, 429, f"buffer full ({self.capacity} points)"
            for seq, qq, linear, speed, zone, spray, section, duration in points:
                if linear and self.cartesian and self.ex.n and self.ex.section[-1] == section:
                    vias = linear_vias(self.lim.name, self.tool, self.ex.q[-1], qq)
                    if vias is None:
                        self.joint_fallbacks += 1
                    for v in () if vias is None else vias:
                        self.ex.add(v, speed=speed, zone=max(zone, 1e-3), spray=spray, section=section, seq=-1)
                self.ex.add(qq, speed=speed, zone=zone, spray=spray, section=section, duration=duration, seq=seq)
            self.acked = points[-1][0]
            self.cond.notify_all()
        return True, 0, ""

    def _new_plan(self, plan_id, n_total):
        self.ex.reset()
        self.plan_id, self.n_total, self.acked, self.stopped = plan_id, n_total, -1, False

    def _stop_motion(self):
        """STOP: forget the vertices after the segment being executed; the robot brakes and halts at its
        end (the end of the look-ahead window is always a stop)."""
        with self.cond:
            k = min(self.ex.k + 1, self.ex.n)
            for name in ("q", "spray", "speed", "zone", "section", "tcp", "length", "cap", "u", "seq"):
                del getattr(self.ex, name)[k:]
            self.ex.target_vertex = [v for v in self.ex.target_vertex if v < k]
            if self.ex.n and self.ex.seq[-1] < 0:        # the segment ends at a via point: it is where we halt
                self.ex.seq[-1] = self.ex.n_targets
                self.ex.target_vertex.append(self.ex.n - 1)
            self.acked = self.ex.n_targets - 1
            self.stopped = True
            self.n_total = self.ex.n_targets

    # ------------------------------------------------------------------------------------- connections
    def _io_loop(self):
        try:
            while not self._stop.is_set():
                try:
                    conn = self.endpoint.open(time.monotonic() + 1.0, self._stop.is_set)
                except LinkTimeout:
                    continue
                except LinkClosed:
                    break
                self.sessions += 1
                try:
                    finished = (self._native if self.protocol == "native" else self._simple)(conn)
                except _Drop:
                    finished = False
                    log.info("fault: dropping the connection after %d points", self.faults.received)
                except (LinkClosed, LinkTimeout, P.ProtocolError) as e:
                    finished = False
                    log.info("connection ended: %s", e)
                finally:
                    conn.close()
                if self.protocol == "simple-message":       # no BYE: done once executed and the peer left
                    finished = self.done
                if finished and self.exit_when_done:
                    break
                if self.role == "client":
                    time.sleep(self.endpoint.retry_s)
        finally:
            self.finished.set()

    def _send_reply(self, conn, data: bytes):
        if self.faults.delay_ack_s:
            time.sleep(self.faults.delay_ack_s)
        conn.send(GARBAGE if self.faults.garbage_now() else data)

    def _error(self, conn, code: int, text: str):
        self.errors.append((code, text))
        try:
            conn.send(P.encode(P.Msg("ERR", (code, text))))
        except LinkClosed:
            pass

    def _native(self, conn) -> bool:
        reader = P.LineReader()
        hello = None
        deadline = time.monotonic() + self.idle_timeout_s
        try:
            while hello is None:
                if time.monotonic() > deadline:
                    raise LinkTimeout("no HELLO")
                for line in conn.poll(reader, 0.05):
                    hello = P.decode(line)
                    break
            if hello.kind != "HELLO":
                raise P.ProtocolError("expected HELLO first")
            if hello.fields[1] != P.VERSION:
                raise P.ProtocolError(f"protocol version {hello.fields[1]} not supported (this is {P.VERSION})", 426)
            plan_id, n = hello.fields[2], hello.fields[3]
            with self.cond:
                if plan_id != self.plan_id:
                    if self.ex.n and not self.done and not self.stopped:
                        raise P.ProtocolError(f"busy with plan {self.plan_id}", 409)
                    self._new_plan(plan_id, n)
                state = (self.acked, self.last_executed)
            conn.send(P.encode(P.Msg("HELLO_R", (P.MAGIC, P.VERSION, plan_id, self.capacity) + state)))
            pending, sent_prog = None, None
            while not self._stop.is_set():
                ex = self.last_executed
                if ex != sent_prog:
                    conn.send(P.encode(P.Msg("PROG", (ex,))))
                    sent_prog = ex
                now = time.monotonic()
                if now - conn.last_tx > P.HEARTBEAT_S:
                    conn.send(P.encode(P.Msg("HB", ())))
                if now - conn.last_rx > self.idle_timeout_s:
                    raise LinkTimeout("peer silent")
                for line in conn.poll(reader, 0.02):
                    m = P.decode(line)
                    if m.kind == "BATCH":
                        if pending is not None:
                            raise P.ProtocolError("BATCH inside a batch")
                        first, count = m.fields
                        if first != self.acked + 1:
                            raise P.ProtocolError(f"batch starts at {first}, expected {self.acked + 1}", 412)
                        pending = (first, count, [])
                    elif m.kind == "P":
                        if self.faults.on_point():
                            raise _Drop()
                        f = m.fields
                        if pending is None or f[0] != pending[0] + len(pending[2]):
                            raise P.ProtocolError(f"point {f[0]} out of sequence", 412)
                        pending[2].append((f[0], np.array(f[2:8]), f[1] == "linear", f[8] / 1000.0, f[9] / 1000.0,
                                           bool(f[10]), f[11], None))
                        if len(pending[2]) == pending[1]:
                            ok, code, text = self._commit(pending[2])
                            pending = None
                            if not ok:
                                raise P.ProtocolError(text, code)
                            self._send_reply(conn, P.encode(P.Msg("ACK", (self.acked,))))
                    elif m.kind == "STAT?":
                        conn.send(P.encode(P.Msg("STAT", (self._state(), self.acked, self.last_executed,
                                                          self.ex.n_targets - len(self.ex.reached)))))
                    elif m.kind == "STOP":
                        self._stop_motion()
                        conn.send(P.encode(P.Msg("STAT", ("STOP", self.acked, self.last_executed, 0))))
                    elif m.kind == "BYE":
                        conn.send(P.encode(P.Msg("BYE", ())))
                        return self.done or self.stopped
                    elif m.kind != "HB":
                        raise P.ProtocolError(f"unexpected {m.kind} from the sender")
        except P.ProtocolError as e:
            self._error(conn, e.code, str(e))
            raise
        return False

    def _state(self) -> str:
        if self.stopped:
            return "STOP"
        if self.done:
            return "DONE"
        return "RUN" if self.ex.n and not self.ex.done else "IDLE"

    def _simple(self, conn) -> bool:
        reader = SM.FrameReader()
        sent_prog = None
        while not self._stop.is_set():
            ex = self.last_executed
            if ex != sent_prog and ex >= 0:
                conn.send(SM.joint_position(ex, self.ex.q[self.ex.target_vertex[ex]]))
                sent_prog = ex
            if time.monotonic() - conn.last_rx > self.idle_timeout_s:
                raise LinkTimeout("peer silent")
            for m in conn.poll(reader, 0.02):
                if m.comm_type != SM.SERVICE_REQUEST:
                    continue                                   # topics and stray replies are ignored
                if m.msg_type == SM.PING:
                    self._send_reply(conn, SM.frame(SM.PING, SM.SERVICE_REPLY, SM.SUCCESS, m.body))
                    continue
                if m.msg_type != SM.JOINT_TRAJ_PT:
                    conn.send(SM.reply(m.msg_type, SM.FAILURE))
                    continue
                try:
                    pt = SM.parse_traj_pt(m)
                except P.ProtocolError as e:
                    self.errors.append((400, str(e)))
                    conn.send(SM.reply(SM.JOINT_TRAJ_PT, SM.FAILURE))
                    continue
                if pt.sequence >= 0 and self.faults.on_point():
                    raise _Drop()
                code = self._simple_point(pt, conn)
                self._send_reply(conn, SM.reply(SM.JOINT_TRAJ_PT, code))
        return False

    def _simple_point(self, pt, conn) -> int:
        s = pt.sequence
        if s == SM.STOP_TRAJECTORY:
            self._stop_motion()
            return SM.SUCCESS
        if s == SM.END_TRAJECTORY:
            with self.cond:
                self.n_total = self.acked + 1
                self.cond.notify_all()
            return SM.SUCCESS
        if s in (SM.START_TRAJECTORY_DOWNLOAD, SM.START_TRAJECTORY_STREAMING):
            with self.cond:
                if self.done or self.stopped or self.ex.n == 0:
                    self._new_plan("00000000", None)
            return SM.SUCCESS
        if s < 0 or not all(math.isfinite(v) for v in pt.joints + (pt.velocity, pt.duration)):
            self.errors.append((400, f"bad sequence {s} or non-finite value"))
            return SM.FAILURE
        with self.cond:
            if s == 0 and (self.done or self.stopped):
                self._new_plan("00000000", None)
            if s <= self.acked:
                return SM.SUCCESS                            # a resent point: already queued once
            if s != self.acked + 1:
                self.errors.append((412, f"point {s} out of sequence (expected {self.acked + 1})"))
                return SM.FAILURE
        while True:                                          # back-pressure: wait for room in the buffer
            with self.cond:
                if self.ex.n_targets - len(self.ex.reached) < self.capacity or self._stop.is_set():
                    break
                self.cond.wait(0.02)
        section = int(pt.joints[SM.SECTION_SLOT]) if 0 <= pt.joints[SM.SECTION_SLOT] < 100 else 0
        ok, code, text = self._commit([(s, np.array(pt.joints[:6], dtype=np.float64), False, None, 0.01,
                                        pt.joints[SM.SPRAY_SLOT] >= 0.5, section, max(pt.duration, 0.0))])
        if not ok:
            self.errors.append((code, text))
            return SM.FAILURE
        return SM.SUCCESS

    # ------------------------------------------------------------------------------------- log
    def log_arrays(self) -> dict:
        """The executed trajectory: t_s (n,), seq (n,) last reached target, q (n, 6) rad, tcp (n, 3) m and
        axis (n, 3) unit in the world frame (W_T_base of the row's section @ FK @ tool; TCP z = spray axis),
        spray (n,) bool."""
        with self.cond:
            rows = list(self.ex.rows)
        if not rows:
            z = np.zeros((0, 3))
            return {"t_s": np.zeros(0), "seq": np.zeros(0, np.int64), "q": np.zeros((0, 6)), "tcp": z, "axis": z,
                    "spray": np.zeros(0, bool)}
        t = np.array([r[0] for r in rows])
        seq = np.array([r[1] for r in rows], dtype=np.int64)
        q = np.array([r[2] for r in rows])
        spray = np.array([r[3] for r in rows], dtype=bool)
        sec = np.array([r[4] for r in rows], dtype=np.int64)
        T = self.lim.fk(q) @ self.tool
        if self.plan is not None:
            W = np.stack([self.plan.base_for(s) for s in sec])
            T = W @ T
        return {"t_s": t, "seq": seq, "q": q, "tcp": T[:, :3, 3], "axis": T[:, :3, 2], "spray": spray}

    def write_log(self, path: str) -> int:
        """Write the executed log as CSV (LOG_COLUMNS); returns the row count."""
        a = self.log_arrays()
        with open(path, "w", newline="", encoding="ascii") as fh:
            w = csv.writer(fh)
            w.writerow(LOG_COLUMNS)
            for i in range(a["t_s"].shape[0]):
                w.writerow([f"{a['t_s'][i]:.6f}", int(a["seq"][i])] + [f"{v:.7f}" for v in a["q"][i]] +
                           [f"{v:.6f}" for v in a["tcp"][i]] + [f"{v:.6f}" for v in a["axis"][i]] +
                           [int(a["spray"][i])])
        return int(a["t_s"].shape[0])


def read_log(path: str) -> dict:
    """Read an executed-log CSV (LOG_COLUMNS) into the arrays of Emulator.log_arrays."""
    with open(path, newline="", encoding="ascii") as fh:
        r = csv.reader(fh)
        head = next(r, None)
        if head is None or tuple(head[:len(LOG_COLUMNS)]) != LOG_COLUMNS:
            raise ValueError(f"{path}: not an executed log (expected columns {', '.join(LOG_COLUMNS)})")
        rows = [row for row in r if row]
    try:
        a = np.array([[float(v) for v in row[:len(LOG_COLUMNS)]] for row in rows], dtype=np.float64).reshape(-1, 15)
    except ValueError as e:
        raise ValueError(f"{path}: bad number in the log ({e})") from None
    return {"t_s": a[:, 0], "seq": a[:, 1].astype(np.int64), "q": a[:, 2:8], "tcp": a[:, 8:11], "axis": a[:, 11:14],
            "spray": a[:, 14] >= 0.5}
