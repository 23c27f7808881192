"""Deposit as executed: from a robot's executed log (time, TCP, attack axis, spray) to deposition steps and a
heightmap, with the same kernel, flow and metrics as a planned simulation (docs/design.md §9, the report's §5.3).

Log convention (robot_link emulator CSV): rows at times t_i; the spray state of row i holds on [t_i, t_{i+1}].
The pump clock starts at the first sprayed row (tau = t - t_on, as a planned path starts at tau = 0), and
the square wave Q(tau) runs from there; nothing is pumped while the spray is off.

Steps: boundaries b_k = t_on + k dt. Step k sits at the log position at b_{k+1} (a planned step i sits at
i dt) and carries the exact volume pumped during [b_k, b_{k+1}] while sprayed: the log times and the step
boundaries are merged and every piece's volume comes from shotsim.flow.interval_volume, so a speed change
inside a step changes where the concrete goes, never how much.

A log with the pump's own state (robot_link's emulated pump, the log's `pump` column: the pump flows and the
spray is on from that row to the next, with a row at every flow edge) is deposited with that state instead of
the nominal square wave: a piece's volume is flow_high times its duration while the logged pump flows, which is
the exact integral of the real pump's flow whatever its true period.

A log whose flow follows the TCP speed (shotsim.flow_follow; robot_link's `pump_rate` column: the pump's
stroke rate at each row, a fraction of the nominal one) runs the pump's clock at that rate: the pump's phase
time tau = integral of the rate (shotsim.flow_follow.pump_clock, interpolated linearly between rows) replaces
t - t_on in the square wave, so a piece's volume is interval_volume(tau(a), tau(b)); with the logged pump state
a flowing piece holds flow_high (tau(b) - tau(a)).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from shotsim.errors import InputError
from shotsim.flow import LITRE, host_interval_volume
from shotsim.flow_follow import pump_clock
from shotsim.kernel import deposit
from shotsim.metrics import section_bounds, section_metrics
from shotsim.geometry import normalize


class ExecutedSteps(NamedTuple):
    """tcp, axis: (m, 3) m / unit; volume: (m,) m^3; t_s: (m,) s end time of each step (log clock);
    speed: (m,) m/s mean TCP speed over each step; t_on: s, first sprayed time."""
    tcp: np.ndarray
    axis: np.ndarray
    volume: np.ndarray
    t_s: np.ndarray
    speed: np.ndarray
    t_on: float


def _interp(t_log, x, t):
    return np.stack([np.interp(t, t_log, x[:, j]) for j in range(x.shape[1])], axis=1)


def executed_steps(t, tcp, axis, spray, *, dt: float, period: float, duty: float, flow_high: float,
                   phase: float = 0.0, pump=None, rate=None) -> ExecutedSteps:
    """t: (n,) s nondecreasing; tcp: (n, 3) m; axis: (n, 3); spray: (n,) bool. Flow as Trajectory (L/s).
    pump: (n,) bool, the logged pump state (module doc; None: the square wave of period, duty, phase from
    the first sprayed row). rate: (n,) the pump's logged stroke rate, fraction of nominal (module doc; None:
    1). Raises InputError for a log that never sprays or has bad shapes."""
    t = np.asarray(t, np.float64)
    tcp, axis = np.asarray(tcp, np.float64), np.asarray(axis, np.float64)
    spray = np.asarray(spray, bool)
    n = t.shape[0]
    if n < 2 or tcp.shape != (n, 3) or axis.shape != (n, 3) or spray.shape != (n,):
        raise InputError("executed log: need at least 2 rows of t, tcp (n, 3), axis (n, 3), spray (n,)")
    if pump is not None and np.shape(pump) != (n,):
        raise InputError(f"executed log: pump must have one state per row ({n}), got shape {np.shape(pump)}")
    if rate is not None and (np.shape(rate) != (n,) or not np.all(np.isfinite(rate)) or np.any(np.asarray(rate) < 0)):
        raise InputError(f"executed log: pump_rate must be one finite rate >= 0 per row ({n})")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise InputError("executed log: t_s must be finite and nondecreasing")
    on = np.flatnonzero(spray[:-1] & (np.diff(t) > 0))
    if on.size == 0:
        raise InputError("executed log: the spray is never on")
    t_on, t_off = t[on[0]], t[on[-1] + 1]
    K = int(np.ceil((t_off - t_on) / dt - 1e-9))
    bounds = t_on + dt * np.arange(K + 1)
    cuts = np.union1d(t[(t >= t_on) & (t <= t_off)], bounds[bounds <= t_off])
    a, b = cuts[:-1], cuts[1:]
    row = np.clip(np.searchsorted(t, a, side="right") - 1, 0, n - 1)      # the row whose state holds on [a, b)
    live = spray[row] & (b > a)
    if rate is None:
        ta, tb = a - t_on, b - t_on
    else:                                         # the pump's phase time (module doc)
        clock = pump_clock(t, rate)
        ta, tb = (np.interp(x, t, clock) - np.interp(t_on, t, clock) for x in (a, b))
    if pump is not None:                          # the logged pump: flow_high while it flows
        live &= np.asarray(pump, bool)[row]
        vol = flow_high * LITRE * (tb - ta)
    else:
        vol = np.asarray(host_interval_volume(ta, tb, period=period, duty=duty, flow_high=flow_high, phase=phase),
                         np.float64)
    k = np.minimum(((0.5 * (a + b) - t_on) / dt).astype(np.int64), K - 1)
    volume = np.zeros(K)
    np.add.at(volume, k, np.where(live, vol, 0.0))
    t_end = bounds[1:]
    p = _interp(t, tcp, t_end)
    ax = _interp(t, axis, t_end)
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    p0 = _interp(t, tcp, bounds[:-1])
    speed = np.linalg.norm(p - p0, axis=1) / dt
    return ExecutedSteps(p, ax, volume, t_end, speed, float(t_on))


def planned_log(tcp, axis, *, speed, dt: float = 0.01):
    """The same polyline at its programmed TCP speed (a planned, ideal execution) as a log: t (m,), tcp, axis,
    spray (all on). tcp: (n, 3) m; speed: m/s, one for every segment or (n - 1,) one per segment (> 0)."""
    tcp, axis = np.asarray(tcp, np.float64), np.asarray(axis, np.float64)
    seg = np.linalg.norm(np.diff(tcp, axis=0), axis=1)
    if np.ndim(speed) == 0:
        t_nodes = np.r_[0.0, np.cumsum(seg)] / float(speed)
    else:
        t_nodes = np.r_[0.0, np.cumsum(seg / np.asarray(speed, np.float64).reshape(seg.shape))]
    t = np.union1d(np.arange(0.0, t_nodes[-1], dt), t_nodes)
    return t, _interp(t_nodes, tcp, t), _interp(t_nodes, axis, t), np.ones(t.shape[0], bool)


@functools.partial(jax.jit, static_argnames=("lay",))
def _deposit_metrics(dev, tcp, axis, vol, *, lay):
    h = deposit(dev, lay, tcp, normalize(axis), vol)
    return h, section_metrics(h, dev.face_y, dev.face_z, dev.ground_z)


def deposit_steps(sim, steps: ExecutedSteps):
    """Deposit steps on a shotsim.Simulator's scene. Returns (heightmap (nf,) m mesh order, metrics dict of
    floats: docs/design.md §11 names plus projection_time_s, steps, mean/min/max TCP speed while spraying)."""
    h, out = deposit_steps_sorted(sim, steps)
    return np.asarray(sim.to_mesh_order(h), np.float64), out


def deposit_steps_sorted(sim, steps: ExecutedSteps):
    """As `deposit_steps`, the heightmap (nf,) float32 m in the scene's SORTED face order (the order the
    kernel, the Simulator's heightmaps and shotsim.lining use)."""
    m = steps.tcp.shape[0]
    size = sim.padded(m)
    pad = size - m
    tcp = np.concatenate([steps.tcp, np.repeat(steps.tcp[-1:], pad, 0)]).astype(np.float32)
    axis = np.concatenate([steps.axis, np.repeat(steps.axis[-1:], pad, 0)]).astype(np.float32)
    vol = np.concatenate([steps.volume, np.zeros(pad)]).astype(np.float32)
    h, met = _deposit_metrics(sim.dev, jnp.asarray(tcp), jnp.asarray(axis), jnp.asarray(vol), lay=sim.layout)
    out = {k: float(v) for k, v in met.items()}
    live = steps.volume > 0
    sp = steps.speed[live] if live.any() else steps.speed
    out.update(projection_time_s=float(steps.t_s[-1] - steps.t_on), steps=int(m), volume_m3=float(steps.volume.sum()),
               speed_mean_mps=float(sp.mean()), speed_min_mps=float(sp.min()), speed_max_mps=float(sp.max()))
    return np.asarray(h), out


