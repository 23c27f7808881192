"""The files of `shotsim measure` (planner.measure): the measured layer per face as NumPy and Parquet, and its
picture. Every writer is atomic (shotsim.atomic).

- thickness.npy: (nf,) float32 m, the thickness per face of the before-mesh (mesh.ply beside it), NaN where
  unmeasured;
- thickness.parquet: one row per face, in mesh face order: face (int32), centroid_x_m, centroid_y_m,
  centroid_z_m, theta_rad (about the tunnel axis), y_m, s_m (arc length along the median profile,
  planner.layer_cells), area_m2, thickness_m (NaN: unmeasured), sigma_m (its standard error), n_points
  (int32: after-points in the face's cylinder), flag (string: measured, interpolated, unmeasured), reference
  and judged (bool: the registration reference region and the faces the summary judges), cell (int32: its
  1 m² cell, -1 outside the judged faces) and cell_mean_m (that cell's mean, NaN: too little of it measured);
  with a requirement also failing (bool: a face of a failing rule's patch) and, with a design line,
  target_cm (the face's target thickness) and overbreak_m (its rock behind the design line, < 0 inside);
- thickness.png: the unrolled wall coloured by the thickness (unmeasured faces grey), the reference region
  dashed, faces given as `outline` (thin or failing patches) outlined in red; beside it the histogram of the
  judged area by thickness, measured and interpolated stacked.

`write_measure_dir(out_dir, measured, goal=...)` writes them all, with compliance.json and measure.json (the
directory `shotsim measure` and the demo's loop write).
"""
from __future__ import annotations

import os
import time

import numpy as np

from shotsim.atomic import atomic_path

PARQUET_COLUMNS = ("face", "centroid_x_m", "centroid_y_m", "centroid_z_m", "theta_rad", "y_m", "s_m", "area_m2",
                   "thickness_m", "sigma_m", "n_points", "flag", "reference", "judged", "cell", "cell_mean_m")
UNMEASURED_COLOR = (0.55, 0.55, 0.55, 1.0)


