"""The layer from two scans: the thickness of sprayed concrete per face of the rock mesh (`shotsim measure`;
docs/measure.md).

1. the before-mesh: the rock as a near-uniform tunnel mesh, from the before scan by `planner.scan.mesh_points`
   (the `mesh prepare` pipeline; a profile scan is interpolated between its profiles there) or given; its faces
   that the scan did not see (bridged holes, faces between profiles) are marked interpolated;
2. per face, the after-points in a cylinder around its inward normal ray: within `radius_m` of the ray and from
   `back_m` behind the face to `ahead_m` in front of it (M3C2's idea). Candidate faces of each after-point:
   its nearest face centroids (the k-d tree of the centroids), so no point is compared with every face;
3. the thickness: the trimmed mean (TRIM of each tail) of the points' distances t along the normal, robust to
   dust and to the edge of the layer; its standard error s_w / ((1 - 2 TRIM) sqrt(n)) with s_w the
   winsorized standard deviation (Tukey and McLaughlin); fewer than `min_points` points: unmeasured (NaN),
   never 0. `method="m3c2"` uses py4dgeo's M3C2 instead (the before-points, not the mesh, on the other side);
4. flags: MEASURED, INTERPOLATED (the rock there was interpolated: the thickness is computed as usual, or, with
   no after-point, filled from the neighbouring faces by a membrane over the face adjacency; when the after
   scan is a profile scan, every face without after-points between its profiles is filled so) or UNMEASURED;
5. registration check: on the reference region (faces not sprayed: by default the floor and the wall up to
   `reference_below_m` above the floor top; or a chainage window) the thickness must be about 0: its median
   and spread (1.4826 x the median absolute deviation) over the measured faces; either beyond
   `registration_limit_mm`: MeasureError.
"""
from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from shotsim.errors import InputError
from shotsim.goal import judged_wall

MEASURED, INTERPOLATED, UNMEASURED = 0, 1, 2
FLAG_NAMES = ("measured", "interpolated", "unmeasured")
TRIM = 0.2                  # trimmed share of each tail of a face's distances
MIN_OVERLAP = 0.05          # fewer faces than this share with any after-point in their cylinder: no overlap
CHUNK = 400_000             # after-points per candidate-search chunk
MAX_CANDIDATES = 24         # nearest centroids tried per after-point at most ...
CANDIDATES_PER_FACE = 1.6   # ... else this x the faces a cylinder covers (pi r² / face area), plus 2
CLASSES_CM = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 15.0)     # thickness class edges, cm (below 0 and above the last too)
SPRAYED_MIN_M = 0.005       # a 0.1 m slice along y with a mean layer above this is part of the sprayed length
SLICE_M = 0.1
RAY_BACK_M = 0.3            # thickness_between casts its rays from this far behind the face


class MeasureError(InputError):
    """Scans that cannot be measured (one line: what is wrong and what to do)."""


