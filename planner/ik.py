"""Closed-form inverse kinematics of the ortho-parallel spherical-wrist arm (ABB IRB 6700 / IRB 1200).

Geometry (planner.robot.OPW, b = 0): wrist centre C = p_flange - c4 * x_flange. In the arm plane turned by q1,
u = horizontal distance of C from joint 2, w = its height above joint 2; with L = hypot(c3, a2) and
delta = atan2(-a2, c3):
    |(u, w)|^2 = c2^2 + L^2 - 2 c2 L sin(q3 - delta)                  (two elbow solutions)
    w + i u = (A + i B) e^{i q2},  A = c2 - L sin(q3 - delta),  B = L cos(q3 - delta)
The wrist is R_0_3^T R = Rx(q4) Ry(q5) Rx(q6) (XYX Euler, two solutions q5 >< 0).

Branch id (0..7) = 4 * shoulder (0 front: C in front of joint 1, 1 back) + 2 * elbow (0: q3 - delta =
asin(k), 1: pi - asin(k)) + wrist (0: q5 >= 0, 1: q5 < 0). Every joint whose range spans 2 pi or more gets all
its +-2 pi copies within limits, so K = 8 * prod_j (floor(range_j / 2 pi) + 1) slots per pose (48 for the
IRB 6700, 32 for the IRB 1200); slots without a solution have valid = False (their q is still finite).
At the wrist singularity (sin q5 = 0) the code returns q4 = 0 and q6 = the summed angle (one of infinitely many).
"""
from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np

TWO_PI = 2.0 * np.pi


class IKResult(NamedTuple):
    """q: (n, K, 6) float rad; valid: (n, K) bool; branch: (n, K) int 0..7 (see module docstring)."""
    q: np.ndarray
    valid: np.ndarray
    branch: np.ndarray


def copies_per_joint(robot) -> np.ndarray:
    """(6,) int: how many 2 pi copies of one angle can lie within each joint's range."""
    return (np.floor((robot.q_upper - robot.q_lower) / TWO_PI + 1e-12) + 1).astype(int)


def n_slots(robot) -> int:
    """K, the fixed number of solution slots per pose."""
    return 8 * int(np.prod(copies_per_joint(robot)))


def ik_all(robot, base_T_flange: np.ndarray, *, tol: float = 1e-9) -> IKResult:
    """All IK solutions of flange poses in the robot base frame.

    base_T_flange: (n, 4, 4) or (4, 4) float, m. Returns IKResult with q (n, K, 6) rad within
    [q_lower - tol, q_upper + tol] where valid.
    """
    T = np.asarray(base_T_flange, dtype=np.float64)
    single = T.ndim == 2
    T = T.reshape(-1, 4, 4)
    q8, ok8 = _ik8(robot.opw, T)                                   # (n, 8, 6), (n, 8)
    q, valid, branch = _expand(robot, q8, ok8, tol)
    if single:
        q, valid, branch = q[:1], valid[:1], branch[:1]
    return IKResult(q, valid, branch)


def ik_tcp(robot, cell, W_T_tcp: np.ndarray, car_y=None) -> IKResult:
    """IK of TCP poses in the world frame through the cell's base pose and tool.

    W_T_tcp: (n, 4, 4) float, m; car_y: car position along the tunnel, m (default cell.car_y).
    """
    W_T_tcp = np.asarray(W_T_tcp, dtype=np.float64)
    base_T_W = np.linalg.inv(cell.W_T_base(car_y))
    tcp_T_flange = np.linalg.inv(cell.flange_T_tcp)
    return ik_all(robot, base_T_W @ W_T_tcp @ tcp_T_flange)


def _ik8(p, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 8 principal solutions: q (n, 8, 6) rad with q4, q6 in (-pi, pi]; ok (n, 8) bool (position reachable)."""
    n = T.shape[0]
    R, pos = T[:, :3, :3], T[:, :3, 3]
    C = pos - p.c4 * R[:, :, 0]
    rho = np.hypot(C[:, 0], C[:, 1])
    phi = np.arctan2(C[:, 1], C[:, 0])
    L = np.hypot(p.c3, p.a2)
    delta = np.arctan2(-p.a2, p.c3)
    w = C[:, 2] - p.c1
    q = np.zeros((n, 8, 6))
    ok = np.zeros((n, 8), dtype=bool)
    for shoulder in (0, 1):
        q1 = phi if shoulder == 0 else phi + np.pi
        u = rho - p.a1 if shoulder == 0 else -rho - p.a1
        k = (p.c2 ** 2 + L ** 2 - u ** 2 - w ** 2) / (2.0 * p.c2 * L)
        reach = np.abs(k) <= 1.0
        s = np.arcsin(np.clip(k, -1.0, 1.0))
        for elbow in (0, 1):
            psi = s if elbow == 0 else np.pi - s
            q3 = psi + delta
            A, B = p.c2 - L * np.sin(psi), L * np.cos(psi)
            q2 = np.arctan2(u, w) - np.arctan2(B, A)
            c23, s23 = np.cos(q2 + q3), np.sin(q2 + q3)
            c1, s1 = np.cos(q1), np.sin(q1)
            R03 = np.zeros((n, 3, 3))                               # Rz(q1) @ Ry(q2 + q3)
            R03[:, 0] = np.stack([c1 * c23, -s1, c1 * s23], -1)
            R03[:, 1] = np.stack([s1 * c23, c1, s1 * s23], -1)
            R03[:, 2] = np.stack([-s23, np.zeros(n), c23], -1)
            M = np.swapaxes(R03, 1, 2) @ R
            sb = np.hypot(M[:, 1, 0], M[:, 2, 0])
            sing = sb < 1e-12
            for wrist in (0, 1):
                sg = 1.0 if wrist == 0 else -1.0
                q5 = np.arctan2(sg * sb, M[:, 0, 0])
                q4 = np.where(sing, 0.0, np.arctan2(sg * M[:, 1, 0], -sg * M[:, 2, 0]))
                q6 = np.where(sing, np.arctan2(M[:, 2, 1], M[:, 1, 1]),     # q5 = 0: M = Rx(q4 + q6)
                              np.arctan2(sg * M[:, 0, 1], sg * M[:, 0, 2]))
                b = 4 * shoulder + 2 * elbow + wrist
                q[:, b] = np.stack([q1, q2, q3, q4, q5, q6], -1)
                ok[:, b] = reach
    return q, ok


def _expand(robot, q8: np.ndarray, ok8: np.ndarray, tol: float):
    """Wrap each joint into its range and enumerate the 2 pi copies; -> q (n, K, 6), valid, branch (n, K)."""
    lo, hi = robot.q_lower, robot.q_upper
    base = lo + np.mod(q8 - lo + tol, TWO_PI) - tol                # first representative >= lo - tol
    counts = copies_per_joint(robot)
    combos = np.array(list(itertools.product(*[range(c) for c in counts])), dtype=np.float64)  # (m, 6)
    n, m = q8.shape[0], combos.shape[0]
    q = base[:, :, None, :] + TWO_PI * combos[None, None]          # (n, 8, m, 6)
    valid = ok8[:, :, None] & np.all(q <= hi + tol, axis=-1)
    branch = np.broadcast_to(np.arange(8)[None, :, None], (n, 8, m))
    return q.reshape(n, 8 * m, 6), valid.reshape(n, 8 * m), branch.reshape(n, 8 * m).copy()
