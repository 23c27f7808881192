"""The deposition kernel (docs/design.md §4.3-4.8): per step a fixed-size candidate set of faces around the aim point
(a window over the chart buckets, `Layout.n_slots` faces, not the mesh), gather, compute, scatter-add, in
chunks of steps so memory stays O(chunk * slots) however long the path is. Float32. The faces are gathered
as 16 columns (structure of arrays), not as (S, 16) rows, and each window row (consecutive sorted faces) is
gathered and scattered as one slice, not face by face: BENCHMARKS.md "Where the kernel's time goes".

The model's static part is the Layout's SprayModel (nozzle distance, V_R, the cone); its parameters are the
DeviceScene's SprayParams (traced: shotsim.model's formula), so new values reuse the compiled kernel and
everything is differentiable in them. At the default parameters the heightmaps are those of the fixed
constants of docs/design.md §4 bit for bit (scales of 1 multiply exactly; the zone rebound column is the one
prepared in float64: zone_rebound).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from shotsim.device import FACE_COLUMNS, REF_ZONE_BASE, REF_ZONE_COEF
from shotsim.geometry import atan2_sq, chart_coords
from shotsim.batching import STEP_CHUNK

ACCELERATOR_STEP_CHUNK = 4096   # steps per loop iteration on an accelerator (shotsim.model.STEP_CHUNK on a CPU)


def default_chunk() -> int:
    """Steps processed per loop iteration: CPU caches like small chunks, a GPU needs many in flight."""
    return STEP_CHUNK if jax.default_backend() == "cpu" else ACCELERATOR_STEP_CHUNK


def thickness_cm(alpha_deg, coeffs, smooth_cm: float = 0.0):
    """The reference deposit (cm) at alpha (deg): the cubic clipped at 0 (coeffs (4,) c3, c2, c1, c0: numbers or
    a traced SprayParams.thickness_coeffs), or with smooth_cm > 0 the softplus w ln(1 + exp(cubic / w)),
    w = smooth_cm (the differentiable objective's)."""
    c3, c2, c1, c0 = coeffs
    poly = ((c3 * alpha_deg + c2) * alpha_deg + c1) * alpha_deg + c0
    return smooth_cm * jax.nn.softplus(poly / smooth_cm) if smooth_cm > 0 else jnp.maximum(poly, 0.0)


def zone_rebound(dev):
    """(nf,) the zone term of each face's rebound for dev.params, rebound_base + rebound_zone zone_factor:
    at the default terms exactly the column prepared in float64 (dev.faces[:, 15]), with the formula's
    gradient; otherwise the formula in float32."""
    p = dev.params
    x = p.rebound_base + p.rebound_zone * dev.zone_factor
    at_ref = (p.rebound_base == np.float32(REF_ZONE_BASE)) & (p.rebound_zone == np.float32(REF_ZONE_COEF))
    return jnp.where(at_ref, dev.faces[:, 15] + (x - jax.lax.stop_gradient(x)), x)


def face_columns(dev) -> list:
    """The 16 face columns (FACE_COLUMNS order, each (nf,)) for dev.params: the packed geometry and the zone
    rebound of zone_rebound."""
    return list(dev.faces.T[:15]) + [zone_rebound(dev)]


def spread_coeffs(params):
    """(4,) the thickness polynomial in alpha of the spread footprint, t(alpha / s): c3 / s^3, c2 / s^2, c1 / s,
    c0 (the spread applied to the coefficients once per call rather than to alpha on every face: at s = 1 the
    same coefficients)."""
    c3, c2, c1, c0 = (params.thickness_coeffs[i] for i in range(4))
    s = params.spread
    return jnp.stack([c3 / (s * s * s), c2 / (s * s), c1 / s, c0])


def volume_scale(params):
    """() the factor on V / V_R of every step: efficiency / spread^2 (the spread widens the footprint by the
    spread, keeping its volume)."""
    return params.efficiency / (params.spread * params.spread)


def face_increments(faces, nozzle, axis, volume, model, params, smooth_cm: float = 0.0, layer=None):
    """Thickness increments (m) of faces from one step.

    faces: (S, 16) packed face rows (device.FACE_COLUMNS: 3 vertices, centroid, inward unit normal, zone
    rebound for params: face_columns); nozzle: (3,) m; axis: (3,) unit attack axis; volume: () m^3 sprayed in
    the step (its V / V_R not scaled: volume_scale is the caller's); params: SprayParams; smooth_cm (static):
    see thickness_cm; layer: (S,) m the layer already on the faces, or None. Returns (S,). The math is
    `column_increments` on the 16 columns.
    """
    return column_increments([faces[:, i] for i in range(len(FACE_COLUMNS))], nozzle, axis, volume, model, params,
                             smooth_cm, layer)


def column_increments(cols, nozzle, axis, volume, model, params, smooth_cm: float = 0.0, layer=None):
    """`face_increments` on face columns (structure of arrays): cols is 16 arrays of one shape (..., S)
    in device.FACE_COLUMNS order; nozzle, axis: (..., 3) m / unit, broadcast against the columns' leading
    dimensions (one step per row); volume: () or (..., 1) m^3; model: the static SprayModel (V_R, the cone);
    params: SprayParams (traced); layer: None, or (..., S) m the layer already on the faces (the rebound on
    concrete). Returns (..., S) m.

    Everything is elementwise on the columns: XLA turns it into one loop fusion over contiguous arrays
    (no small matmuls, no strided row reads; geometry.atan2_sq keeps each expensive op single-use). The
    projected-area ratio uses an exact identity
    instead of building the projected triangle: with w_i = q_i - N and c_i = w_i . z, the triangle
    q_i' = N + w_i h / c_i has area 0.5 h^2 |det(w_0, w_1, w_2)| / (c_0 c_1 c_2), and
    det(w_0, w_1, w_2) = 2 A_C (d . n), so A_S / A_C = h^2 |d . n| / (c_0 c_1 c_2) for any planar triangle.
    """
    f = dict(zip(FACE_COLUMNS, cols))
    nozzle, axis = jnp.asarray(nozzle), jnp.asarray(axis)
    nx_, ny_, nz_ = (nozzle[..., i, None] for i in range(3))
    zx, zy, zz = (axis[..., i, None] for i in range(3))
    dx, dy, dz = f["cx"] - nx_, f["cy"] - ny_, f["cz"] - nz_
    along = dx * zx + dy * zy + dz * zz
    cx, cy, cz = dy * zz - dz * zy, dz * zx - dx * zz, dx * zy - dy * zx
    alpha = jnp.degrees(atan2_sq(cx * cx + cy * cy + cz * cz, along))
    d_out = -(dx * f["nx"] + dy * f["ny"] + dz * f["nz"])   # d . n_out, > 0 when seen from the front
    dd = dx * dx + dy * dy + dz * dz
    beta = atan2_sq(dd - d_out * d_out, d_out)
    n_dot_z = nx_ * zx + ny_ * zy + nz_ * zz
    c0, c1, c2 = (f[f"q{i}x"] * zx + f[f"q{i}y"] * zy + f[f"q{i}z"] * zz - n_dot_z for i in range(3))  # depths
    ahead = (c0 > 1e-6) & (c1 > 1e-6) & (c2 > 1e-6) & (d_out > 0) & (alpha <= model.cone_half_angle_deg * params.spread)
    h = model.nozzle_distance
    ratio = h * h * d_out / jnp.where(ahead, c0 * c1 * c2, 1.0)
    rebound = jnp.clip(params.rebound_beta * (beta / (0.5 * jnp.pi)) ** 2 + f["rebound_zone"], 0.0, 1.0)
    if layer is not None:                  # on concrete: added to the rock's rebound, clipped again
        covered = 1.0 - jnp.exp(-jnp.maximum(layer, 0.0) / model.layer_scale_m)
        rebound = jnp.clip(rebound + params.rebound_concrete * covered, 0.0, 1.0)
    k = volume / model.reference_volume_m3
    dh = ratio * (0.01 * thickness_cm(alpha, spread_coeffs(params), smooth_cm)) * (1.0 - rebound) * k
    return jnp.where(ahead, dh, 0.0)


def window_rows(dev, lay, theta, y):
    """The window around chart point (theta, y) as its rows: first sorted face (R,) int32 of each row and its
    count of real faces (R,) int32 (0 for a row off the bucket grid); row k's candidates are faces
    start[k] .. start[k] + count[k] - 1, count[k] <= lay.row_slots[k]. The grid origins are dev's traced
    scalars; lay gives the static window shape (R = len(lay.row_half))."""
    ft = jnp.clip((theta - dev.chart_theta0) / dev.chart_dtheta, 0.0, dev.chart_n_theta - 1.001)
    k0 = jnp.floor(ft).astype(jnp.int32)
    s = dev.row_arc[k0] + (ft - k0) * (dev.row_arc[k0 + 1] - dev.row_arc[k0])
    i = jnp.floor((s - dev.bucket_s0) / lay.bucket_ds).astype(jnp.int32)
    j = jnp.floor((y - dev.bucket_y0) / lay.bucket_dy).astype(jnp.int32)
    # every row at once, the row offsets and half widths static arrays: one gather of R starts and one of R
    # ends (a loop over the rows traced ~40 operations per row into every program that deposits)
    half = np.asarray(lay.row_half, np.int32)
    row = i + (np.arange(half.shape[0], dtype=np.int32) - lay.row_reach)
    row_ok = (row >= 0) & (row < lay.n_tb) & (j + half >= 0) & (j - half < lay.n_yb)
    base = jnp.clip(row, 0, lay.n_tb - 1) * lay.n_yb
    start = dev.row_offsets[base + jnp.clip(j - half, 0, lay.n_yb - 1)]
    end = dev.row_offsets[base + jnp.clip(j + half, 0, lay.n_yb - 1) + 1]
    return start, jnp.where(row_ok, end - start, 0)


def candidate_slots(dev, lay, theta, y):
    """Sorted-face indices (S,) and validity (S,) of the window around chart point (theta, y): window_rows
    expanded into lay.n_slots slots (row k: lay.row_slots[k] of them)."""
    starts, counts = window_rows(dev, lay, theta, y)
    idx, ok = [], []
    for k, slots in enumerate(lay.row_slots):
        cand = starts[k] + jnp.arange(slots, dtype=jnp.int32)
        idx.append(cand)
        ok.append(jnp.arange(slots) < counts[k])
    idx = jnp.concatenate(idx)
    ok = jnp.concatenate(ok)
    return jnp.where(ok, idx, 0), ok


def row_groups(lay) -> dict:
    """Window rows grouped by their slot count: {slots: (row, ...)} (static)."""
    groups = {}
    for r, w in enumerate(lay.row_slots):
        groups.setdefault(w, []).append(r)
    return {w: tuple(rows) for w, rows in groups.items()}


def row_slices(columns, starts, counts, width: int, nf: int):
    """Gather rows of `width` consecutive faces: columns (C, nf); starts, counts (chunk, r). Returns the
    columns' slices, C arrays (chunk, r, width), the slice starts (chunk, r) (clamped to nf - width so a
    slice stays inside the array) and the mask (chunk, r, width) of the slots that are real candidates."""
    first = jnp.minimum(starts, nf - width)
    shift = (starts - first)[..., None]
    slot = jnp.arange(width)
    mask = (slot >= shift) & (slot < shift + counts[..., None])
    take = jax.vmap(jax.vmap(lambda c, s0: jax.lax.dynamic_slice(c, (s0,), (width,)), (None, 0)), (None, 0))
    return [take(c, first) for c in columns], first, mask


def _chunked(chunk, tcp, axis, volume, *rest):
    """Pad the step axis to a multiple of chunk (padding steps repeat the last step with volume 0) and
    reshape every array to (n_chunks, chunk, ...)."""
    pad = -(-tcp.shape[0] // chunk) * chunk - tcp.shape[0]

    def edge(a):
        return jnp.concatenate([a, jnp.broadcast_to(a[-1:], (pad,) + a.shape[1:])]) if pad else a

    vol = jnp.pad(volume, ((0, pad),) + ((0, 0),) * (volume.ndim - 1))
    arrays = (edge(tcp), edge(axis), vol) + tuple(map(edge, rest))
    return [x.reshape((-1, chunk) + x.shape[1:]) for x in arrays]


def deposit_steps(dev, lay, tcp, axis, volumes, owner=None, n_sets: int = 1, *, chunk: int | None = None,
                  n_valid=None, smooth_cm: float = 0.0, remat: bool = False, layer0=None):
    """Heightmaps (n_sets, n_phases, nf) m in sorted face order from a flat list of steps: the one culled deposit,
    with the spray parameters dev.params.

    tcp: (N, 3) m; axis: (N, 3) unit; volumes: (N,) or (N, n_phases) m^3 (0 for padding): n_phases volume
    columns share one pass (the deposit is linear in the volume: the geometry of a step is computed once at V_R
    and scaled by each V / V_R; pump phases in the objective); owner: (N,) int set index of each step (default
    all 0), so steps of several sets concatenate and a batch costs its real steps, not n_sets * max(T).
    n_valid: optional traced count of leading real steps; then only ceil(n_valid / chunk) chunks run (a
    while loop: padding costs nothing, one compilation serves any fill, but it is not reverse-mode
    differentiable; without it a scan runs every chunk). smooth_cm: see thickness_cm. remat: recompute
    each chunk under reverse mode (jax.checkpoint: memory O(chunk x slots), not O(N x slots)). layer0: None, or
    (nf,) m (sorted order) the layer already on the wall before these steps: its faces get the rebound on
    concrete (SprayParams.rebound_concrete; the steps of one call do not see each other's deposit)."""
    chunk = chunk or default_chunk()
    vols = volumes.reshape(volumes.shape[0], -1)
    n_phases, nf, m = vols.shape[1], lay.n_faces, lay.model
    owner = jnp.zeros(tcp.shape[0], jnp.int32) if owner is None else owner
    xs = _chunked(chunk, tcp, axis, (vols / m.reference_volume_m3) * volume_scale(dev.params), owner)

    columns = face_columns(dev)            # 16 columns (nf,): each gathers into contiguous row slices
    if layer0 is not None:
        columns.append(jnp.asarray(layer0, columns[0].dtype))
    groups = row_groups(lay)
    dnums = jax.lax.ScatterDimensionNumbers(update_window_dims=(1,), inserted_window_dims=(),
                                            scatter_dims_to_operand_dims=(0,))

    def body(h, x):
        p, a, k, o = x
        theta, y = chart_coords(dev, lay, p)
        starts, counts = jax.vmap(lambda t, yy: window_rows(dev, lay, t, yy))(theta, y)   # (chunk, R)
        nozzle, axes = (p - m.nozzle_distance * a)[:, None, :], a[:, None, :]
        for w, rows in groups.items():
            cols, first, mask = row_slices(columns, starts[:, rows], counts[:, rows], w, nf)
            dh = column_increments(cols[:16], nozzle, axes, m.reference_volume_m3, m, dev.params, smooth_cm,
                                   cols[16] if layer0 is not None else None)                    # (chunk, r, w)
            inc = jnp.where(mask, dh, 0.0)[:, None] * k[:, :, None, None]              # (chunk, n_phases, r, w)
            base = ((o[:, None] * n_phases + jnp.arange(n_phases))[:, :, None] * nf
                    + first[:, None, :]).reshape(-1, 1)
            h = jax.lax.scatter_add(h, base, inc.reshape(-1, w), dnums,
                                    mode=jax.lax.GatherScatterMode.FILL_OR_DROP)
        return h, None

    body = jax.checkpoint(body) if remat else body
    h0 = jnp.zeros(n_sets * n_phases * nf, jnp.result_type(tcp.dtype, vols.dtype))
    if n_valid is None:
        h, _ = jax.lax.scan(body, h0, xs)
    else:
        n_chunks = jnp.minimum((n_valid + chunk - 1) // chunk, xs[0].shape[0])
        h = jax.lax.fori_loop(0, n_chunks, lambda i, h: body(h, [x[i] for x in xs])[0], h0)
    return h.reshape(n_sets, n_phases, nf)


def deposit(dev, lay, tcp, axis, volume, *, chunk: int | None = None, layer0=None):
    """Heightmap (nf,) m in sorted face order from steps tcp (T, 3), axis (T, 3), volume (T,) m^3
    (a masked step has volume 0); layer0: see deposit_steps."""
    return deposit_steps(dev, lay, tcp, axis, volume, chunk=chunk, layer0=layer0)[0, 0]


def deposit_dense(dev, lay, tcp, axis, volume, *, chunk: int = 4):
    """Same heightmap, every face at every step (the kernel without culling; for benchmarks/tests)."""
    m = lay.model
    faces = jnp.stack(face_columns(dev), axis=1)
    volume = volume * volume_scale(dev.params)

    def one(p, a, v):
        return face_increments(faces, p - m.nozzle_distance * a, a, v, m, dev.params)

    def body(h, x):
        return h + jnp.sum(jax.vmap(one)(*x), axis=0), None

    h, _ = jax.lax.scan(body, jnp.zeros(lay.n_faces, jnp.float32), tuple(_chunked(chunk, tcp, axis, volume)))
    return h
