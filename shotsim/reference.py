"""NumPy float64 reference of the deposition model (docs/design.md §4), dense over all faces at every step.

Written for clarity, straight from the equations: used by tests and the kernel benchmark as ground truth.
No culling, no chart, no JAX.
"""
from __future__ import annotations

import numpy as np

from shotsim.model import DEFAULT_MODEL, SprayModel


def flow_integral(t, period, duty, flow_high, phase=0.0):
    """F(t) in m^3: the exact integral of the square-wave flow (flow_high in L/s)."""
    def g(tau):
        k = np.floor(tau / period)
        return flow_high * 1e-3 * (k * duty * period + np.minimum(tau - k * period, duty * period))
    t = np.asarray(t, np.float64)
    return g(t + phase) - g(phase)


def step_volumes(n_steps, dt, period, duty, flow_high, phase=0.0):
    t = np.arange(n_steps + 1) * dt
    return np.diff(flow_integral(t, period, duty, flow_high, phase))


def thickness_cm(alpha_deg, model: SprayModel = DEFAULT_MODEL):
    return np.maximum(np.polyval(model.thickness_coeffs, alpha_deg), 0.0)


def rebound(beta, n_in, model: SprayModel = DEFAULT_MODEL):
    r = (model.rebound_beta * (beta / (np.pi / 2)) ** 2 + model.rebound_base
         + model.rebound_zone * (0.5 * (n_in @ np.array([0.0, 0.0, -1.0])) + 0.5) ** 2)
    return np.clip(r, 0.0, 1.0)


def _angle(a, b):
    cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.arccos(np.clip(cos, -1.0, 1.0))


def _tri_area(a, b, c):
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=-1)


def step_increment(vertices, faces, tcp, axis, volume, model: SprayModel = DEFAULT_MODEL):
    """Thickness added to every face (nf,) m by one step at TCP `tcp` (3,) with attack axis `axis` (3,)
    spraying `volume` m^3."""
    tri = vertices[faces]                                    # (nf, 3, 3)
    centroid = tri.mean(axis=1)
    n_in = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    a_c = 0.5 * np.linalg.norm(n_in, axis=1)
    n_in = n_in / (2 * a_c[:, None])
    z = axis / np.linalg.norm(axis)
    nozzle = tcp - model.nozzle_distance * z
    d = centroid - nozzle
    alpha = np.degrees(_angle(z[None], d))
    beta = _angle(-n_in, d)
    # project each vertex onto the cone base plane (normal z at distance h from the nozzle)
    w = tri - nozzle
    wz = w @ z
    in_front = np.all(wz > 1e-6, axis=1) & (beta < np.pi / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = nozzle + w * (model.nozzle_distance / wz)[..., None]
        a_s = _tri_area(q[:, 0], q[:, 1], q[:, 2])
    dh = (a_s / a_c) * thickness_cm(alpha, model) * 0.01 * (1 - rebound(beta, n_in, model)) \
        * volume / model.reference_volume_m3
    return np.where(in_front, dh, 0.0)


def deposit(vertices, faces, tcp, axis, volume, model: SprayModel = DEFAULT_MODEL):
    """Heightmap (nf,) m in mesh face order: the sum of step_increment over steps tcp (T, 3),
    axis (T, 3), volume (T,) m^3."""
    vertices = np.asarray(vertices, np.float64)
    h = np.zeros(len(faces))
    for p, a, v in zip(np.asarray(tcp, np.float64), np.asarray(axis, np.float64), np.asarray(volume, np.float64)):
        if v != 0.0:
            h += step_increment(vertices, faces, p, a, v, model)
    return h


def reference_volume_from_radial(n: int = 200001) -> float:
    """V_R (m^3) by revolving the radial polynomial (cm) over 0..its root (docs/design.md §4.5): 21.18 L."""
    coeffs = (-0.002663, 0.03354, -0.1008, 18.35)
    roots = np.roots(coeffs)
    x0 = min(r.real for r in roots if abs(r.imag) < 1e-9 and r.real > 0)
    x = np.linspace(0.0, x0, n)
    t = np.polyval(coeffs, x)
    return float(np.trapezoid(t * 2 * np.pi * x, x) * 1e-6)