def write_thickness_parquet(path, measured, cells, *, extra=None) -> None:
    """thickness.parquet (module docstring) of a planner.measure.Measured and its judged faces' CellLayer;
    extra: {column: (nf,) array} appended (failing, target_cm, overbreak_m)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from planner.measure import FLAG_NAMES, face_frames

    cen, _, _ = face_frames(measured.mesh.vertices, measured.mesh.faces)
    lay, ch = measured.layer, measured.chart
    nf = len(lay.flag)
    cell_mean = np.where(cells.cell >= 0, cells.mean_m[np.maximum(cells.cell, 0)] if len(cells.mean_m) else np.nan,
                         np.nan)
    cols = {"face": pa.array(np.arange(nf, dtype=np.int32)),
            "centroid_x_m": cen[:, 0], "centroid_y_m": cen[:, 1], "centroid_z_m": cen[:, 2],
            "theta_rad": ch.theta, "y_m": ch.y, "s_m": ch.s, "area_m2": measured.areas,
            "thickness_m": lay.thickness_m, "sigma_m": lay.sigma_m,
            "n_points": pa.array(lay.n_points.astype(np.int32)),
            "flag": pa.DictionaryArray.from_arrays(pa.array(lay.flag.astype(np.int8)), pa.array(list(FLAG_NAMES))),
            "reference": pa.array(measured.reference), "judged": pa.array(measured.judged),
            "cell": pa.array(cells.cell.astype(np.int32)), "cell_mean_m": cell_mean}
    for k, v in (extra or {}).items():
        v = np.asarray(v)
        cols[k] = pa.array(v) if v.dtype == bool else v
    table = pa.table({k: v if isinstance(v, (pa.Array, pa.ChunkedArray)) else pa.array(np.asarray(v, np.float64))
                      for k, v in cols.items()})
    table = table.replace_schema_metadata({"units": "m, rad, m²", "nan": "thickness_m NaN: unmeasured face"})
    with atomic_path(path, makedirs=True) as tmp:
        pq.write_table(table, tmp)


def unrolled_triangles(vertices, faces, axis_xz):
    """(keep (nf,) bool, tri (n_keep, 3, 2) vertex coordinates (y m, s m)) of the unrolled wall: s the arc
    length along the median profile (planner.layer_cells.face_chart of the vertices); faces across the chart
    seam are left out."""
    from planner.layer_cells import face_chart

    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    ch = face_chart(v, axis_xz)
    s = ch.s[f]
    keep = (s.max(axis=1) - s.min(axis=1)) < 0.5 * max(ch.s_total, 1e-9)
    return keep, np.stack([ch.y[f[keep]], s[keep]], axis=-1)


def render_thickness_png(path, vertices, faces, thickness_m, flag, axis_xz, *, judged=None, reference=None,
                         outline=None, outline_label: str = "outlined", title: str | None = None,
                         size_px=(1800, 900), vmax_cm: float | None = None) -> dict:
    """thickness.png (module docstring). thickness_m, flag (nf,) as planner.measure.FaceLayer; judged,
    reference, outline (nf,) bool or None. Returns {"faces_drawn", "vmax_cm", "outlined_faces"}."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    from planner.measure import INTERPOLATED, MEASURED
    from results.render import DEFAULT_CMAP, new_figure, rasterize_triangles, save_png

    t_cm = np.asarray(thickness_m, np.float64) * 100.0
    keep, tri = unrolled_triangles(vertices, faces, axis_xz)
    idx = np.flatnonzero(keep)
    finite = np.isfinite(t_cm)
    if vmax_cm is None:
        vmax_cm = float(np.nanpercentile(t_cm[finite], 99.5)) if finite.any() else 1.0
        vmax_cm = vmax_cm if vmax_cm > 0 else 1.0
    norm, cm = Normalize(0.0, vmax_cm), colormaps[DEFAULT_CMAP]
    fig, size = new_figure(size_px)
    W, H = size
    ax = fig.add_axes((70 / W, 55 / H, 0.62, 1 - 100 / H))
    lo, hi = tri.reshape(-1, 2).min(axis=0), tri.reshape(-1, 2).max(axis=0)
    px = (int(0.62 * W), int((1 - 100 / H) * H))
    scale = np.array(px) / np.maximum(hi - lo, 1e-9)
    which = rasterize_triangles((tri - lo) * scale - 0.5, (px[1], px[0]))
    face_at = np.where(which >= 0, idx[np.maximum(which, 0)], -1)
    rgba = cm(norm(np.nan_to_num(t_cm)))
    rgba[~finite] = UNMEASURED_COLOR
    img = np.where((face_at >= 0)[..., None], rgba[np.maximum(face_at, 0)], 1.0)
    ax.imshow(img, origin="lower", extent=(lo[0], hi[0], lo[1], hi[1]), aspect="auto", interpolation="nearest")
    n_out = 0
    for mask, style in ((reference, dict(colors="white", linestyles="--", linewidths=1.0)),
                        (outline, dict(colors="red", linewidths=1.4))):
        if mask is None or not np.any(mask):
            continue
        grid = np.where(face_at >= 0, np.asarray(mask, bool)[np.maximum(face_at, 0)], False).astype(float)
        ax.contour(np.linspace(lo[0], hi[0], px[0]), np.linspace(lo[1], hi[1], px[1]), grid, levels=[0.5], **style)
        if mask is outline:
            n_out = int(np.sum(mask))
    ax.set_xlabel("y [m] (along the tunnel)")
    ax.set_ylabel("arc length along the profile [m]")
    ax.set_title(title or "measured layer", loc="left")
    if outline is not None and n_out:
        ax.plot([], [], color="red", label=f"{outline_label} ({n_out} faces)")
    if reference is not None and np.any(reference):
        ax.plot([], [], color="white", linestyle="--", label="registration reference")
    ax.plot([], [], marker="s", linestyle="", color=UNMEASURED_COLOR, label="unmeasured")
    ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=3, frameon=False, fontsize="small")
    cax = fig.add_axes((70 / W + 0.63, 55 / H, 0.012, 1 - 100 / H))
    sm = ScalarMappable(norm=norm, cmap=cm)
    sm.set_array([])
    fig.colorbar(sm, cax=cax).set_label("thickness [cm]")
    hx = fig.add_axes((0.76, 55 / H, 0.22, 1 - 100 / H))
    j = np.ones(len(t_cm), bool) if judged is None else np.asarray(judged, bool)
    areas = _areas(vertices, faces)
    fl = np.asarray(flag)
    data = [t_cm[j & finite & (fl == MEASURED)], t_cm[j & finite & (fl == INTERPOLATED)]]
    w = [areas[j & finite & (fl == MEASURED)], areas[j & finite & (fl == INTERPOLATED)]]
    if sum(len(d) for d in data):
        hx.hist(data, bins=40, weights=w, stacked=True, color=["tab:blue", "tab:orange"],
                label=["measured", "interpolated"])
        hx.legend(fontsize="small")
    hx.set_xlabel("thickness [cm]")
    hx.set_ylabel("area [m²]")
    save_png(fig, path, size)
    return {"faces_drawn": int(keep.sum()), "vmax_cm": float(vmax_cm), "outlined_faces": n_out}