@dataclasses.dataclass(frozen=True)
class MeasureSpec:
    """How the layer is measured (module docstring); every field is a `shotsim measure` flag."""
    radius_m: float = dataclasses.field(default=0.03, metadata={
        "help": "radius of the cylinder around each face's normal ray, m"})
    back_m: float = dataclasses.field(default=0.05, metadata={
        "help": "the cylinder starts this far behind the face, m (rock inside the layer, noise)"})
    ahead_m: float = dataclasses.field(default=0.5, metadata={
        "help": "the cylinder ends this far in front of the face, m (the thickest layer measured)"})
    min_points: int = dataclasses.field(default=4, metadata={
        "help": "a face with fewer after-points in its cylinder is unmeasured (NaN)"})
    method: str = dataclasses.field(default="cylinder", metadata={
        "help": "cylinder (the trimmed mean of the after-points along the normal) or m3c2 (py4dgeo's M3C2)",
        "choices": ("cylinder", "m3c2")})
    reference_below_m: float = dataclasses.field(default=0.15, metadata={
        "help": "registration reference: the faces up to this far above the floor top, m (the floor and the "
                "wall below the lowest nozzle)"})
    reference_y: tuple | None = dataclasses.field(default=None, metadata={"type": "pair",
        "help": "registration reference: the faces with y in LO,HI (m) instead (a stretch not sprayed; a "
                "negative LO as --reference-y=-4,-3)"})
    registration_limit_mm: float | None = dataclasses.field(default=5.0, metadata={"type": "float",
        "help": "refuse when the reference region's median or spread exceeds this, mm (none: no check)"})
    face_area_cm2: float = dataclasses.field(default=9.0, metadata={
        "help": "face area of the before-mesh made from the before scan, cm² (without --mesh)"})

    def check(self) -> None:
        """MeasureError (one line) for values out of range."""
        if not (0.002 <= self.radius_m <= 0.5):
            raise MeasureError(f"--radius-m must be in [0.002, 0.5] m, got {self.radius_m:g}")
        if not (0.0 <= self.back_m <= 1.0 and 0.01 <= self.ahead_m <= 3.0):
            raise MeasureError("--back-m must be in [0, 1] m and --ahead-m in [0.01, 3] m")
        if not (2 <= self.min_points <= 1000):
            raise MeasureError(f"--min-points must be in 2..1000, got {self.min_points}")
        if self.method not in ("cylinder", "m3c2"):
            raise MeasureError(f"--method must be cylinder or m3c2, got {self.method!r}")
        if not (0.0 <= self.reference_below_m <= 10.0):
            raise MeasureError(f"--reference-below-m must be in [0, 10] m, got {self.reference_below_m:g}")
        if self.reference_y is not None and not (len(self.reference_y) == 2 and
                                                 self.reference_y[0] < self.reference_y[1]):
            raise MeasureError(f"--reference-y must be LO,HI with LO < HI (m), got {self.reference_y!r}")
        if self.registration_limit_mm is not None and not self.registration_limit_mm > 0:
            raise MeasureError("--registration-limit-mm must be > 0 mm (or none)")


class FaceLayer(NamedTuple):
    """A measured layer on the faces of the before-mesh, mesh face order: thickness_m (nf,) (NaN: unmeasured),
    sigma_m (nf,) its standard error (NaN where unknown), n_points (nf,) int, flag (nf,) uint8 (MEASURED,
    INTERPOLATED, UNMEASURED)."""
    thickness_m: np.ndarray
    sigma_m: np.ndarray
    n_points: np.ndarray
    flag: np.ndarray


