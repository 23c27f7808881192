"""The emulator's Simple Message sessions (REP-I0006, docs/protocol.md): the motion port and the state port.

Motion port (as abb_driver's port 11000): answers requests, publishes nothing. PING request -> PING reply
SUCCESS (body echoed). JOINT_TRAJ_PT (11) comes as a SERVICE_REQUEST (a streaming client; answered SUCCESS or
FAILURE) or as a TOPIC (industrial_robot_client's downloader; no answer). Its sequence:
    >= 0   a point. Streaming: queued and executed as it arrives, in order (0 starts a job when none is open;
           a number already queued is answered SUCCESS without queuing it again, as after a reconnect; a gap
           is a FAILURE). Downloading: held, in order, until END_TRAJECTORY.
    -1     START_TRAJECTORY_DOWNLOAD: the first point of a download (restarts a download in progress).
    -2     START_TRAJECTORY_STREAMING: starts a streaming job (no point); while a job is open, no effect.
    -3     END_TRAJECTORY: downloading, the last point, after which the whole trajectory is executed;
           streaming, the end of the job (its joint data are not a point). With no job open: no effect.
    -4     STOP_TRAJECTORY: stop as soon as possible (the robot brakes to the end of its current segment);
           the points not reached are dropped and the job ends.
A job ends only with END_TRAJECTORY or STOP_TRAJECTORY, never with a disconnect. A request of any other
message type is answered FAILURE under its own msg_type (as industrial's MessageManager does); topics and
replies of other types are ignored. A length outside [12, 256] or a comm_type outside 1..3 closes the
connection (the frame cannot be answered); the server keeps listening for the next client.

State port (as abb_driver's port 11002): JOINT_POSITION (sequence = last executed point of the current job,
joint_data = the robot's joints, joint_data[JOB_SLOT] = job number) and ROBOT_STATUS topics every
state_period_s, to one subscriber at a time.
"""
from __future__ import annotations

import math
import time

import numpy as np

from robot_link import protocol as P
from robot_link import simple_message as SM
from robot_link.faults import InjectedDrop
from robot_link.joint_plan import limit_violation
from robot_link.link import LinkTimeout

SM_PLAN_ID = "00000000"
DOWNLOAD_MAX = 100_000         # points a download may hold


def simple_session(em, conn) -> None:
    """Serve one motion-port connection until it closes, breaks, idles out or a drop is injected."""
    reader = SM.FrameReader()
    while not em.stopping:
        if time.monotonic() - conn.last_rx > em.idle_timeout_s:
            raise LinkTimeout("peer silent")
        for m in conn.poll(reader, 0.02):
            _message(em, conn, m)


def _message(em, conn, m) -> None:
    request = m.comm_type == SM.SERVICE_REQUEST
    if m.comm_type == SM.SERVICE_REPLY:
        return                                                   # a stray reply: nothing to do
    if m.msg_type == SM.PING:
        if request:
            em.send_reply(conn, SM.frame(SM.PING, SM.SERVICE_REPLY, SM.SUCCESS, m.body))
        return
    if m.msg_type != SM.JOINT_TRAJ_PT:
        with em.cond:
            em.errors.append((400, f"unsupported message type {m.msg_type}"))
        if request:
            conn.send(SM.frame(m.msg_type, SM.SERVICE_REPLY, SM.FAILURE))
        return
    try:
        pt = SM.parse_traj_pt(m)
    except P.ProtocolError as e:
        with em.cond:
            em.refuse(400, str(e))
        code = SM.FAILURE
    else:
        if pt.sequence >= 0 and em.faults.on_point():
            raise InjectedDrop()
        code = trajectory_point(em, pt)
    if request:
        em.send_reply(conn, SM.reply(SM.JOINT_TRAJ_PT, code, job=em.job))


def _failure(em, code: int, text: str) -> int:
    em.refuse(code, text)
    return SM.FAILURE


