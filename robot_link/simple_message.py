"""ROS-Industrial Simple Message (REP-I0006), the subset the link needs, little-endian.

Frame: prefix int32 length (bytes after the prefix) | header msg_type, comm_type, reply_code (int32) | body.
JOINT_TRAJ_PT (11) body: sequence int32, joint_data float32[10] (rad), velocity float32 (fraction of max
joint velocity), duration float32 (s): 64 bytes after the prefix, 68 on the wire. Replies carry
dummy_data float32[10] (the full, fixed-size form). JOINT_POSITION (10) is a topic: sequence + joint_data[10].
STATUS (13, ROBOT_STATUS) is a topic: int32 drives_powered, e_stopped, error_code, in_error, in_motion, mode,
motion_possible (the wire order of industrial's robot_status.cpp and abb_driver's ROS_messages.sys), TriState
values -1 unknown, 0 false, 1 true; mode -1 unknown, 1 manual, 2 auto (industrial_msgs/RobotMode).

shotsim extensions (documented in docs/protocol.md, zero for a standard peer): in JOINT_TRAJ_PT requests
joint_data[9] = 1.0 spray on, joint_data[8] = section index; the emulator's JOINT_POSITION topic has sequence =
last executed point of the current job and joint_data[JOB_SLOT] = the job number, and its JOINT_TRAJ_PT replies
carry the job number in dummy_data[JOB_SLOT].
"""
from __future__ import annotations

import struct
from typing import NamedTuple

from robot_link.protocol import ProtocolError

PING, GET_VERSION, JOINT_POSITION, JOINT_TRAJ_PT, JOINT_TRAJ, STATUS = 1, 2, 10, 11, 12, 13
ROBOT_STATUS = STATUS
TOPIC, SERVICE_REQUEST, SERVICE_REPLY = 1, 2, 3
INVALID, SUCCESS, FAILURE = 0, 1, 2
START_TRAJECTORY_DOWNLOAD, START_TRAJECTORY_STREAMING, END_TRAJECTORY, STOP_TRAJECTORY = -1, -2, -3, -4
TS_UNKNOWN, TS_FALSE, TS_TRUE = -1, 0, 1
MODE_UNKNOWN, MODE_MANUAL, MODE_AUTO = -1, 1, 2
N_JOINTS = 10
SPRAY_SLOT, SECTION_SLOT, JOB_SLOT = 9, 8, 7
HEADER = struct.Struct("<iii")
PREFIX = struct.Struct("<i")
TRAJ_PT = struct.Struct("<i10fff")            # 48 bytes
JOINT_POS = struct.Struct("<i10f")            # 44 bytes
DUMMY = struct.Struct("<10f")                 # 40 bytes
STATUS_BODY = struct.Struct("<7i")            # 28 bytes
MAX_LENGTH = 256                              # largest accepted length field (JOINT_TRAJ_PT_FULL is 148)
KNOWN_TYPES = (PING, GET_VERSION, JOINT_POSITION, JOINT_TRAJ_PT, JOINT_TRAJ, STATUS, 14, 15)


class Message(NamedTuple):
    msg_type: int
    comm_type: int
    reply_code: int
    body: bytes


class TrajPoint(NamedTuple):
    sequence: int
    joints: tuple            # 10 floats, rad
    velocity: float
    duration: float


class RobotStatus(NamedTuple):
    """The ROBOT_STATUS body in wire order (TriState / RobotMode values)."""
    drives_powered: int = TS_UNKNOWN
    e_stopped: int = TS_UNKNOWN
    error_code: int = 0
    in_error: int = TS_UNKNOWN
    in_motion: int = TS_UNKNOWN
    mode: int = MODE_UNKNOWN
    motion_possible: int = TS_UNKNOWN


def frame(msg_type: int, comm_type: int, reply_code: int, body: bytes = b"") -> bytes:
    """Prefix + header + body as bytes on the wire."""
    return PREFIX.pack(HEADER.size + len(body)) + HEADER.pack(msg_type, comm_type, reply_code) + body


def traj_pt_request(seq: int, joints, velocity: float, duration: float, *, spray: bool | None = None,
                    section: int | None = None) -> bytes:
    """A JOINT_TRAJ_PT SERVICE_REQUEST (68 bytes). joints: up to 10 values, rad (rest zero)."""
    jd = [float(v) for v in joints] + [0.0] * (N_JOINTS - len(joints))
    if spray is not None:
        jd[SPRAY_SLOT] = 1.0 if spray else 0.0
    if section is not None:
        jd[SECTION_SLOT] = float(section)
    return frame(JOINT_TRAJ_PT, SERVICE_REQUEST, INVALID, TRAJ_PT.pack(int(seq), *jd, velocity, duration))


