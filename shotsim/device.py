"""Device-side scene: the static model / dynamic data split for the kernels.

`prepare(scene, model, params)` turns a host `Scene` into
- `DeviceScene`: a pytree of jnp arrays (the traced leaves): the surface chart and the faces sorted by
  chart bucket, with the bucket offsets of a CSR layout, the scene's scalars (chart origin and steps,
  bucket origin, ground height) as 0-d float32 arrays, and the spray parameters (shotsim.model.SprayParams:
  a new value is new data, not a new compilation);
- `Layout`: hashable static facts used at trace time: grid sizes, window row widths and slot counts, each
  rounded up to a SIZE CLASS, so that a new mesh of similar size reuses a compiled kernel, and the static
  SprayModel. Host code reads the scene's values from the Scene (float64), not from here.

Faces are sorted by bucket (row = theta bucket, column = y bucket) so that the candidate faces of one
window row are one contiguous range of the sorted arrays. Heightmaps are kept in sorted order inside the
kernel and permuted back to mesh order at the edge (`to_mesh_order`).

Size classes: the face arrays are padded to `face_class(nf)` rows, the bucket grid to multiples of
`BUCKET_MULTIPLE`, the chart's axes to multiples of `CHART_THETA_MULTIPLE` / `CHART_Y_MULTIPLE`, each window
row's slot count to a multiple of `SLOT_MULTIPLE`. Padded faces sit after the last real one: no bucket
range holds them (never a candidate), their packed rows are 0 (no deposit, even in the dense kernel) and
their centroid height is PAD_FACE_Z (below any ground: no section metric counts them); `to_mesh_order`
drops them. Padded buckets are empty, padded chart rows and columns invalid (the chart lookup clamps to the
real ones). The window's reach is sized with the arc scale rounded down to 1/64, so similar meshes share it.

The candidate window (radius SprayModel.candidate_radius_m, derived from the nozzle distance and the cone) holds
a step's whole footprint where the wall lies at most SprayModel.max_relief_m deeper than the aim point within
it; `prepare` measures the scene's relief on its chart and refuses (SceneError) a scene or model whose
footprint the window would clip.
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from shotsim.model import BUCKET_SIZE_M, DEFAULT_MODEL, DEFAULT_PARAMS, GROUND_TOL_M, SprayModel, SprayParams
from shotsim.scene import Scene, SceneError


FACE_COLUMNS = ("q0x", "q0y", "q0z", "q1x", "q1y", "q1z", "q2x", "q2y", "q2z", "cx", "cy", "cz",
                "nx", "ny", "nz", "rebound_zone")
FACE_MULTIPLE = 1024        # face count classes: a geometric ladder (ratio 2^(1/8)) rounded to this
BUCKET_MULTIPLE = 8         # bucket grid rows / columns
CHART_Y_MULTIPLE = 16       # chart samples along y
CHART_THETA_MULTIPLE = 16   # chart samples along theta
SLOT_MULTIPLE = 4           # candidate slots per window row (default tunnel: 453 exact -> 500 slots)
PAD_FACE_Z = -1.0e9         # centroid z of a padded face, m: below any ground_z
SCALARS = ("chart_theta0", "chart_dtheta", "chart_y0", "chart_dy", "chart_n_theta", "chart_n_y", "chart_split",
           "bucket_s0", "bucket_y0", "ground_z")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class DeviceScene:
    """chart_r, chart_valid: (n_theta, n_y) float32 (NaN replaced by 0; valid is 1/0; both axes padded, the
    padding invalid). chart_normal_in: (n_theta, n_y, 3) float32. axis_xz: (2,) float32.
    faces: (nf, 16) float32 packed rows, one gather per face (FACE_COLUMNS): the 3 vertices (m), the
    centroid (m), the inward unit normal, and the zone rebound at the default rebound terms, REF_ZONE_BASE +
    REF_ZONE_COEF zone_factor (in float64). zone_factor: (nf,) float32, (0.5 n_in.[0,0,-1] + 0.5)^2 (the zone
    rebound of other parameters: shotsim.kernel.zone_rebound). face_y, face_z, face_theta: (nf,) centroid chart
    coordinates. All face arrays in sorted order, nf the padded count (Layout.n_faces); the first n_mesh_faces
    are the mesh's.
    row_arc: (n_theta,) arc length (m) along the mean cross-section at each chart theta: bucket rows are
    uniform in it (padded rows repeat the last). row_offsets: (n_tb * n_yb + 1,) int32 CSR offsets of
    buckets (row-major).
    sorted_to_mesh: (nf,) int32, mesh face index of each sorted face (padded faces: n_mesh_faces + k, off
    the mesh). n_mesh_faces: () int32.
    Scalars, () float32: chart grid theta_k = chart_theta0 + k chart_dtheta (rad), y_j = chart_y0 + j chart_dy
    (m), chart_n_theta and chart_n_y the real sample counts; chart_split () int32 the first chart index with
    theta >= pi/2 (the crown; clipped to 1..n_theta-1); bucket origin bucket_s0 (arc, m), bucket_y0 (m); ground_z (m).
    params: the spray parameters (SprayParams; `with_params` gives the same scene with others).
    """

    chart_r: jax.Array
    chart_normal_in: jax.Array
    chart_valid: jax.Array
    axis_xz: jax.Array
    faces: jax.Array
    zone_factor: jax.Array
    face_y: jax.Array
    face_z: jax.Array
    face_theta: jax.Array
    row_arc: jax.Array
    row_offsets: jax.Array
    sorted_to_mesh: jax.Array
    n_mesh_faces: jax.Array
    chart_theta0: jax.Array
    chart_dtheta: jax.Array
    chart_y0: jax.Array
    chart_dy: jax.Array
    chart_n_theta: jax.Array
    chart_n_y: jax.Array
    chart_split: jax.Array
    bucket_s0: jax.Array
    bucket_y0: jax.Array
    ground_z: jax.Array
    params: SprayParams

    def with_params(self, params: SprayParams) -> "DeviceScene":
        """The same scene with other spray parameters (host values, device_params, or tracers under grad: the
        same pytree structure, so no new compilation)."""
        return dataclasses.replace(self, params=params)


@dataclasses.dataclass(frozen=True)
class Layout:
    """Static (hashable) facts of a prepared scene, rounded to size classes.

    Chart grid shape chart_shape (n_theta, n_y), both padded (the real counts are DeviceScene's). Buckets:
    row i covers arc [bucket_s0 + i bucket_ds, ...) of row_arc, y bucket j covers [bucket_y0 + j bucket_dy,
    ...); grid (n_tb, n_yb) padded. Window: rows i_aim + k for k in -row_reach..row_reach; row k spans y
    buckets j_aim - row_half[k] .. j_aim + row_half[k] and holds at most row_slots[k] faces. n_faces: the
    padded face count. model: the static SprayModel the window is sized for.
    """

    chart_shape: tuple
    bucket_ds: float
    bucket_dy: float
    n_tb: int
    n_yb: int
    row_half: tuple
    row_slots: tuple
    n_faces: int
    model: SprayModel

    @property
    def row_reach(self) -> int:
        return (len(self.row_half) - 1) // 2

    @property
    def n_slots(self) -> int:
        return int(sum(self.row_slots))


REF_ZONE_BASE = DEFAULT_PARAMS.rebound_base       # the rebound terms faces[:, 15] is computed with
REF_ZONE_COEF = DEFAULT_PARAMS.rebound_zone


def device_params(params: SprayParams) -> SprayParams:
    """params as float32 device arrays (the kernels' precision; one transfer)."""
    return jax.tree_util.tree_map(lambda x: jax.device_put(np.asarray(x, np.float32)), params)


def face_class(n: int) -> int:
    """The padded face count of a mesh of n faces: the smallest FACE_MULTIPLE multiple of a 2^(1/8)
    ladder >= n (at most ~9 % padding above 12k faces)."""
    n = max(int(n), 1)
    k = max(math.ceil(8 * math.log2(max(n / FACE_MULTIPLE, 1.0)) - 1e-9), 0)
    while True:
        size = int(math.ceil(FACE_MULTIPLE * 2 ** (k / 8) / FACE_MULTIPLE) * FACE_MULTIPLE)
        if size >= n:
            return size
        k += 1


def _round_up(n: int, multiple: int) -> int:
    return -(-int(n) // multiple) * multiple


def _arc_rows(scene: Scene, theta_c, valid):
    """Bucket rows are uniform in arc length along the mean cross-section (not in theta, whose arc per
    radian changes with the distance from the axis). Returns row_arc (n_theta,) m at each chart theta, the
    worst ratio r / r_mean on the wall (<= 1: a face's true arc distance is at least its table distance
    times it, rounded down to a 1/64 step) and s_c (nf,) the faces' arc coordinate."""
    r = scene.chart_r
    n_t = r.shape[0]
    r_mean = np.nanmedian(np.where(valid, r, np.nan), axis=1)
    r_mean = np.where(np.isfinite(r_mean), r_mean, np.nanmedian(r[valid]))
    row_arc = np.concatenate([[0.0], np.cumsum(0.5 * (r_mean[1:] + r_mean[:-1]) * scene.chart_dtheta)])
    ratio = np.where(valid, r / r_mean[:, None], np.inf)
    arc_scale = float(min(np.min(ratio), 1.0))
    # rounded down on a 1/64 ladder (a wider window, never a narrower one): similar meshes share the reach
    arc_scale = math.floor(arc_scale * 64) / 64 or arc_scale
    s_c = np.interp(theta_c, scene.chart_theta0 + scene.chart_dtheta * np.arange(n_t), row_arc)
    return row_arc, arc_scale, s_c


def _window(grid_counts, reach: int, arc_per_row: float, candidate_radius: float, bucket_size: float):
    """Window rows k = -reach..reach: a face within candidate_radius of the aim lies in a row whose nearest
    edge is at most that far away; its y half-width follows the circle. grid_counts (n_tb, n_yb) faces per
    bucket. Returns (row_half, row_slots) tuples, the slots rounded up to SLOT_MULTIPLE."""
    n_tb, n_yb = grid_counts.shape
    csum = np.concatenate([np.zeros((n_tb, 1), np.int64), np.cumsum(grid_counts, axis=1)], axis=1)
    row_half, row_slots = [], []
    for k in range(-reach, reach + 1):
        gap = max(abs(k) - 1, 0) * arc_per_row
        half_w = math.sqrt(max(candidate_radius ** 2 - gap ** 2, 0.0))
        w = int(math.ceil(half_w / bucket_size))
        lo = np.clip(np.arange(n_yb) - w, 0, n_yb)
        hi = np.clip(np.arange(n_yb) + w + 1, 0, n_yb)
        span = csum[:, hi] - csum[:, lo]
        row_half.append(w)
        row_slots.append(_round_up(max(int(span.max()), 1), SLOT_MULTIPLE))
    return tuple(row_half), tuple(row_slots)


def _pad_rows(a, n: int, fill):
    """a (m, ...) -> (n, ...) with rows m.. set to fill."""
    out = np.full((n,) + a.shape[1:], fill, a.dtype)
    out[:a.shape[0]] = a
    return out


RELIEF_STRIDE_M = 0.05       # the chart sampling (m) of the relief check


def relief_m(scene: Scene, radius: float, *, stride_m: float = RELIEF_STRIDE_M) -> float:
    """How much deeper (m, along an aim point's attack axis, the wall's inward normal there) the wall lies than an
    aim point at a point within `radius` (chart distance) of it, at most over the wall above ground: the relief a
    footprint meets (0 or less on a plane or a concave wall). Numpy, sampled: aim points and offsets on the
    chart every ~stride_m along the 8 directions of its axes and diagonals (computed once per scene object)."""
    known = scene.derived.setdefault("relief_m", {})           # {(radius, stride): relief_m}
    if (radius, stride_m) not in known:
        known[radius, stride_m] = _relief(scene, radius, stride_m)
    return known[radius, stride_m]


def _relief(scene: Scene, radius: float, stride_m: float) -> float:
    sampled = _relief_samples(scene, stride_m)
    return 0.0 if sampled is None else deepest_within(*sampled, radius)


def _relief_samples(scene: Scene, stride_m: float):
    """The chart every ~stride_m: (P (m, n, 3) world points m, N (m, n, 3) inward normals, ok (m, n) bool on the
    wall above ground, dt, dy: m per sample along each axis), or None when no chart point is on the wall."""
    r = scene.chart_r.astype(np.float64)
    theta = scene.chart_theta0 + scene.chart_dtheta * np.arange(r.shape[0])
    y = scene.chart_y0 + scene.chart_dy * np.arange(r.shape[1])
    z = scene.axis_xz[1] + r * np.sin(theta)[:, None]                            # chart_point's z, NaN off the wall
    ok = np.isfinite(r) & (np.nan_to_num(z, nan=-np.inf) > scene.ground_z + GROUND_TOL_M)
    if not ok.any():
        return None
    r_mean = float(np.median(r[ok]))
    step_t = max(int(round(stride_m / (r_mean * scene.chart_dtheta))), 1)
    step_y = max(int(round(stride_m / scene.chart_dy)), 1)
    P = scene.chart_point(theta[::step_t, None], y[None, ::step_y], r[::step_t, ::step_y])   # the samples only
    return (P, scene.chart_normal_in[::step_t, ::step_y], ok[::step_t, ::step_y],
            step_t * r_mean * scene.chart_dtheta, step_y * scene.chart_dy)


def deepest_within(P, N, ok, dt: float, dy: float, radius: float) -> float:
    """How much deeper (m, along N at the aim point) than an aim point P[i, j] a wall point P[i', j'] within
    `radius` (m, over the sample spacing dt, dy along the 8 directions of the axes and diagonals) lies, at
    most over the samples with ok; 0 where no pair is ok. P, N (m, n, 3); ok (m, n) bool."""
    deepest = -np.inf
    for a, b in ((1, 0), (0, 1), (1, 1), (1, -1), (-1, 0), (0, -1), (-1, -1), (-1, 1)):
        k = 1
        while (k * a * dt) ** 2 + (k * b * dy) ** 2 <= radius ** 2:
            i, j = k * a, k * b
            src = (slice(max(i, 0), P.shape[0] + min(i, 0)), slice(max(j, 0), P.shape[1] + min(j, 0)))
            dst = (slice(max(-i, 0), P.shape[0] + min(-i, 0)), slice(max(-j, 0), P.shape[1] + min(-j, 0)))
            depth = np.einsum("ijk,ijk->ij", P[dst] - P[src], N[dst])          # aim at dst, wall point at src
            both = ok[dst] & ok[src]
            if both.any():
                deepest = max(deepest, float(np.max(depth[both])))
            k += 1
    return deepest if np.isfinite(deepest) else 0.0


def check_footprint(scene: Scene, model: SprayModel, radius: float) -> None:
    """SceneError (one line) when the candidate window (radius m) would clip a step's footprint on this scene:
    the wall lies deeper than radius / tan(cone x max_spread) - nozzle_distance behind an aim point within it
    (relief_m)."""
    allowed = radius / math.tan(math.radians(model.cone_angle_max_deg)) - model.nozzle_distance
    depth = relief_m(scene, radius)
    if depth > allowed:
        raise SceneError(f"{scene.name}: the wall lies up to {depth:.3f} m deeper than an aim point within "
                         f"{radius:.3f} m of it, more than the {allowed:.3f} m the candidate window covers at "
                         f"nozzle distance {model.nozzle_distance:g} m and cone {model.cone_angle_max_deg:g} deg: "
                         "the kernel would clip the spray footprint (a smoother mesh, or a model with a wider cone)")


def prepare(scene: Scene, model: SprayModel = DEFAULT_MODEL, params: SprayParams = DEFAULT_PARAMS, *,
            candidate_radius: float | None = None, bucket_size: float = BUCKET_SIZE_M) -> tuple[DeviceScene, Layout]:
    """Sort faces into chart buckets, size the candidate window (radius candidate_radius, default the model's
    candidate_radius_m) and pad to the size class (numpy, once per scene). SceneError when the scene has no
    wall or its relief would have the window clip a footprint (check_footprint); ModelError for a bad model or
    params."""
    model.check()
    params.check(model)
    candidate_radius = model.candidate_radius_m if candidate_radius is None else float(candidate_radius)
    check_footprint(scene, model, candidate_radius)
    tri = scene.triangles
    nf = tri.shape[0]
    cen = tri.mean(axis=1)
    theta_c, y_c, _ = scene.to_chart(cen)
    r = scene.chart_r
    valid = np.isfinite(r)
    if not valid.any():
        raise SceneError("scene chart has no wall samples")
    n_t, n_y = r.shape
    row_arc, arc_scale, s_c = _arc_rows(scene, theta_c, valid)
    s_b0 = float(s_c.min()) - 1e-6
    y_b0 = float(y_c.min()) - 1e-6
    n_tb = int(math.floor((s_c.max() - s_b0) / bucket_size)) + 1
    n_yb = int(math.floor((y_c.max() - y_b0) / bucket_size)) + 1
    bi = np.clip(((s_c - s_b0) / bucket_size).astype(np.int64), 0, n_tb - 1)
    bj = np.clip(((y_c - y_b0) / bucket_size).astype(np.int64), 0, n_yb - 1)
    n_tb, n_yb = _round_up(n_tb, BUCKET_MULTIPLE), _round_up(n_yb, BUCKET_MULTIPLE)   # padded buckets: empty
    key = bi * n_yb + bj
    order = np.argsort(key, kind="stable")
    counts = np.bincount(key, minlength=n_tb * n_yb)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    reach = int(math.ceil(candidate_radius / (bucket_size * arc_scale)))
    row_half, row_slots = _window(counts.reshape(n_tb, n_yb), reach, bucket_size * arc_scale, candidate_radius,
                                  bucket_size)

    nf_pad, last = face_class(nf), order[-1]
    nt_pad, ny_pad = _round_up(n_t, CHART_THETA_MULTIPLE), _round_up(n_y, CHART_Y_MULTIPLE)
    n_in = scene.face_normals_in
    zone_factor = (0.5 * (-n_in[:, 2]) + 0.5) ** 2
    zone = float(REF_ZONE_BASE) + float(REF_ZONE_COEF) * zone_factor
    packed = np.concatenate([tri.reshape(-1, 9), cen, n_in, zone[:, None]], axis=1)[order]
    pad_cols = lambda a: _pad_rows(np.concatenate([a, np.zeros((n_t, ny_pad - n_y) + a.shape[2:], a.dtype)],
                                                  axis=1), nt_pad, 0)
    f32 = lambda a: jax.device_put(np.asarray(a, np.float32))      # device_put: no per-shape 'stage' compile
    split = int(np.clip(np.searchsorted(scene.chart_theta0 + scene.chart_dtheta * np.arange(n_t), np.pi / 2),
                        1, n_t - 1))
    scalars = dict(chart_theta0=float(scene.chart_theta0), chart_dtheta=float(scene.chart_dtheta),
                   chart_y0=float(scene.chart_y0), chart_dy=float(scene.chart_dy), bucket_s0=s_b0, bucket_y0=y_b0,
                   ground_z=float(scene.ground_z))
    dev = DeviceScene(
        chart_r=f32(pad_cols(np.where(valid, r, 0.0))),
        chart_normal_in=f32(pad_cols(np.where(valid[..., None], scene.chart_normal_in, 0.0))),
        chart_valid=f32(pad_cols(valid.astype(np.float32))),
        axis_xz=f32(scene.axis_xz),
        faces=f32(_pad_rows(packed, nf_pad, 0.0)),
        zone_factor=f32(_pad_rows(zone_factor[order], nf_pad, 0.0)),
        face_y=f32(_pad_rows(y_c[order], nf_pad, y_c[last])),
        face_z=f32(_pad_rows(cen[order, 2], nf_pad, PAD_FACE_Z)),
        face_theta=f32(_pad_rows(theta_c[order], nf_pad, theta_c[last])),
        row_arc=f32(_pad_rows(row_arc, nt_pad, row_arc[-1])),
        row_offsets=jax.device_put(offsets),
        sorted_to_mesh=jax.device_put(np.concatenate([order, np.arange(nf, nf_pad)]).astype(np.int32)),
        n_mesh_faces=jax.device_put(np.int32(nf)), chart_n_theta=f32(n_t), chart_n_y=f32(n_y),
        chart_split=jax.device_put(np.int32(split)), params=device_params(params),
        **{k: f32(v) for k, v in scalars.items()},
    )
    layout = Layout(chart_shape=(int(nt_pad), int(ny_pad)), bucket_ds=float(bucket_size),
                    bucket_dy=float(bucket_size), n_tb=n_tb, n_yb=n_yb, row_half=row_half, row_slots=row_slots,
                    n_faces=nf_pad, model=model)
    return dev, layout


def to_mesh_order(dev: DeviceScene, h_sorted):
    """(..., nf) values in sorted order -> (..., n_mesh_faces) in mesh face order (padded faces dropped).
    Host side (eager): it reads the concrete face count."""
    n = int(dev.n_mesh_faces)
    h = jnp.asarray(h_sorted)[..., :n]
    return jnp.zeros_like(h).at[..., dev.sorted_to_mesh[:n]].set(h)


def to_mesh_order_host(dev: DeviceScene, h_sorted) -> np.ndarray:
    """to_mesh_order in numpy (no eager jax ops to compile): the same values, in jax's dtype of h_sorted."""
    h = np.asarray(h_sorted)
    n = int(dev.n_mesh_faces)
    h = h[..., :n].astype(jax.dtypes.canonicalize_dtype(h.dtype), copy=False)
    out = np.zeros_like(h)
    out[..., np.asarray(dev.sorted_to_mesh)[:n]] = h
    return out


def to_sorted_order(dev: DeviceScene, values_mesh, fill=0.0):
    """(n_mesh_faces, ...) numpy values in mesh face order -> (nf, ...) in sorted order, padded faces
    `fill` (the inverse of to_mesh_order, numpy, host side)."""
    v = np.asarray(values_mesh)
    n = int(dev.n_mesh_faces)
    return _pad_rows(v[np.asarray(dev.sorted_to_mesh)[:n]], int(dev.sorted_to_mesh.shape[0]), fill)