def trajectory_point(em, pt: SM.TrajPoint) -> int:
    """Apply one JOINT_TRAJ_PT (module doc); returns the reply code."""
    s = pt.sequence
    if not all(math.isfinite(v) for v in pt.joints + (pt.velocity, pt.duration)):
        with em.cond:
            return _failure(em, 400, f"sequence {s}: a value is not finite")
    if s == SM.STOP_TRAJECTORY:
        em.stop_motion()
        return SM.SUCCESS
    with em.cond:
        if s == SM.START_TRAJECTORY_STREAMING:
            if not em.job_open:
                em.start_job(SM_PLAN_ID, None, "stream")
            return SM.SUCCESS
        if s == SM.START_TRAJECTORY_DOWNLOAD:
            if em.job_open and em.mode == "stream" and em.ex.n_targets:
                return _failure(em, 409, "busy: a streaming job is open (STOP_TRAJECTORY ends it)")
            if em.job_open:
                em.mode, em.download = "download", []
            else:
                em.start_job(SM_PLAN_ID, None, "download")
            return _hold(em, pt)
        if s == SM.END_TRAJECTORY:
            return _end(em, pt)
        if s < 0:
            return _failure(em, 400, f"unknown special sequence number {s}")
        if not em.job_open:
            if s != 0:
                return _failure(em, 412, f"point {s}: no job open (a job starts at 0, -1 or -2)")
            em.start_job(SM_PLAN_ID, None, "stream")
        if em.mode == "download":
            if s < len(em.download):
                return SM.SUCCESS                                # a resent point: already held
            if s != len(em.download):
                return _failure(em, 412, f"point {s} out of sequence (expected {len(em.download)})")
            return _hold(em, pt)
        if s <= em.acked:
            return SM.SUCCESS                                    # a resent point: already queued once
        if s != em.acked + 1:
            return _failure(em, 412, f"point {s} out of sequence (expected {em.acked + 1})")
        while em.ex.n_targets - len(em.ex.reached) >= em.capacity and not em.stopping:
            em.cond.wait(0.02)                                   # back-pressure: wait for room in the buffer
        ok, code, text = em.commit([_target(s, pt)])
        return SM.SUCCESS if ok else _failure(em, code, text)


def _target(index: int, pt: SM.TrajPoint) -> tuple:
    """The commit tuple of a point: joint move, duration-timed, default blending, extension slots."""
    sec = pt.joints[SM.SECTION_SLOT]
    section = int(sec) if 0 <= sec < 100 else 0
    return (index, np.array(pt.joints[:6], dtype=np.float64), False, None, 0.01, pt.joints[SM.SPRAY_SLOT] >= 0.5,
            section, max(pt.duration, 0.0))


def _hold(em, pt) -> int:
    """(cond held) Append a download point, checked against the one before it."""
    if len(em.download) >= DOWNLOAD_MAX:
        return _failure(em, 429, f"download full ({DOWNLOAD_MAX} points)")
    t = _target(len(em.download), pt)
    prev = em.download[-1][1] if em.download else None
    v = limit_violation(t[1][None], em.lim, previous=prev, max_jump_rad=em.max_jump_rad, first_index=t[0])
    if v is not None:
        return _failure(em, 422, v[1])
    em.download.append(t)
    return SM.SUCCESS


def _end(em, pt) -> int:
    """(cond held) END_TRAJECTORY: execute a download with its last point, or end a streaming job."""
    if not em.job_open:
        return SM.SUCCESS                                        # a repeated end marker
    if em.mode == "download":
        code = _hold(em, pt)
        if code != SM.SUCCESS:
            return code
        ok, err, text = em.commit(em.download, check_capacity=False)
        if not ok:
            return _failure(em, err, text)
        em.download = []
    em.n_total = em.acked + 1
    em.job_open = False
    em.cond.notify_all()
    return SM.SUCCESS


def state_session(em, conn, over) -> None:
    """Publish JOINT_POSITION + ROBOT_STATUS every state_period_s until over() or the subscriber leaves;
    whatever the subscriber sends is read and dropped."""
    reader = SM.FrameReader()
    due = time.monotonic()
    while not over():
        if time.monotonic() >= due:
            with em.cond:
                seq, q, job = em.last_executed, np.array(em.q_now), em.job
            conn.send(SM.joint_position(seq, q, job=job) + SM.robot_status(em.robot_status()))
            due = time.monotonic() + em.state_period_s
        conn.poll(reader, min(max(due - time.monotonic(), 0.0), 0.05))