# ------------------------------------------------------------------------------------------ geometry
def face_frames(vertices, faces) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centroids (nf, 3) m, unit normals (nf, 3) following the winding (inward for an oriented tunnel mesh),
    areas (nf,) m²)."""
    tri = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    return tri.mean(axis=1), n / np.maximum(norm, 1e-300)[:, None], 0.5 * norm


def cylinder_samples(centroids, normals, points, spec: MeasureSpec, face_area_m2: float):
    """Pairs (face (m,) int, t (m,) m) of after-points inside the faces' cylinders (module docstring, step 2):
    t = (p - c) . n along the face normal n from its centroid c, within [-back_m, ahead_m], and lateral
    distance |(p - c) - t n| <= radius_m."""
    from scipy.spatial import cKDTree

    k = int(min(MAX_CANDIDATES, max(4, math.ceil(CANDIDATES_PER_FACE * math.pi * spec.radius_m ** 2 /
                                                 max(face_area_m2, 1e-9)) + 2)))
    k = min(k, len(centroids))
    tree = cKDTree(centroids)
    reach = math.hypot(spec.radius_m, max(spec.ahead_m, spec.back_m))
    cn = np.einsum("ij,ij->i", centroids, normals)            # t = p . n - c . n; lateral² = |p - c|² - t²
    faces_out, t_out = [], []
    for a in range(0, len(points), CHUNK):
        p = points[a:a + CHUNK]
        dist, idx = tree.query(p, k=k, distance_upper_bound=reach, workers=-1)
        dist, idx = dist.reshape(len(p), k), idx.reshape(len(p), k)
        row, col = np.nonzero(np.isfinite(dist))
        f = idx[row, col]
        t = np.einsum("ij,ij->i", p[row], normals[f]) - cn[f]
        lat2 = dist[row, col] ** 2 - t * t
        ok = (t >= -spec.back_m) & (t <= spec.ahead_m) & (lat2 <= spec.radius_m ** 2)
        faces_out.append(f[ok])
        t_out.append(t[ok])
    return np.concatenate(faces_out), np.concatenate(t_out)


def robust_layer(face, t, n_faces: int, min_points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per face the TRIM-trimmed mean of t (m), its standard error (m) and the point count (module docstring,
    step 3): ((nf,), (nf,), (nf,) int), NaN below min_points."""
    span = float(t.max() - t.min()) * (1.0 + 1e-6) + 1e-12 if len(t) else 1.0
    order = np.argsort(face + (t - (t.min() if len(t) else 0.0)) / span, kind="stable")   # by face, then t
    f, v = face[order], t[order]
    n = np.bincount(f, minlength=n_faces)
    start = np.concatenate([[0], np.cumsum(n)[:-1]])
    rank = np.arange(len(f)) - start[f]
    g = np.floor(TRIM * n).astype(np.int64)
    lo_i, hi_i = start + g, start + n - g - 1                 # the kept ranks [g, n - g - 1]
    has = n > 0
    lo_v = np.full(n_faces, np.nan)
    hi_v = np.full(n_faces, np.nan)
    lo_v[has], hi_v[has] = v[lo_i[has]], v[hi_i[has]]
    kept = (rank >= g[f]) & (rank < n[f] - g[f])
    m_kept = np.bincount(f[kept], v[kept], n_faces)
    n_kept = np.bincount(f[kept], minlength=n_faces)
    w = np.clip(v, lo_v[f], hi_v[f])                          # winsorized
    w_mean = np.bincount(f, w, n_faces) / np.maximum(n, 1)
    w_var = np.bincount(f, (w - w_mean[f]) ** 2, n_faces) / np.maximum(n - 1, 1)
    ok = n >= min_points
    thick = np.full(n_faces, np.nan)
    sigma = np.full(n_faces, np.nan)
    thick[ok] = m_kept[ok] / n_kept[ok]
    sigma[ok] = np.sqrt(w_var[ok]) / ((1.0 - 2.0 * TRIM) * np.sqrt(n[ok]))
    return thick, sigma, n


def m3c2_layer(before_points, after_points, centroids, normals, spec: MeasureSpec):
    """py4dgeo's M3C2 distances from the before- to the after-points along the given normals at the face
    centroids (median aggregation): (thickness (nf,) m, standard error (nf,) m, after-point count (nf,))."""
    try:
        import py4dgeo
    except ImportError:
        raise MeasureError("--method m3c2 needs py4dgeo: pip install 'shotsim[scan]'") from None
    import logging

    log = logging.getLogger("py4dgeo")
    log.setLevel(logging.WARNING)                               # its INFO lines go to stdout (--json)
    for h in [h for h in log.handlers if isinstance(h, logging.FileHandler)]:
        log.removeHandler(h)                                    # ... and every record to ./py4dgeo.log
        h.close()
    e0 = py4dgeo.Epoch(np.ascontiguousarray(before_points, np.float64))
    e1 = py4dgeo.Epoch(np.ascontiguousarray(after_points, np.float64))
    algo = py4dgeo.M3C2(epochs=(e0, e1), corepoints=np.ascontiguousarray(centroids, np.float64),
                        corepoint_normals=np.ascontiguousarray(normals, np.float64), cyl_radius=spec.radius_m,
                        max_distance=spec.ahead_m, robust_aggr=True)
    dist, unc = algo.run()
    n = np.asarray(unc["num_samples2"], np.int64)
    n0 = np.asarray(unc["num_samples1"], np.int64)
    spread = np.asarray(unc["spread2"], np.float64)
    ok = (n >= spec.min_points) & (n0 >= spec.min_points) & np.isfinite(dist)
    thick = np.where(ok, dist, np.nan)
    sigma = np.where(ok, 1.2533 * spread / np.sqrt(np.maximum(n, 1)), np.nan)
    return thick, sigma, n


