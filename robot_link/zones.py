"""Linear moves (MoveL) with corner zones, as the emulator executes them: the TCP path of a run of linear
targets, turned into the dense joint polyline the executor (robot_link.motion) follows.

An ABB controller does not pass through a linear target with zone z > 0: the TCP leaves the straight line
z before the target and joins the next line z after it (the zone is shrunk to half of either move, as the
controller does), along a corner path. Here the corner path is the quadratic Bezier curve from the point A
at z before the target to the point B at z after it with the target P as control point (tangent to both
lines, within z of the target; its middle point, where the target counts as reached, is (A + 2 P + B) / 4),
and the orientation follows the same construction (de Casteljau with slerp), so that position and
orientation both join the straight parts without a kink. The straight parts keep the move's own interpolation (position linear,
orientation slerp from target to target). Both are sampled every `step_m` (and `step_rad` of rotation) and
brought back to joints with the analytic IK, the branch nearest the previous joints (robot_link.cartesian).
A zone needs the move after the target: a linear target waits (`pending`) until the next point arrives, is
the last point of the job, or the job ends; a target followed by a joint move, a section change or with
zone 0 is a fine point (the path passes through it). Where the IK cannot follow a part smoothly (near a
singularity) that move falls back to joint interpolation, counted in `fallbacks`.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from robot_link.cartesian import MAX_VIA_JUMP_RAD, STEP_M, STEP_RAD

MIN_STEP = 0.2      # a straight part shorter than this many steps is left out (the corner path starts there)


class Vertex(NamedTuple):
    """One executor vertex: q (6,) rad and Executor.add's keywords (seq -1: a via point; blend_m None: the
    zone)."""
    q: np.ndarray
    seq: int
    speed: float | None
    zone: float
    spray: bool
    section: int
    duration: float | None
    blend_m: float | None = None


def _rotvec(R):
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()


def _rot(v):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.atleast_2d(v)).as_matrix()


class LinearPath:
    """Feeds commit points (seq, q, linear, speed, zone, spray, section, duration) and yields the executor's
    vertices. robot: planner.robot.Robot; tool: (4, 4) flange_T_tcp. zones=False: every linear target is a
    fine point of the straight line (the emulator before corner zones)."""

    def __init__(self, robot, tool, *, zones: bool = True, step_m: float = STEP_M, step_rad: float = STEP_RAD,
                 max_jump_rad: float = MAX_VIA_JUMP_RAD):
        self.robot, self.tool = robot, np.asarray(tool, np.float64)
        self.tool_inv = np.linalg.inv(self.tool)
        self.zones, self.step_m, self.step_rad, self.max_jump = bool(zones), float(step_m), float(step_rad), max_jump_rad
        self.fallbacks = 0
        self.reset()

    def reset(self) -> None:
        self.pending = None        # the last linear target, waiting for its successor
        self.last = None           # (q, pose, section) where the path so far ends
        self.move_from = None      # (pose of the target before the pending one, fraction of the move done)

    def pose(self, q) -> np.ndarray:
        return self.robot.base_T_flange(np.asarray(q, np.float64)) @ self.tool

    # ------------------------------------------------------------------------------------------ feeding
    def push(self, point) -> list:
        """Vertices made final by one more commit point (the point itself may become `pending`)."""
        seq, q, linear, speed, zone, spray, section, duration = point
        q = np.asarray(q, np.float64)
        out = []
        p = self.pending
        if p is not None:
            corner = self.zones and linear and p[4] > 0 and int(section) == int(p[6])
            out += self._finish(p, point if corner else None)
            self.pending = None
        if linear and self.last is not None and self.last[2] == int(section):
            self.pending = point
            if self.move_from is None:
                self.move_from = (self.last[1], 0.0)
            return out
        out.append(Vertex(q, int(seq), speed, float(zone), bool(spray), int(section), duration))
        self.last, self.move_from = (q, self.pose(q), int(section)), None
        return out

    def flush(self) -> list:
        """The pending target as a fine point (the job's last point, or its end)."""
        p, self.pending = self.pending, None
        return self._finish(p, None) if p is not None else []

    # ------------------------------------------------------------------------------------------ geometry
    def _finish(self, p, nxt) -> list:
        """Vertices of the pending move p up to its target (nxt None: a fine point) or through its corner
        towards nxt, the next linear point. The corner path's second half belongs to the next move (its
        speed and spray: the controller sets a signal programmed between two moves in the middle of the
        corner path)."""
        seq, q, _, speed, zone, spray, section, duration = p
        q = np.asarray(q, np.float64)
        T1 = self.pose(q)
        T0, s0 = self.move_from
        via = dict(speed=speed, zone=max(float(zone), 1e-3), spray=bool(spray), section=int(section),
                   duration=duration, blend_m=float(zone))
        if nxt is None:
            poses, mid = self._line(T0, T1, s0, 1.0)[1:], None
        else:
            T2 = self.pose(nxt[1])
            l01, l12 = _dist(T0, T1), _dist(T1, T2)
            z = min(float(zone), 0.5 * l01, 0.5 * l12)
            s_a, s_b = 1.0 - z / max(l01, 1e-12), z / max(l12, 1e-12)
            straight = self._line(T0, T1, s0, max(s_a, s0))[1:]
            corner = self._corner(_interp(T0, T1, s_a), T1, _interp(T1, T2, s_b))
            mid = len(straight) + len(corner) // 2 - 1
            poses = straight + corner
        qs = self._follow(poses)
        if qs is not None and mid is None and qs.shape[0] and np.max(np.abs(qs[-1] - q)) > self.max_jump:
            qs = None                                      # the line ends on another IK branch than the target
        if qs is None:                                     # cannot follow the line: joint interpolation
            self.fallbacks += 1
            self.last, self.move_from = (q, T1, int(section)), None
            return [Vertex(q, int(seq), speed, float(zone), bool(spray), int(section), duration)]
        if mid is None:
            self.last, self.move_from = (q, T1, int(section)), None
            return ([Vertex(x, -1, **via) for x in qs[:-1]]
                    + [Vertex(q, int(seq), speed, float(zone), bool(spray), int(section), duration)])
        self.last, self.move_from = (qs[-1], poses[-1], int(section)), (T1, s_b)
        after = dict(via, speed=nxt[3], spray=bool(nxt[5]))
        return [Vertex(x, int(seq) if i == mid else -1, **(via if i <= mid else after)) for i, x in enumerate(qs)]

    def _line(self, T0, T1, s0: float, s1: float) -> list:
        """Poses on the straight move T0 -> T1 (position linear, orientation slerp) from s0 to s1 of it
        (fractions), every step_m / step_rad, both ends included (one pose when s0 = s1)."""
        L = _dist(T0, T1) * (s1 - s0)
        w = np.linalg.norm(_rotvec(T0[:3, :3].T @ T1[:3, :3])) * (s1 - s0)
        if max(L / self.step_m, w / self.step_rad) < MIN_STEP:
            return [_interp(T0, T1, s0)]               # nothing worth a segment: no sliver for the executor
        m = int(np.ceil(max(L / self.step_m, w / self.step_rad) - 1e-9))
        return list(_interp_many(T0, T1, np.linspace(s0, s1, m + 1) if m > 0 else np.array([s0])))

    def _corner(self, A, P, B) -> list:
        """Poses on the corner path A -> B with control point P, B included, A not: an even number m of
        them, the one at tau 1/2 at index m / 2 - 1. De Casteljau on both: the position is the quadratic
        Bezier curve, the orientation slerp(slerp(R_A, R_P, tau), slerp(R_P, R_B, tau), tau), so the
        TCP's velocity and angular velocity (per path length) join those of both straight parts."""
        a, p, b = A[:3, 3], P[:3, 3], B[:3, 3]
        L = np.linalg.norm(p - a) + np.linalg.norm(b - p)
        w1, w2 = _rotvec(A[:3, :3].T @ P[:3, :3]), _rotvec(P[:3, :3].T @ B[:3, :3])
        turn = np.linalg.norm(w1) + np.linalg.norm(w2)
        m = max(int(np.ceil(max(L / self.step_m, turn / self.step_rad) / 2)), 1) * 2
        tau = np.arange(1, m + 1) / m
        pos = ((1 - tau) ** 2)[:, None] * a + (2 * tau * (1 - tau))[:, None] * p + (tau ** 2)[:, None] * b
        R1 = A[:3, :3] @ _rot(tau[:, None] * w1)
        R2 = P[:3, :3] @ _rot(tau[:, None] * w2)
        rel = _rotvec(np.swapaxes(R1, 1, 2) @ R2)
        R = R1 @ _rot(tau[:, None] * rel)
        T = np.tile(np.eye(4), (m, 1, 1))
        T[:, :3, :3], T[:, :3, 3] = R, pos
        return list(T[:-1]) + [B]

    def _follow(self, poses):
        """Joints (m, 6) along poses (list of (4, 4) TCP in the base frame), the IK branch nearest the one
        before (starting from self.last), or None where no solution is near enough."""
        from planner.ik import ik_all

        if not poses:
            return np.zeros((0, 6))
        res = ik_all(self.robot, np.stack(poses) @ self.tool_inv)
        prev, out = self.last[0], []
        for i in range(len(poses)):
            cand = res.q[i][res.valid[i]]
            if cand.shape[0] == 0:
                return None
            d = np.max(np.abs(cand - prev), axis=1)
            j = int(np.argmin(d))
            if d[j] > self.max_jump:
                return None
            prev = cand[j]
            out.append(prev)
        return np.array(out)


def _dist(T0, T1) -> float:
    return float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))


