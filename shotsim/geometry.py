"""Small NaN-safe vector helpers and chart lookups shared by paths and kernels."""
from __future__ import annotations

import jax
import jax.numpy as jnp

from shotsim.model import EPS


def safe_sqrt(x):
    """sqrt(max(x, 0)) with a finite (zero) gradient where x <= 0."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def safe_norm(v, axis=-1, keepdims=False):
    """|v| with a finite gradient at v = 0 (where it returns 0)."""
    return safe_sqrt(jnp.sum(v * v, axis=axis, keepdims=keepdims))


def normalize(v, axis=-1):
    n = safe_norm(v, axis=axis, keepdims=True)
    return v / jnp.maximum(n, EPS)


def dot(a, b):
    return jnp.sum(a * b, axis=-1)


def rows_at(a, idx):
    """a[idx] for idx (...,) int32 already in [0, len(a)): a (n, ...) -> (..., *a.shape[1:]), one gather with
    no index normalisation (jnp indexing adds a wrap of negative indices to every read)."""
    dims = jax.lax.GatherDimensionNumbers(offset_dims=tuple(range(idx.ndim, idx.ndim + a.ndim - 1)),
                                          collapsed_slice_dims=(0,), start_index_map=(0,))
    return jax.lax.gather(a, idx[..., None], dims, (1,) + a.shape[1:],
                          mode=jax.lax.GatherScatterMode.PROMISE_IN_BOUNDS)


def chart_lookup(dev, lay, theta, y):
    """Bilinear chart sample at theta (...,) rad, y (...,) m -> (r (...,) m, normal_in (..., 3) unit,
    valid (...,) in [0, 1]). Coordinates outside the chart clamp to its edge (valid tells). The grid's
    origin, steps and real sample counts are dev's (traced; the chart arrays are padded to a size class)."""
    n_t, n_y = dev.chart_n_theta, dev.chart_n_y
    ut = (theta - dev.chart_theta0) / dev.chart_dtheta
    uy = (y - dev.chart_y0) / dev.chart_dy
    ft = jnp.clip(ut, 0.0, n_t - 1.001)
    fy = jnp.clip(uy, 0.0, n_y - 1.001)
    i0 = jnp.floor(ft).astype(jnp.int32)
    j0 = jnp.floor(fy).astype(jnp.int32)
    wt = ft - i0
    wy = fy - j0
    # the four corners as flat indices into the (padded) grid, shared by every array read: in bounds by the
    # clips above, so one plain gather each (a[i0, j0] traces index normalisation for every read)
    n_cols = dev.chart_r.shape[1]
    corners = [(i0 + di) * n_cols + (j0 + dj) for di in (0, 1) for dj in (0, 1)]

    def bil(a):
        flat = a.reshape((-1,) + a.shape[2:])
        a00, a01, a10, a11 = (rows_at(flat, c) for c in corners)
        if a.ndim == 3:
            wt_, wy_ = wt[..., None], wy[..., None]
        else:
            wt_, wy_ = wt, wy
        return (1 - wt_) * ((1 - wy_) * a00 + wy_ * a01) + wt_ * ((1 - wy_) * a10 + wy_ * a11)

    inside = (ut >= -1e-3) & (ut <= n_t - 1 + 1e-3) & (uy >= -1e-3) & (uy <= n_y - 1 + 1e-3)
    return bil(dev.chart_r), normalize(bil(dev.chart_normal_in)), bil(dev.chart_valid) * inside


def chart_thetas(dev, lay):
    """(n_theta,) float32 chart theta grid, rad (n_theta padded: the grid continues past the real samples)."""
    return dev.chart_theta0 + dev.chart_dtheta * jnp.arange(lay.chart_shape[0], dtype=jnp.float32)


def wall_point(dev, r, theta, y):
    """(..., 3) world point at chart coordinates."""
    return jnp.stack([dev.axis_xz[0] + r * jnp.cos(theta), y, dev.axis_xz[1] + r * jnp.sin(theta)], axis=-1)


def chart_coords(dev, lay, p):
    """(..., 3) world points -> theta (...,) unwrapped into the chart's range, y (...,)."""
    theta = jnp.arctan2(p[..., 2] - dev.axis_xz[1], p[..., 0] - dev.axis_xz[0])
    theta = jnp.mod(theta + jnp.pi / 2, 2 * jnp.pi) - jnp.pi / 2
    return theta, p[..., 1]


def atan2_sq(y2, x):
    """atan2(sqrt(y2), x) for y2 >= 0, an angle in [0, pi] (rad), with a polynomial (Cephes atanf, ~1e-7 rad):
    XLA's atan2 on CPU is a scalar library call (~14 ns per element, once most of the kernel's time). Written
    so that each sqrt, rsqrt and divide has one user: XLA does not duplicate an expensive op into several
    fusions, and with one user each the kernel's whole face math fuses into one loop instead of five
    (BENCHMARKS.md "Where the kernel's time goes"). Finite gradients at y2 = 0."""
    x2 = x * x
    y_big = y2 > x2                                        # sqrt(y2) > |x|: hi = sqrt(y2), lo = |x|
    hi2 = jnp.where(y_big, y2, x2)
    inv_hi = jax.lax.rsqrt(jnp.where(hi2 > 0, hi2, 1.0))
    pos = y2 > 0
    lo = jnp.where(y_big, jnp.abs(x), jnp.where(pos, jnp.sqrt(jnp.where(pos, y2, 1.0)), 0.0))
    t = lo * inv_hi                                        # in [0, 1]
    big = t > 0.41421356237309503                          # tan(pi/8): reduce to |t'| <= tan(pi/8)
    t2 = jnp.where(big, (t - 1.0) / (t + 1.0), t)
    z = t2 * t2
    p = ((((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z - 3.33329491539e-1) * z
         * t2 + t2)
    a = jnp.where(big, p + 0.7853981633974483, p)          # atan(lo / hi) in [0, pi/4]
    a = jnp.where(y_big, 0.5 * jnp.pi - a, a)              # in [0, pi/2]
    return jnp.where(x < 0, jnp.pi - a, a)