def thickness_between(centroids, normals, rock, after) -> np.ndarray:
    """The layer between two meshes along rays: per ray (centroid c (n, 3) m, unit normal n (n, 3)), the
    distance along n from the rock surface to the after surface (both trimesh, first hits of the line c + t n
    from t = -RAY_BACK_M), m; NaN where a ray misses either. The exact layer of a synthetic scan pair."""
    c, n = np.asarray(centroids, np.float64), np.asarray(normals, np.float64)
    o = c - RAY_BACK_M * n
    out = []
    for m in (rock, after):
        loc, ray, _ = m.ray.intersects_location(o, n, multiple_hits=False)
        t = np.full(len(c), np.nan)
        t[ray] = np.einsum("ij,ij->i", loc - o[ray], n[ray])
        out.append(t)
    return out[1] - out[0]


def fill_from_neighbours(faces, values, fill) -> np.ndarray:
    """values (nf,) with the faces in `fill` (nf,) bool that have no value (NaN) replaced by the membrane
    (discrete Laplace equation over the face adjacency, the other finite faces fixed); faces of a region that
    touches no finite face stay NaN."""
    import trimesh
    from scipy import sparse
    from scipy.sparse.csgraph import connected_components
    from scipy.sparse.linalg import spsolve

    out = np.asarray(values, np.float64).copy()
    unknown = fill & ~np.isfinite(out)
    if not unknown.any():
        return out
    adj = trimesh.graph.face_adjacency(faces=np.asarray(faces, np.int64))
    a, b = np.concatenate([adj[:, 0], adj[:, 1]]), np.concatenate([adj[:, 1], adj[:, 0]])
    keep = unknown[a] & (unknown[b] | np.isfinite(out[b]))
    a, b = a[keep], b[keep]
    idx = -np.ones(len(out), np.int64)
    idx[unknown] = np.arange(int(unknown.sum()))
    m = int(unknown.sum())
    deg = np.bincount(idx[a], minlength=m).astype(np.float64)
    rhs = np.bincount(idx[a], np.where(unknown[b], 0.0, np.nan_to_num(out[b])), m)
    inner = unknown[b]
    lap = sparse.coo_matrix((np.concatenate([deg, -np.ones(int(inner.sum()))]),
                             (np.concatenate([np.arange(m), idx[a][inner]]),
                              np.concatenate([np.arange(m), idx[b][inner]]))), shape=(m, m)).tocsr()
    fixed_nb = np.bincount(idx[a][~inner], minlength=m) > 0
    _, comp = connected_components(lap, directed=False)
    anchored = np.zeros(comp.max() + 1, bool)
    anchored[comp[fixed_nb]] = True
    solvable = anchored[comp]
    sub = np.flatnonzero(solvable)
    if len(sub):
        out[np.flatnonzero(unknown)[sub]] = spsolve(lap[sub][:, sub].tocsc(), rhs[sub])
    return out


