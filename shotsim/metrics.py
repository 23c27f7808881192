"""Section metrics (docs/design.md §6), jnp so they vmap over a batch of heightmaps.

Section bounds: smallest and largest y of faces that received concrete. Section faces: between the bounds
and above ground level. Over them (face-count weighting, as the report): mean, population std,
normalised std, max, coverage (share with thickness > 0); for the centred 1/3 and 2/3 and the whole.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from shotsim.model import GROUND_TOL_M, PROFILE_BAND_M, PROFILE_BIN_M

PARTS = (("1/3", "_1_3", 1.0 / 3.0), ("2/3", "_2_3", 2.0 / 3.0), ("3/3", "", 1.0))
METRIC_NAMES = ("mean_cm", "std_cm", "nstd", "max_cm", "coverage")


def section_bounds(h, face_y):
    got = h > 0
    return jnp.min(jnp.where(got, face_y, jnp.inf)), jnp.max(jnp.where(got, face_y, -jnp.inf))


def section_metrics(h, face_y, face_z, ground_z):
    """h (nf,) m with face centroid y, z (nf,) -> flat dict of scalars under docs/design.md §11 names (the Parquet
    columns): the five metrics per part (cm), section_y_lo_m, section_y_hi_m, section_width_m."""
    y_lo, y_hi = section_bounds(h, face_y)
    mid = 0.5 * (y_lo + y_hi)
    width = y_hi - y_lo
    above = face_z > ground_z + GROUND_TOL_M
    out = {"section_y_lo_m": y_lo, "section_y_hi_m": y_hi, "section_width_m": width}
    for _, suffix, frac in PARTS:
        m = above & (jnp.abs(face_y - mid) <= 0.5 * frac * width + 1e-6)
        n = jnp.sum(m)
        mean = jnp.sum(jnp.where(m, h, 0.0)) / n
        var = jnp.sum(jnp.where(m, (h - mean) ** 2, 0.0)) / n
        std = jnp.sqrt(var)
        out["mean_cm" + suffix] = 100.0 * mean
        out["std_cm" + suffix] = 100.0 * std
        out["nstd" + suffix] = std / mean
        out["max_cm" + suffix] = 100.0 * jnp.max(jnp.where(m, h, 0.0))
        out["coverage" + suffix] = jnp.sum(m & (h > 0)) / n
    return out


def part_bounds(y_lo, y_hi):
    """{"1/3": (lo, hi), "2/3": ..., "3/3": ...} in m (host floats)."""
    mid, width = 0.5 * (y_lo + y_hi), y_hi - y_lo
    return {name: (mid - 0.5 * frac * width, mid + 0.5 * frac * width) for name, _, frac in PARTS}


def nested(flat: dict) -> dict:
    """Flat metric dict -> {"1/3": {...}, "2/3": {...}, "3/3": {...}} of Python floats."""
    return {name: {m: float(flat[m + suffix]) for m in METRIC_NAMES} for name, suffix, _ in PARTS}


def thickness_profile(scene, h, y_mid, *, band=PROFILE_BAND_M, bin_m=PROFILE_BIN_M):
    """Thickness along the section middle line (numpy, host): faces within `band` of y = y_mid and above
    ground, binned by arc length along the cross-section. The band widens to 0.6 of the typical face spacing
    on a coarse mesh, so a row of centroids is always inside. Returns (arc_m (n,), thickness_m (n,))."""
    cen = scene.face_centroids
    band = max(band, 0.6 * float(np.sqrt(2.0 * np.median(scene.face_areas))))
    theta, y, r = scene.to_chart(cen)
    sel = (np.abs(y - y_mid) <= band) & (cen[:, 2] > scene.ground_z + GROUND_TOL_M)
    if not sel.any():
        return np.zeros(0), np.zeros(0)
    # arc length of the wall along the chart column nearest y_mid
    j = int(np.clip(round((y_mid - scene.chart_y0) / scene.chart_dy), 0, scene.chart_r.shape[1] - 1))
    th_grid = scene.chart_theta0 + scene.chart_dtheta * np.arange(scene.chart_r.shape[0])
    r_col = np.nan_to_num(scene.chart_r[:, j].astype(np.float64), nan=0.0)
    pts = scene.chart_point(th_grid, np.full_like(th_grid, y_mid), r_col)
    s_grid = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    s = np.interp(theta[sel], th_grid, s_grid)
    s = s - s.min()
    bins = np.floor(s / bin_m).astype(int)
    n = np.bincount(bins)
    tot = np.bincount(bins, weights=h[sel])
    keep = n > 0
    arc = (np.arange(len(n)) + 0.5) * bin_m
    return arc[keep], tot[keep] / n[keep]


def post_shotcrete_vertices(vertices, faces, vertex_normals_in, h):
    """Post-shotcrete mesh vertices (docs/design.md §4.9, numpy): each vertex moves along its inward normal by the
    mean thickness of its faces. vertices (nv, 3) m, faces (nf, 3), h (nf,) m -> (nv, 3) m, and the
    per-vertex thickness (nv,) m."""
    nv = len(vertices)
    tot = np.bincount(faces.ravel(), weights=np.repeat(h, 3), minlength=nv)
    cnt = np.bincount(faces.ravel(), minlength=nv)
    t = tot / np.maximum(cnt, 1)
    return vertices + vertex_normals_in * t[:, None], t