def _interp(T0, T1, s: float) -> np.ndarray:
    """The pose at fraction s of the straight move T0 -> T1 (position linear, orientation slerp)."""
    return _interp_many(T0, T1, np.array([float(s)]))[0]


def _interp_many(T0, T1, s) -> np.ndarray:
    """(m, 4, 4) poses at fractions s (m,) of the straight move T0 -> T1."""
    s = np.asarray(s, np.float64)
    T = np.tile(np.eye(4), (s.shape[0], 1, 1))
    T[:, :3, 3] = T0[:3, 3] + s[:, None] * (T1[:3, 3] - T0[:3, 3])
    T[:, :3, :3] = T0[:3, :3] @ _rot(s[:, None] * _rotvec(T0[:3, :3].T @ T1[:3, :3]))
    return T


def feed(ex, path, points, *, final: bool = False) -> None:
    """Append commit points (seq, q, linear, speed m/s or None, zone m, spray, section, duration s or None)
    to the executor ex: through `path` (a LinearPath: Cartesian lines and corner zones) or, path None, as
    they are (joint interpolation). final: the job has no further point, so a pending target is added too."""
    vertices = []
    for p in points:
        if path is None:
            vertices.append(Vertex(np.asarray(p[1], np.float64), int(p[0]), p[3], float(p[4]), bool(p[5]),
                                   int(p[6]), p[7]))
        else:
            vertices += path.push(p)
    if final and path is not None:
        vertices += path.flush()
    for v in vertices:
        ex.add(v.q, speed=v.speed, zone=v.zone, spray=v.spray, section=v.section, duration=v.duration, seq=v.seq,
               blend_m=v.blend_m)