# ------------------------------------------------------------------------------------------ pipeline
def measure_layer(mesh, after_points, spec: MeasureSpec, *, interpolated=None, before_points=None) -> FaceLayer:
    """The layer per face of the before-mesh (trimesh, normals inward) from the after-points (n, 3) m
    (module docstring, steps 2-4). interpolated (nf,) bool: faces whose rock was interpolated (default none).
    before_points: needed by method m3c2. Raises MeasureError when the scans do not overlap."""
    spec.check()
    v, f = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    cen, nrm, area = face_frames(v, f)
    interp = np.zeros(len(f), bool) if interpolated is None else np.asarray(interpolated, bool).reshape(-1)
    pts = np.asarray(after_points, np.float64).reshape(-1, 3)
    if spec.method == "m3c2":
        if before_points is None:
            raise MeasureError("--method m3c2 compares two point clouds: it needs the before scan's points")
        thick, sigma, n = m3c2_layer(before_points, pts, cen, nrm, spec)
    else:
        face, t = cylinder_samples(cen, nrm, pts, spec, float(np.median(area)))
        thick, sigma, n = robust_layer(face, t, len(f), spec.min_points)
    seen = (n > 0) & ~interp
    if seen.sum() < MIN_OVERLAP * max(int((~interp).sum()), 1):
        raise MeasureError(f"the scans do not overlap: only {seen.mean():.1%} of the {len(f)} before-mesh faces "
                           f"have an after-point within {spec.radius_m * 100:g} cm of their normal ray "
                           "(same tunnel? same coordinate frame and units?)")
    from planner.scan import profile_structure

    profiles = profile_structure(pts[:, 1])            # the after surface is known at its profiles only
    fill = np.ones(len(f), bool) if profiles is not None else interp
    had = np.isfinite(thick)
    thick = fill_from_neighbours(f, thick, fill)
    flag = np.full(len(f), MEASURED, np.uint8)
    flag[interp | (fill & ~had)] = INTERPOLATED
    flag[~np.isfinite(thick)] = UNMEASURED
    sigma = np.where(flag == UNMEASURED, np.nan, sigma)
    return FaceLayer(thick, sigma, n.astype(np.int64), flag)


def reference_mask(centroids, ground_z: float, spec: MeasureSpec) -> tuple[np.ndarray, str]:
    """(mask (nf,) bool of the registration reference faces, its description) (module docstring, step 5)."""
    if spec.reference_y is not None:
        lo, hi = spec.reference_y
        return (centroids[:, 1] >= lo) & (centroids[:, 1] <= hi), f"y in [{lo:g}, {hi:g}] m"
    return centroids[:, 2] <= ground_z + spec.reference_below_m, \
        f"faces up to {spec.reference_below_m:g} m above the floor top (z {ground_z:.3f} m)"


def registration(layer: FaceLayer, ref, what: str, spec: MeasureSpec) -> dict:
    """The registration residual on the reference faces ref (nf,) bool: {region, faces, faces_measured,
    median_mm, spread_mm (1.4826 MAD), p5_mm, p95_mm, limit_mm}. MeasureError when the region has no
    measured face or the median or spread exceeds the limit."""
    ok = ref & (layer.flag == MEASURED)
    out = {"region": what, "faces": int(ref.sum()), "faces_measured": int(ok.sum()),
           "limit_mm": spec.registration_limit_mm}
    if not ok.any():
        raise MeasureError(f"the registration reference ({what}) has no measured face ({int(ref.sum())} faces, "
                           "none with after-points): name another with --reference-y LO,HI, or "
                           "--registration-limit-mm none")
    t = layer.thickness_m[ok] * 1e3
    med = float(np.median(t))
    out.update(median_mm=med, spread_mm=float(1.4826 * np.median(np.abs(t - med))),
               p5_mm=float(np.percentile(t, 5)), p95_mm=float(np.percentile(t, 95)))
    lim = spec.registration_limit_mm
    if lim is not None and (abs(med) > lim or out["spread_mm"] > lim):
        raise MeasureError(f"the scans are misregistered: on the reference region ({what}, not sprayed) the "
                           f"layer is {med:+.1f} mm (median) with a spread of {out['spread_mm']:.1f} mm, beyond "
                           f"{lim:g} mm: register the after scan to the before scan (or name an unsprayed "
                           "region with --reference-y)")
    return out