def dwell_explanation(scene, t_a, tcp_a, spray_a, h_a, t_b, tcp_b, spray_b, h_b, *, n_bins: int = 12):
    """How much of the thickness difference between two executions of the same path (a vs b) the TCP
    dwell time explains. The wall's cross-section angle (chart theta) is cut into n_bins bins over the
    sprayed range; per bin: sprayed TCP time of each log and mean thickness of the faces (within the section
    bounds of the thicker of the two layers, shotsim.metrics.section_bounds). Returns dict: theta_edges
    (n_bins + 1,), dwell_ratio and thickness_ratio (n_bins,) a / b (nan where a bin is empty), correlation
    (Pearson, over the finite bins) and the least-squares slope of thickness_ratio on dwell_ratio through the
    mean (1 = thickness follows dwell exactly)."""
    def dwell(t, tcp, spray, edges):
        t, tcp, spray = np.asarray(t), np.asarray(tcp), np.asarray(spray, bool)
        mid = 0.5 * (tcp[1:] + tcp[:-1])
        th, _, _ = scene.to_chart(mid)
        w = np.where(spray[:-1], np.diff(t), 0.0)
        return np.histogram(th, bins=edges, weights=w)[0], th[w > 0]

    th_a = scene.to_chart(np.asarray(tcp_a)[np.asarray(spray_a, bool)])[0]
    lo, hi = np.percentile(th_a, 1), np.percentile(th_a, 99)
    edges = np.linspace(lo, hi, n_bins + 1)
    da, _ = dwell(t_a, tcp_a, spray_a, edges)
    db, _ = dwell(t_b, tcp_b, spray_b, edges)
    c = scene.face_centroids
    th_f, y_f, _ = scene.to_chart(c)
    y_lo, y_hi = (float(v) for v in section_bounds(np.maximum(h_a, h_b), y_f))     # (inf, -inf): no concrete
    band = (y_f >= y_lo) & (y_f <= y_hi)
    idx = np.digitize(th_f, edges) - 1
    ha, hb = np.full(n_bins, np.nan), np.full(n_bins, np.nan)
    for k in range(n_bins):
        m = band & (idx == k)
        if m.sum() >= 10:
            ha[k], hb[k] = np.mean(h_a[m]), np.mean(h_b[m])
    with np.errstate(divide="ignore", invalid="ignore"):
        dr, hr = da / db, ha / hb
    ok = np.isfinite(dr) & np.isfinite(hr)
    x, y = dr[ok], hr[ok]
    corr = float(np.corrcoef(x, y)[0, 1]) if ok.sum() >= 3 else float("nan")
    slope = float(np.sum((x - x.mean()) * (y - y.mean())) / np.sum((x - x.mean()) ** 2)) if ok.sum() >= 3 else float("nan")
    return {"theta_edges": edges, "dwell_ratio": dr, "thickness_ratio": hr, "correlation": corr, "slope": slope}