def reply(msg_type: int, code: int, *, job: int = 0) -> bytes:
    """A SERVICE_REPLY with the fixed-size dummy_data body (56 bytes on the wire); job goes to
    dummy_data[JOB_SLOT] (0: none)."""
    dummy = [0.0] * N_JOINTS
    dummy[JOB_SLOT] = float(job)
    return frame(msg_type, SERVICE_REPLY, code, DUMMY.pack(*dummy))


def reply_job(msg: Message) -> int:
    """The job number in a JOINT_TRAJ_PT reply (0 when the server does not say)."""
    if len(msg.body) != DUMMY.size:
        return 0
    v = DUMMY.unpack(msg.body)[JOB_SLOT]
    return int(v) if v == v and 0 < v < 2 ** 24 else 0


def joint_position(seq: int, joints, *, job: int | None = None) -> bytes:
    """A JOINT_POSITION topic (60 bytes). joints: up to 10 values, rad; job: into joint_data[JOB_SLOT]."""
    jd = [float(v) for v in joints] + [0.0] * (N_JOINTS - len(joints))
    if job is not None:
        jd[JOB_SLOT] = float(job)
    return frame(JOINT_POSITION, TOPIC, INVALID, JOINT_POS.pack(int(seq), *jd))


def robot_status(status: RobotStatus) -> bytes:
    """A ROBOT_STATUS topic (44 bytes on the wire)."""
    return frame(STATUS, TOPIC, INVALID, STATUS_BODY.pack(*(int(v) for v in status)))


def parse_robot_status(msg: Message) -> RobotStatus:
    if msg.msg_type != STATUS or len(msg.body) != STATUS_BODY.size:
        raise ProtocolError(f"ROBOT_STATUS body must be {STATUS_BODY.size} bytes, got {len(msg.body)}")
    return RobotStatus(*STATUS_BODY.unpack(msg.body))


def parse_traj_pt(msg: Message) -> TrajPoint:
    if msg.msg_type != JOINT_TRAJ_PT or len(msg.body) != TRAJ_PT.size:
        raise ProtocolError(f"JOINT_TRAJ_PT body must be {TRAJ_PT.size} bytes, got {len(msg.body)}")
    v = TRAJ_PT.unpack(msg.body)
    return TrajPoint(v[0], tuple(v[1:11]), v[11], v[12])


def parse_joint_position(msg: Message):
    if msg.msg_type != JOINT_POSITION or len(msg.body) != JOINT_POS.size:
        raise ProtocolError(f"JOINT_POSITION body must be {JOINT_POS.size} bytes")
    v = JOINT_POS.unpack(msg.body)
    return v[0], tuple(v[1:])


def decode(data: bytes) -> Message:
    """One complete frame (prefix included) -> Message. Raises ProtocolError."""
    r = FrameReader()
    msgs = r.feed(data)
    if len(msgs) != 1 or r.buf:
        raise ProtocolError("expected exactly one complete frame")
    return msgs[0]


class FrameReader:
    """Cuts a byte stream into Messages. The length prefix is checked before its body is read: a length
    below the header size or above MAX_LENGTH raises ProtocolError(413) and nothing more is buffered."""

    def __init__(self, max_length: int = MAX_LENGTH):
        self.max_length = max_length
        self.buf = b""

    def feed(self, data: bytes) -> list:
        self.buf += data
        out = []
        while len(self.buf) >= PREFIX.size:
            (n,) = PREFIX.unpack_from(self.buf)
            if n < HEADER.size or n > self.max_length:
                raise ProtocolError(f"frame length {n} outside [{HEADER.size}, {self.max_length}]", 413)
            if len(self.buf) < PREFIX.size + n:
                break
            mt, ct, rc = HEADER.unpack_from(self.buf, PREFIX.size)
            body = self.buf[PREFIX.size + HEADER.size:PREFIX.size + n]
            self.buf = self.buf[PREFIX.size + n:]
            if ct not in (TOPIC, SERVICE_REQUEST, SERVICE_REPLY):
                raise ProtocolError(f"invalid comm_type {ct}")
            out.append(Message(mt, ct, rc, body))
        return out

    def room(self) -> int:
        """Bytes to ask recv for: at most what the current frame can still need."""
        if len(self.buf) >= PREFIX.size:
            (n,) = PREFIX.unpack_from(self.buf)
            return max(PREFIX.size + n - len(self.buf), 1)
        return PREFIX.size - len(self.buf)