# ------------------------------------------------------------------------------------------ summary
def layer_summary(areas, layer: FaceLayer, judged, chart, *, classes_cm=CLASSES_CM) -> dict:
    """measure.json's layer figures over the judged faces (nf,) bool (the wall outside the reference region):
    area-weighted mean_cm, std_cm, nstd, min_cm, p5_cm, p10_cm, max_cm over the faces with a thickness
    (measured or interpolated); classes (area share of each thickness class, cm edges classes_cm); the
    measured, interpolated and unmeasured area (m²) and unmeasured_share; volume_m3 (sum of area x
    thickness), volume_measured_m3 (measured faces only), sprayed_length_m (the 0.1 m slices along y whose
    mean layer exceeds SPRAYED_MIN_M) and volume_m3_per_m over it; per_m2: the same figures of the 1 m² cell
    means (planner.layer_cells)."""
    from planner.layer_cells import cell_layer, weighted_percentile

    a = np.asarray(areas, np.float64)
    t = layer.thickness_m
    ok = judged & np.isfinite(t)
    out = {"faces": int(judged.sum()), "faces_with_value": int(ok.sum())}
    for name, code in zip(FLAG_NAMES, (MEASURED, INTERPOLATED, UNMEASURED)):
        out[f"{name}_area_m2"] = float(a[judged & (layer.flag == code)].sum())
    total = float(a[judged].sum())
    out["judged_area_m2"] = total
    out["unmeasured_share"] = out["unmeasured_area_m2"] / total if total > 0 else None
    out.update(_stats_cm(t[ok], a[ok], weighted_percentile))
    edges = [-math.inf] + [float(e) for e in classes_cm] + [math.inf]
    t_cm, w = t[ok] * 100.0, a[ok]
    out["classes"] = [{"lo_cm": None if not math.isfinite(lo) else lo, "hi_cm": None if not math.isfinite(hi) else hi,
                       "area_m2": float(w[(t_cm >= lo) & (t_cm < hi)].sum()),
                       "share": float(w[(t_cm >= lo) & (t_cm < hi)].sum() / w.sum()) if w.sum() > 0 else None}
                      for lo, hi in zip(edges[:-1], edges[1:])]
    out["volume_m3"] = float((a[ok] * t[ok]).sum())
    out["volume_measured_m3"] = float((a * np.nan_to_num(t))[judged & (layer.flag == MEASURED)].sum())
    length = sprayed_length(chart.y[ok], a[ok], t[ok])
    out["sprayed_length_m"] = length
    out["volume_m3_per_m"] = out["volume_m3"] / length if length > 0 else None
    cells = cell_layer(t, a, chart, mask=judged)
    good = np.isfinite(cells.mean_m)
    out["per_m2"] = dict(cells=int(good.sum()), cell_m=[float(cells.ds), float(cells.dy)],
                         **_stats_cm(cells.mean_m[good], cells.valid_m2[good], weighted_percentile))
    return out


def _stats_cm(t, w, weighted_percentile) -> dict:
    if not len(t) or w.sum() <= 0:
        return {k: None for k in ("mean_cm", "std_cm", "nstd", "min_cm", "p5_cm", "p10_cm", "max_cm")}
    mean = float(np.average(t, weights=w))
    std = float(np.sqrt(np.average((t - mean) ** 2, weights=w)))
    p5, p10 = weighted_percentile(t, w, [5.0, 10.0])
    return {"mean_cm": mean * 100, "std_cm": std * 100, "nstd": std / mean if mean > 0 else None,
            "min_cm": float(t.min()) * 100, "p5_cm": float(p5) * 100, "p10_cm": float(p10) * 100,
            "max_cm": float(t.max()) * 100}


def sprayed_length(y, areas, t) -> float:
    """Length along y, m, of the SLICE_M slices whose area-weighted mean layer t exceeds SPRAYED_MIN_M."""
    if not len(y):
        return 0.0
    b = np.floor((y - y.min()) / SLICE_M).astype(np.int64)
    w = np.bincount(b, areas)
    v = np.bincount(b, areas * t)
    with np.errstate(invalid="ignore", divide="ignore"):
        return float(np.sum(v / w > SPRAYED_MIN_M) * SLICE_M)


# ------------------------------------------------------------------------------------------ from files
class Measured(NamedTuple):
    """What `measure_scans` found: mesh (the before-mesh, trimesh, normals inward), layer (FaceLayer), chart
    (planner.layer_cells.FaceChart of the face centroids), areas (nf,) m², reference (nf,) bool (the
    registration reference), judged (nf,) bool (the wall above the floor band, outside the reference, within
    the y range: the faces the summary judges), report (measure.json's figures)."""
    mesh: object
    layer: FaceLayer
    chart: object
    areas: np.ndarray
    reference: np.ndarray
    judged: np.ndarray
    report: dict


