"""Path families in the surface chart (docs/design.md §5), closed-form and differentiable in the continuous
parameters, for one parameter set (lift with vmap).

The underlying path lives in unrolled wall coordinates (u, w): u is arc length along the cross-section
at y0 from the start point (+x wall, height z_start) over the crown to the same height on the other wall
(length U); w is the offset along the tunnel from y0. `straight` is w = 0; `zigzag` is the squared zigzag
starting at w = -h/2: run h along +y, riser v, run h back, riser v, ... until u reaches U. Its unrolled
arc length is s; total S = ceil(U / v) h + U. Circles: centre at s_k = k / (lambda N) on the underlying
path, offset r (cos phi x + sin phi y) in the tangent frame (phi = 2 pi k / N), projected back onto the
wall along the ray from the chart axis.

A path is returned as `PathVertices`: K_max polygon vertices (the robot's linear-move targets) with attack
axes; vertices past the end repeat the last one (zero-length segments), so padding needs no mask.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from shotsim.geometry import chart_coords, chart_lookup, chart_thetas, dot, normalize, safe_norm, wall_point
from shotsim.model import UNDERLYING_SPACING_M


class PathVertices(NamedTuple):
    """points: (K, 3) m on the wall. axes: (K, 3) unit attack axes (into the wall). x_axes: (K, 3) unit
    target x axes (circle paths: carried frame of the underlying path; else zeros).
    n_valid: () int number of distinct vertices. on_wall: () float min chart validity over the path.
    length: () float 3-D polygon length, m. extent: () float unrolled underlying length S, m.
    sigma: (K,) position of each vertex along the underlying path, sig / S in [0, 1] (circle paths: of the
    circle's centre), where the speed schedule's k(sigma) is evaluated (shotsim.schedule)."""

    points: jax.Array
    axes: jax.Array
    x_axes: jax.Array
    n_valid: jax.Array
    on_wall: jax.Array
    length: jax.Array
    extent: jax.Array
    sigma: jax.Array


def running_max(x):
    """jax.lax.cummax of x (n,), the same values, differentiated as a gather: each output is the input it takes
    its value from (the latest running maximum at or before it). jax's own cummax differentiates through an
    associative scan, ~800 operations per call under reverse mode in every program that builds a path."""
    held = jax.lax.stop_gradient(x)
    record = jnp.where(held >= jax.lax.cummax(held), jnp.arange(x.shape[0]), 0)
    return x[jax.lax.cummax(record)]


def cross_section(dev, lay, y0, z_start_abs):
    """The section at y0 as an arc-length table over the chart theta grid.

    Returns theta_grid (n_t,), s_grid (n_t,) cumulative arc length (m), s_start, s_end (the arc length
    at the start/end points where the wall is at height z_start_abs on the +x / -x side)."""
    theta = chart_thetas(dev, lay)
    r, _, ok = chart_lookup(dev, lay, theta, jnp.full(theta.shape, y0))
    ok = ok > 0.999
    q = wall_point(dev, r, theta, jnp.full(theta.shape, y0))
    # no arc across samples off the wall, and those never count as the start or end height
    seg = jnp.where(ok[1:] & ok[:-1], safe_norm(q[1:] - q[:-1]), 0.0)
    s = jnp.concatenate([jnp.zeros(1, q.dtype), jnp.cumsum(seg)])
    z = jnp.where(ok, q[:, 2], -1e3)
    # +x side (k < split): z rises from the seam to the crown; -x side (split <= k < n, n the real samples;
    # the grid is padded past n): falls. cummax makes each side monotone; the other side's samples (and the
    # padding) are held at -1e3 below any start height, and the interpolations clamp as on each side alone.
    k = jnp.arange(theta.shape[0])
    split, n = dev.chart_split, dev.chart_n_theta.astype(jnp.int32)
    z_up = running_max(jnp.where(k < split, z, -1e3))
    th_start = jnp.interp(z_start_abs, z_up, theta, right=theta[split - 1])
    z_down = running_max(jnp.where((k >= split) & (k < n), z, -1e3)[::-1])
    th_end = jnp.where(z_start_abs < z[n - 1], theta[n - 1],
                       jnp.interp(z_start_abs, z_down, theta[::-1], right=theta[split]))
    s_start = jnp.interp(th_start, theta, s)
    s_end = jnp.interp(th_end, theta, s)
    return theta, s, s_start, s_end


def zigzag_uw(s, U, h, v):
    """Unrolled squared zigzag at arc length s (...,): (u, w). h = 0 gives the straight path."""
    blk = h + v
    m = jnp.floor(s / blk)
    q = s - m * blk
    u = jnp.minimum(m * v + jnp.maximum(q - h, 0.0), U)
    run = jnp.minimum(q, h)
    even = jnp.mod(m, 2.0) < 0.5
    w = jnp.where(even, -0.5 * h + run, 0.5 * h - run)
    return u, w


def underlying(dev, lay, traj, zigzag: bool):
    """The extent of a set's underlying path at its section (traj: TrajArrays of scalars): (s_tab (n_t,)
    the section's arc-length table (cross_section), s_start m arc at the start point, U m unrolled section
    length, h, v m zigzag run and riser (0 and U for a straight path), S m unrolled underlying length:
    ceil(U / v) h + U for a zigzag, U otherwise)."""
    _, s_tab, s_start, s_end = cross_section(dev, lay, traj.y0, dev.ground_z + traj.z_start)
    U = s_end - s_start
    h = traj.h_dist if zigzag else jnp.zeros_like(U)
    v = traj.v_dist if zigzag else U
    S = jnp.ceil(U / v - 1e-6) * h + U if zigzag else U
    return s_tab, s_start, U, h, v, S


def _carry_frames(z_axes, g0):
    """x axes by the closed-form rule x_k = normalize(g - (g.z_k) z_k), g = x_{k-1} (docs/design.md §5)."""
    def step(g, z):
        x = normalize(g - dot(g, z) * z)
        return x, x
    _, xs = jax.lax.scan(step, g0, z_axes)
    return xs


def path_vertices(dev, traj, spec, *, smooth_end: bool = False) -> PathVertices:
    """Polygon vertices of one trajectory (traj: TrajArrays of scalars; spec: params.SimSpec, its lay, path,
    points_per_circle and n_vertices).

    smooth_end (static; the differentiable objective): a circle path stops at the last whole circle point
    k = floor(S lambda N), so its length is a staircase in lambda and S; with smooth_end one more vertex sits at
    the fractional k = S lambda N (the end of the underlying path). Paths without circles end at S anyway."""
    lay, circles, points_per_circle = spec.lay, spec.path.endswith("-circles"), spec.points_per_circle
    s_tab, s_start, U, h, v, S = underlying(dev, lay, traj, spec.path.startswith("zigzag"))
    theta_tab = chart_thetas(dev, lay)
    k = jnp.arange(spec.n_vertices, dtype=jnp.float32)
    if circles:
        per_m = traj.frequency * points_per_circle
        if smooth_end:
            n_valid = jnp.floor(S * per_m).astype(jnp.int32) + 2
            kk = jnp.minimum(k.astype(jnp.result_type(per_m)), S * per_m)
        else:
            n_valid = jnp.floor(S * per_m).astype(jnp.int32) + 1
            kk = jnp.minimum(k, (n_valid - 1).astype(jnp.float32))
        sig = kk / per_m
    else:
        n_valid = jnp.ceil(S / UNDERLYING_SPACING_M).astype(jnp.int32) + 1
        kk = k
        sig = jnp.minimum(k * UNDERLYING_SPACING_M, S)
    u, w = zigzag_uw(sig, U, h, v)
    th = jnp.interp(s_start + u, s_tab, theta_tab)
    y = traj.y0 + w
    r, n_in, ok = chart_lookup(dev, lay, th, y)
    centre = wall_point(dev, r, th, y)
    z_axes = -n_in
    if circles:
        x_axes = _carry_frames(z_axes, jnp.array([0.0, 1.0, 0.0], z_axes.dtype))
        y_axes = jnp.cross(z_axes, x_axes)
        phi = 2.0 * jnp.pi * kk / points_per_circle
        q = centre + traj.radius * (jnp.cos(phi)[:, None] * x_axes + jnp.sin(phi)[:, None] * y_axes)
        th_q, y_q = chart_coords(dev, lay, q)
        r_q, n_q, ok = chart_lookup(dev, lay, th_q, y_q)
        points = wall_point(dev, r_q, th_q, y_q)
        z_axes = -n_q
    else:
        points = centre
        x_axes = jnp.zeros_like(points)
    length = jnp.sum(safe_norm(points[1:] - points[:-1]))
    sigma = sig / jnp.where(S > 0, S, 1.0)
    return PathVertices(points, z_axes, x_axes, n_valid, jnp.min(ok), length, S, sigma)


class Steps(NamedTuple):
    """The path resampled at ds = v dt (docs/design.md §4.1). tcp: (T, 3) m; axis: (T, 3) unit; valid: (T,) bool
    (step i = 1..T sits at arc length i ds; valid while i ds <= path length)."""

    tcp: jax.Array
    axis: jax.Array
    valid: jax.Array


def arc_lengths(points):
    """(..., K) cumulative length (m) along polygons (..., K, 3), 0 at the first vertex."""
    seg = safe_norm(points[..., 1:, :] - points[..., :-1, :])
    return jnp.concatenate([jnp.zeros(seg.shape[:-1] + (1,), seg.dtype), jnp.cumsum(seg, axis=-1)], axis=-1)


def first_at_least(table, s, n: int, at):
    """First index j (clipped to [1, n - 1]) with table[at(j)] >= s (Q,): binary search of sorted tables of n
    entries (at(j) (Q,): the index in table of entry j of each query's table, e.g. `lambda j: j` for one table,
    `lambda j: which * n + j` for a flat (B n,) view of B tables)."""
    lo = jnp.zeros(s.shape, jnp.int32)
    hi = jnp.full(s.shape, n - 1, jnp.int32)
    for _ in range(max(int(np.ceil(np.log2(n))), 1) + 1):
        mid = (lo + hi) // 2
        go = table[at(mid)] < s
        lo = jnp.where(go, mid + 1, lo)
        hi = jnp.where(go, hi, mid)
    return jnp.clip(lo, 1, n - 1)


def polygon_at(L, points, axes, s, which=None):
    """Linear interpolation along a polygon at arc lengths s (Q,) m: L (K,) cumulative lengths (arc_lengths)
    of points (K, 3) with per-vertex axes (K, 3); or along polygons L (B, K), points, axes (B, K, 3) with
    query q on polygon which[q] (Q,) int. Returns tcp (Q, 3) and unit axis (Q, 3); past a polygon's end
    its last vertex."""
    n_vertices = L.shape[-1]
    if which is None:
        at = lambda i: i
    else:                                                      # flat views: polygon b starts at b * n_vertices
        L, points, axes = L.reshape(-1), points.reshape(-1, 3), axes.reshape(-1, 3)
        at = lambda i: which * n_vertices + i
    i = first_at_least(L, s, n_vertices, at)                 # first index with L[which, i] >= s
    L0, L1 = L[at(i - 1)], L[at(i)]
    den = L1 - L0
    t = jnp.clip((s - L0) / jnp.where(den > 0, den, 1.0), 0.0, 1.0)[:, None]
    lerp = lambda v: v[at(i - 1)] * (1 - t) + v[at(i)] * t
    return lerp(points), normalize(lerp(axes))


def resample(points, axes, ds, n_steps: int) -> Steps:
    """Arc-length resampling of a polygon (K, 3) with per-vertex axes (K, 3) into n_steps steps."""
    L = arc_lengths(points)
    s = jnp.arange(1, n_steps + 1, dtype=points.dtype) * ds
    tcp, axis = polygon_at(L, points, axes, s)
    return Steps(tcp, axis, s <= L[-1])
