"""Independent peers for the conformance tests, written from the protocol texts and not from robot_link.

SimpleMessageClient / StateSubscriber follow REP-I0006 (ROS-Industrial Simple Message) and industrial_msgs:
a frame is int32 length (of what follows) | int32 msg_type | int32 comm_type | int32 reply_code | body, all
little-endian (the byte order the shotsim emulator uses). Standard message types PING 1, JOINT_POSITION 10,
JOINT_TRAJ_PT 11, STATUS 13 (ROBOT_STATUS); comm types TOPIC 1, SERVICE_REQUEST 2, SERVICE_REPLY 3; reply codes
SUCCESS 1, FAILURE 2. JOINT_TRAJ_PT body: int32 sequence, float32 joint_data[10], float32 velocity, float32
duration; special sequence numbers START_TRAJECTORY_DOWNLOAD -1, START_TRAJECTORY_STREAMING -2,
END_TRAJECTORY -3, STOP_TRAJECTORY -4. JOINT_POSITION body: int32 sequence, float32 joint_data[10].
ROBOT_STATUS body: int32 drives_powered, e_stopped, error_code, in_error, in_motion, mode, motion_possible
(TriState -1 unknown / 0 false / 1 true; mode 1 manual, 2 auto). Like industrial_robot_client's
sendAndReceiveMsg, `request` takes the next message on the socket as the reply.

NativeClient speaks the native line protocol of docs/protocol.md (ASCII lines, LF-terminated).
"""
from __future__ import annotations

import select
import socket
import struct
import time

PING, JOINT_POSITION, JOINT_TRAJ_PT, STATUS = 1, 10, 11, 13
TOPIC, SERVICE_REQUEST, SERVICE_REPLY = 1, 2, 3
SUCCESS, FAILURE = 1, 2
START_TRAJECTORY_DOWNLOAD, START_TRAJECTORY_STREAMING, END_TRAJECTORY, STOP_TRAJECTORY = -1, -2, -3, -4
STATUS_FIELDS = ("drives_powered", "e_stopped", "error_code", "in_error", "in_motion", "mode", "motion_possible")


def frame(msg_type: int, comm_type: int, body: bytes = b"", reply_code: int = 0) -> bytes:
    return struct.pack("<iiii", 12 + len(body), msg_type, comm_type, reply_code) + body


def traj_pt_body(seq: int, joints, velocity: float = 1.0, duration: float = 0.0) -> bytes:
    jd = [float(v) for v in joints] + [0.0] * (10 - len(joints))
    return struct.pack("<i", seq) + struct.pack("<10f", *jd) + struct.pack("<ff", velocity, duration)


class _Peer:
    def __init__(self, port: int, timeout: float = 10.0):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        self.timeout = timeout
        self.buf = b""
        self.eof = False

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def _fill(self, timeout: float) -> bool:
        """Read what arrives within timeout; False when nothing did. Sets eof when the peer closed."""
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return False
        try:
            d = self.sock.recv(65536)
        except ConnectionResetError:
            d = b""
        if not d:
            self.eof = True
            return False
        self.buf += d
        return True

    def closed_by_peer(self, timeout: float | None = None) -> bool:
        """True when the peer closes the connection (whatever it sent before is kept in buf)."""
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not self.eof and time.monotonic() < end:
            self._fill(0.05)
        return self.eof

    def close(self) -> None:
        self.sock.close()


class SimpleMessageClient(_Peer):
    """A Simple Message motion-port client. `received` lists every frame read: (msg_type, comm_type, reply_code,
    body)."""

    def __init__(self, port: int, timeout: float = 10.0):
        super().__init__(port, timeout)
        self.received = []

    def next_frame(self, timeout: float | None = None):
        """The next complete frame, or None when none arrives in time or the peer closed."""
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            if len(self.buf) >= 4:
                (n,) = struct.unpack_from("<i", self.buf)
                if len(self.buf) >= 4 + n:
                    mt, ct, rc = struct.unpack_from("<iii", self.buf, 4)
                    f = (mt, ct, rc, self.buf[16:4 + n])
                    self.buf = self.buf[4 + n:]
                    self.received.append(f)
                    return f
            left = end - time.monotonic()
            if self.eof or left <= 0:
                return None
            self._fill(min(left, 0.05))

    def request(self, msg_type: int, body: bytes = b""):
        """Send a SERVICE_REQUEST and take the next message as its reply."""
        self.send(frame(msg_type, SERVICE_REQUEST, body))
        return self.next_frame()

    def point(self, seq: int, joints, *, duration: float = 0.0, topic: bool = False):
        """JOINT_TRAJ_PT as a request (returns the reply) or a topic (returns None)."""
        body = traj_pt_body(seq, joints, 1.0, duration)
        if topic:
            self.send(frame(JOINT_TRAJ_PT, TOPIC, body))
            return None
        return self.request(JOINT_TRAJ_PT, body)

    def quiet(self, seconds: float) -> bool:
        """True when no frame arrives for `seconds`."""
        return self.next_frame(seconds) is None


class StateSubscriber(SimpleMessageClient):
    """A state-port subscriber: collects JOINT_POSITION (sequence, joints[10]) and ROBOT_STATUS (a dict)."""

    def __init__(self, port: int, timeout: float = 10.0):
        super().__init__(port, timeout)
        self.positions, self.statuses = [], []

    def pump(self, timeout: float = 0.05) -> None:
        """Read every frame that arrives within timeout."""
        end = time.monotonic() + timeout
        while True:
            f = self.next_frame(max(end - time.monotonic(), 0.0))
            if f is None:
                return
            mt, ct, rc, body = f
            if mt == JOINT_POSITION and len(body) == 44:
                v = struct.unpack("<i10f", body)
                self.positions.append((v[0], v[1:]))
            elif mt == STATUS and len(body) == 28:
                self.statuses.append(dict(zip(STATUS_FIELDS, struct.unpack("<7i", body))))

    def wait_until(self, cond, timeout: float = 20.0) -> bool:
        """Pump until cond(self) holds."""
        end = time.monotonic() + timeout
        while not cond(self):
            if time.monotonic() > end or self.eof:
                return False
            self.pump(0.05)
        return True


class NativeClient(_Peer):
    """A native-protocol peer: lines out, lines in."""

    def line(self, timeout: float | None = None) -> bytes | None:
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while b"\n" not in self.buf:
            left = end - time.monotonic()
            if self.eof or left <= 0:
                return None
            self._fill(min(left, 0.05))
        i = self.buf.index(b"\n")
        out, self.buf = self.buf[:i], self.buf[i + 1:]
        return out

    def expect(self, prefix: bytes, timeout: float | None = None, skip=(b"PROG ", b"HB")) -> bytes:
        """The first line starting with prefix, skipping lines that start with one of `skip`; else the first
        other line, or b'' when none arrives."""
        while True:
            ln = self.line(timeout)
            if ln is None:
                return b""
            if ln.startswith(prefix):
                return ln
            if not any(ln.startswith(k) for k in skip):
                return ln