def read_points(path, units: str, what: str) -> np.ndarray:
    """The points (n, 3) m of a scan file (planner.scan.read_scan: PLY, XYZ/TXT/CSV/PTS, LAS/LAZ, E57 with
    each scan's pose), checked for its units. MeasureError for a mesh file."""
    import os

    from planner.scan import check_extent, read_scan

    pts, raw = read_scan(path, units)
    name = os.path.basename(os.fspath(path))
    if raw is not None:
        raise MeasureError(f"{name}: the {what} scan is a mesh; measure needs the scanner's points (PLY points, "
                           "XYZ, LAS/LAZ, E57)")
    check_extent(pts, name, units)
    return pts


def before_mesh(before_points, mesh_path, units: str, spec: MeasureSpec, name: str):
    """(mesh, interpolated (nf,) bool, report dict): the given mesh file (its PLY face property
    `interpolated`, if any) or the mesh of the before scan (planner.scan.tunnel_mesh)."""
    import os

    from planner.mesh_io import FACE_FLAGS, load_mesh, read_face_flag
    from planner.scan import tunnel_mesh

    if mesh_path is not None:
        mesh = load_mesh(mesh_path, units=units)
        flag = read_face_flag(mesh_path, FACE_FLAGS[0])
        interp = np.zeros(len(mesh.faces), bool) if flag is None or len(flag) != len(mesh.faces) else flag
        return mesh, interp, {"mesh": os.path.basename(os.fspath(mesh_path)), "faces": int(len(mesh.faces))}
    mesh, rep = tunnel_mesh(before_points, spec.face_area_cm2, name=name)
    return mesh, mesh.face_attributes["interpolated"].astype(bool), dict(rep, holes=rep["holes"][:3])


def measure_scans(before, after, *, mesh=None, units: str = "m", spec: MeasureSpec = MeasureSpec(),
                  y_range=None) -> Measured:
    """The layer between a before and an after scan file (module docstring): both read in `units`; mesh: the
    before-mesh file (default: meshed from the before scan); y_range (lo, hi) m: the chainage judged in the
    summary (default all). Raises MeasureError / ScanError / MeshError (one line)."""
    import os

    from planner.layer_cells import face_chart
    from planner.mesh_io import section_centroid_xz
    from planner.scene_build import find_ground_z

    spec.check()
    b_name, a_name = os.path.basename(os.fspath(before)), os.path.basename(os.fspath(after))
    b_pts = read_points(before, units, "before")
    a_pts = read_points(after, units, "after")
    m, interp, mesh_rep = before_mesh(b_pts, mesh, units, spec, b_name)
    layer = measure_layer(m, a_pts, spec, interpolated=interp, before_points=b_pts)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    cen, _, areas = face_frames(v, f)
    ground = find_ground_z(v, f)
    ref, what = reference_mask(cen, ground, spec)
    reg = registration(layer, ref, what, spec)
    axis = mesh_rep.get("axis_xz_m") or section_centroid_xz(m)
    chart = face_chart(cen, axis)
    judged = ~ref & judged_wall(cen[:, 2], ground)      # the wall above the floor band (shotsim.goal)
    if y_range is not None:
        judged &= (cen[:, 1] >= y_range[0]) & (cen[:, 1] <= y_range[1])
    report = {"before": b_name, "after": a_name, "units": units, "spec": dataclasses.asdict(spec),
              "points": {"before": int(len(b_pts)), "after": int(len(a_pts))},
              "before_mesh": mesh_rep, "axis_xz_m": [float(axis[0]), float(axis[1])], "ground_z_m": float(ground),
              "y_range_m": None if y_range is None else [float(y_range[0]), float(y_range[1])],
              "faces": int(len(f)), "flags": {n: int((layer.flag == c).sum()) for c, n in enumerate(FLAG_NAMES)},
              "registration": reg, "layer": layer_summary(areas, layer, judged, chart)}
    return Measured(m, layer, chart, areas, ref, judged, report)
