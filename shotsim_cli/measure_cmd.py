"""`shotsim measure`: the sprayed layer from a scan before and a scan after spraying (planner.measure).

    shotsim measure --before SCAN --after SCAN [--mesh M] [--units m|cm|mm] --out DIR [--y-range LO,HI]
                    [--min-cm T] [--method cylinder|m3c2] [--radius-m R] [--reference-below-m H]
                    [--reference-y LO,HI] [--registration-limit-mm L|none]
                    [--require RULES|PRESET|FILE.toml] [--design PROFILE|FILE] [--design-thickness D] ...

SCAN: a point cloud (PLY, XYZ/TXT/CSV/PTS, LAS/LAZ, E57: each scan's pose applied), y along the tunnel.
--mesh: the before-mesh (default: made from the before scan as `mesh prepare` does).

Outputs in DIR (docs/measure.md): thickness.npy, thickness.parquet (results.measure_files), mesh.ply (the
before-mesh, its face property `interpolated`), thickness.png, with --require or --design compliance.json
(planner.compliance: pass/fail per rule, the failing patches, the design line's overbreak and tight spots),
and measure.json (the layer's figures, per face and per m², the registration residual, the compliance's
summary, the options) last, so its presence means a complete run.
`shotsim view DIR` draws the layer in 3-D.
"""
from __future__ import annotations

import os

from shotsim_cli import output
from shotsim_cli.args import add_require_arguments, check_out_dir, require_from_args
from shotsim_cli.spec_flags import pair, add_spec_arguments, spec_from_args

UNITS = ("m", "cm", "mm")


def add_arguments(p) -> None:
    from planner.measure import MeasureSpec

    p.add_argument("--before", required=True, metavar="SCAN", help="the scan before spraying (PLY, XYZ/TXT/CSV/PTS, "
                   "LAS/LAZ, E57)")
    p.add_argument("--after", required=True, metavar="SCAN", help="the scan after spraying, in the same frame")
    p.add_argument("--mesh", default=None, metavar="FILE", help="the before-mesh (PLY/STL/OBJ/OFF; default: made "
                   "from the before scan)")
    p.add_argument("--units", choices=UNITS, default="m", metavar="m|cm|mm",
                   help="length unit of the scans' (and the mesh's) coordinates (default: %(default)s)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--y-range", type=pair, default=None, metavar="LO,HI",
                   help="the chainage judged in measure.json, m; a negative LO as --y-range=-3,1 (default: "
                   "the whole before-mesh)")
    p.add_argument("--min-cm", type=float, default=None, metavar="T",
                   help="outline the faces thinner than T cm in thickness.png (default: none)")
    add_require_arguments(p)
    add_spec_arguments(p, MeasureSpec, title="measurement")
    output.add_json_argument(p, "measure.json")
    output.add_quiet_argument(p, "the layer line")


def _line(rep: dict) -> list[str]:
    lay, reg, pm = rep["layer"], rep["registration"], rep["layer"]["per_m2"]

    def c(v, p=2):
        return "-" if v is None else f"{v:.{p}f}"
    fl = rep["flags"]
    return [f"layer    mean {c(lay['mean_cm'])} cm, std {c(lay['std_cm'])} cm (nstd {c(lay['nstd'], 3)}), min "
            f"{c(lay['min_cm'])}, p5 {c(lay['p5_cm'])}, p10 {c(lay['p10_cm'])}, max {c(lay['max_cm'])} cm",
            f"per m²   {pm['cells']} cells: mean {c(pm['mean_cm'])}, min {c(pm['min_cm'])}, p5 {c(pm['p5_cm'])} cm",
            f"volume   {lay['volume_m3']:.3f} m³ ({c(lay['volume_m3_per_m'], 3)} m³/m over {lay['sprayed_length_m']:.1f} m "
            f"sprayed); faces {fl['measured']:,} measured, {fl['interpolated']:,} interpolated, {fl['unmeasured']:,} "
            f"unmeasured ({c(100 * (lay['unmeasured_share'] or 0), 1)} % of the judged area)",
            f"register {reg['region']}: median {reg['median_mm']:+.2f} mm, spread {reg['spread_mm']:.2f} mm over "
            f"{reg['faces_measured']:,} faces (limit {reg['limit_mm'] if reg['limit_mm'] is not None else 'none'} mm)"] + compliance_lines(rep.get("compliance"))


def compliance_lines(comp: dict | None) -> list[str]:
    """The printed lines of a compliance summary (measure.json's `compliance`)."""
    if comp is None:
        return []

    def v(x):
        return "-" if x is None else f"{x:.2f}"
    rules = "; ".join(f"{r['rule']}: {v(r['actual'])} {'pass' if r['pass'] else 'FAIL'}"
                      + (f" ({r['patch_count']} patches, {r['failing_area_m2']:.2f} m², {1000 * r['missing_m3']:.1f} L "
                         "missing)" if not r["pass"] and r.get("patch_count") else "") for r in comp["rules"])
    out = [f"require  {'PASS' if comp['passes'] else 'FAIL'}: {rules or 'no rule'}"]
    d = comp.get("design")
    if d is not None:
        out.append(f"design   {d['line']} + {d['design_thickness_cm']:g} cm: overbreak mean {v(d.get('overbreak_mean_cm'))}"
                   f", max {v(d.get('overbreak_max_cm'))} cm; target mean {v(d['target_mean_cm'])} cm; "
                   f"{d.get('tight_spot_count', 0)} tight spots ({d.get('tight_spot_area_m2', 0.0):.2f} m²)")
    return out


def run(args) -> int:
    import time

    import numpy as np

    from planner.measure import MeasureError, MeasureSpec, measure_scans
    from results.measure_files import write_measure_dir

    spec = spec_from_args(MeasureSpec, args)
    spec.check()
    if args.y_range is not None and not args.y_range[0] < args.y_range[1]:
        raise MeasureError(f"--y-range must be LO,HI with LO < HI (m), got {args.y_range}")
    if args.min_cm is not None and not np.isfinite(args.min_cm):
        raise MeasureError(f"--min-cm must be a number of cm, got {args.min_cm}")
    goal = require_from_args(args)
    if goal is not None:
        goal.check_evaluable(has_target=goal.design is not None)
    check_out_dir(args.out)
    t0 = time.perf_counter()
    m = measure_scans(args.before, args.after, mesh=args.mesh, units=args.units, spec=spec, y_range=args.y_range)
    doc = write_measure_dir(args.out, m, goal=goal, min_cm=args.min_cm, method=spec.method,
                            measure_s=time.perf_counter() - t0, t0=t0)
    files, t_measure = doc["files"], doc["measure_s"]
    if args.json:
        output.emit_json(doc)
        return 0
    lines = _line(doc)
    if args.quiet:
        print(lines[0])
        return 0
    print("\n".join(lines))
    print(f"outputs  {args.out}: {', '.join(files)} ({t_measure:.1f} s; shotsim view {args.out})")
    return 0