def _areas(vertices, faces) -> np.ndarray:
    tri = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


OUTPUT_FILES = ("thickness.npy", "thickness.parquet", "mesh.ply", "thickness.png", "measure.json")


def write_measure_dir(out_dir: str, m, *, goal=None, min_cm: float | None = None, method: str = "cylinder",
                      measure_s: float = 0.0, t0: float | None = None) -> dict:
    """Write a planner.measure.Measured `m` into out_dir (created): OUTPUT_FILES, and compliance.json when a
    shotsim.goal.Goal is given (planner.compliance.judge_measured; its failing patches outlined in the picture,
    `failing` in the Parquet). min_cm: also outline the faces thinner than this (cm). measure.json is written
    last (a directory with it is complete). measure_s: the measurement's own time (s), t0: its start
    (time.perf_counter; total_s counts from it). Returns measure.json's dict."""
    from planner.compliance import compliance_summary, judge_measured
    from planner.layer_cells import cell_layer
    from planner.mesh_io import save_mesh
    from results.export import write_json, write_npy

    t0 = time.perf_counter() if t0 is None else t0
    os.makedirs(out_dir, exist_ok=True)
    stale = os.path.join(out_dir, "measure.json")
    if os.path.exists(stale):
        os.unlink(stale)
    lay = m.layer
    comp, extra = judge_measured(goal, m) if goal is not None else (None, {})
    files = list(OUTPUT_FILES[:-1]) + (["compliance.json"] if comp is not None else []) + [OUTPUT_FILES[-1]]
    write_npy(os.path.join(out_dir, "thickness.npy"), lay.thickness_m.astype(np.float32))
    cells = cell_layer(lay.thickness_m, m.areas, m.chart, mask=m.judged)
    if comp is not None:
        extra["failing"] = comp["outline"]
    write_thickness_parquet(os.path.join(out_dir, "thickness.parquet"), m, cells, extra=extra)
    save_mesh(m.mesh, os.path.join(out_dir, "mesh.ply"))
    outline, label = None, ""
    if min_cm is not None:
        outline = np.isfinite(lay.thickness_m) & (lay.thickness_m * 100 < min_cm) & m.judged
        label = f"below {min_cm:g} cm"
    if comp is not None and comp["outline"].any():
        outline = comp["outline"] if outline is None else outline | comp["outline"]
        label = "failing patches" + (f", {label}" if label else "")
    render_thickness_png(os.path.join(out_dir, "thickness.png"), m.mesh.vertices, m.mesh.faces, lay.thickness_m,
                         lay.flag, m.report["axis_xz_m"], judged=m.judged, reference=m.reference, outline=outline,
                         outline_label=label, title=f"layer: {m.report['after']} - {m.report['before']} ({method})")
    if comp is not None:
        comp.pop("outline")
        write_json(os.path.join(out_dir, "compliance.json"), comp)
    ok = lay.flag == 0
    doc = dict(m.report, min_cm_outline=min_cm, compliance=None if comp is None else compliance_summary(comp),
               sigma_mm_median=float(np.median(lay.sigma_m[ok]) * 1e3) if ok.any() else None,
               n_points_median=float(np.median(lay.n_points[ok])) if ok.any() else None,
               files=files, measure_s=measure_s, total_s=time.perf_counter() - t0)
    write_json(os.path.join(out_dir, "measure.json"), doc)
    return doc
