"""The layer from two scans (planner.measure, `shotsim measure`): on a synthetic pair of a 2 m tunnel (the
`scan_pair` session fixture: 3 mm range noise, 2 % dust, a 5 ± 2 cm layer with a 1 cm patch) the per-m² layer
is within 10 mm of the exact one (ray-cast between the true rock and after surfaces) at p95, the volume within
2 %, M3C2 (py4dgeo) agrees within 5 mm per m²; the same from LAS, from E57 with two positions, from a scan in
millimetres and from a profile scan; the estimator against a float64 reference; unmeasured faces are NaN;
bad input gets one line and exit 2."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest
import trimesh

from cli_util import assert_one_error_line, call
from planner import measure as M
from planner.layer_cells import cell_layer, face_chart
from planner.mesh_io import load_mesh
from planner.scanner import after_vertices
from shotsim.goal import judged_wall


@pytest.fixture(scope="module")
def measured(scan_pair, tmp_path_factory):
    """`shotsim measure` of the PLY pair (cylinder method) and of the same pair with --method m3c2."""
    out = {}
    for name, extra in (("cyl", []), ("m3c2", ["--method", "m3c2", "--json"])):
        d = tmp_path_factory.mktemp(f"measure-{name}")
        rc, so, se = call(["measure", "--before", os.path.join(scan_pair["dir"], "before.ply"), "--after",
                           os.path.join(scan_pair["dir"], "after.ply"), "--out", d, "--min-cm", "2"] + extra)
        assert rc == 0, se
        if "--json" in extra:                               # one JSON object on stdout (py4dgeo's log kept off it)
            assert json.loads(so)["spec"]["method"] == "m3c2"
        out[name] = str(d)
    return out


def _load(d):
    mesh = load_mesh(os.path.join(d, "mesh.ply"), check=False, orient=False)
    with open(os.path.join(d, "measure.json")) as fh:
        doc = json.load(fh)
    return mesh, np.load(os.path.join(d, "thickness.npy")).astype(np.float64), doc


def _truth(mesh, scan_pair):
    """The exact layer along the measured faces' normals, m."""
    rock = scan_pair["rock"]
    after = trimesh.Trimesh(after_vertices(rock.vertices, rock.faces, scan_pair["layer"]), rock.faces, process=False)
    cen, nrm, _ = M.face_frames(mesh.vertices, mesh.faces)
    return M.thickness_between(cen, nrm, rock, after)


def _cells(mesh, doc, values):
    cen, _, area = M.face_frames(mesh.vertices, mesh.faces)
    wall = cen[:, 2] > doc["ground_z_m"] + 0.15
    return cell_layer(values, area, face_chart(cen, doc["axis_xz_m"]), mask=wall).mean_m


def test_measured_layer_matches_the_exact_one_per_m2(measured, scan_pair):
    mesh, t, doc = _load(measured["cyl"])
    true = _truth(mesh, scan_pair)
    err_cells = _cells(mesh, doc, t) - _cells(mesh, doc, true)
    sprayed = _cells(mesh, doc, true) > 0.01
    assert sprayed.sum() >= 20
    assert np.percentile(np.abs(err_cells[sprayed]), 95) <= 0.010           # the bar: 10 mm at p95
    assert np.percentile(np.abs(err_cells[sprayed]), 95) <= 0.002           # what it does here
    face_err = (t - true)[np.isfinite(t) & np.isfinite(true)]
    assert abs(np.median(face_err)) < 1e-3 and np.percentile(np.abs(face_err), 90) < 0.006
    cen, _, area = M.face_frames(mesh.vertices, mesh.faces)
    judged = judged_wall(cen[:, 2], doc["ground_z_m"])        # the requirement's faces (shotsim.goal)
    true_volume = float(np.sum((area * true)[judged]))          # the exact layer over the scanned length
    lay = doc["layer"]
    assert lay["volume_m3"] == pytest.approx(true_volume, rel=0.02)
    assert lay["volume_m3"] == pytest.approx(true_volume, rel=0.005)
    rock = scan_pair["rock"]                                    # the scan stops 2 cm inside each tube end
    assert true_volume == pytest.approx(float((rock.area_faces * scan_pair["layer"]).sum()), rel=0.03)
    assert lay["mean_cm"] == pytest.approx(100 * true_volume / area[judged].sum(), rel=0.01)
    reg = doc["registration"]
    assert abs(reg["median_mm"]) < 1.0 and reg["spread_mm"] < 3.0 and reg["faces_measured"] > 500
    assert doc["flags"]["measured"] > 0.95 * doc["faces"]
    assert 0 <= lay["unmeasured_share"] < 0.05 and lay["per_m2"]["cells"] >= 20
    shares = [c["share"] for c in lay["classes"]]
    assert sum(shares) == pytest.approx(1.0) and len(shares) == len(M.CLASSES_CM) + 1
    assert lay["volume_m3_per_m"] == pytest.approx(lay["volume_m3"] / lay["sprayed_length_m"])
    assert 1.6 <= lay["sprayed_length_m"] <= 2.0


def test_m3c2_agrees_within_5mm_per_m2(measured):
    mesh, t_cyl, doc = _load(measured["cyl"])
    _, t_m3c2, doc2 = _load(measured["m3c2"])
    assert doc2["spec"]["method"] == "m3c2"
    d = _cells(mesh, doc, t_m3c2) - _cells(mesh, doc, t_cyl)
    d = d[np.isfinite(d)]
    assert len(d) >= 20 and np.abs(d).max() <= 0.005
    assert abs(doc2["layer"]["volume_m3"] / doc["layer"]["volume_m3"] - 1) < 0.02
    # py4dgeo logs every record to ./py4dgeo.log by default: the measure (in this process) left it only stderr
    import logging

    handlers = logging.getLogger("py4dgeo").handlers
    assert handlers and not any(isinstance(h, logging.FileHandler) for h in handlers), handlers


@pytest.mark.parametrize("fmt", ["las", "e57", "mm"])
def test_other_formats_measure_the_same_layer(scan_pair, measured, tmp_path, fmt):
    if fmt == "mm":
        before, after, units = (os.path.join(scan_pair["mm"], "before.ply"), os.path.join(scan_pair["mm"], "after.ply"),
                                "mm")
    else:
        before, after, units = (os.path.join(scan_pair["dir"], f"before.{fmt}"),
                                os.path.join(scan_pair["dir"], f"after.{fmt}"), "m")
    rc, _, se = call(["measure", "--before", before, "--after", after, "--units", units, "--out", tmp_path / "m"])
    assert rc == 0, se
    mesh, t, doc = _load(str(tmp_path / "m"))
    mesh_ply, t_ply, doc_ply = _load(measured["cyl"])
    d = _cells(mesh, doc, t) - _cells(mesh_ply, doc_ply, t_ply) if len(t) == len(t_ply) else None
    if d is not None:                                     # the same before-mesh (E57 and mm: float64 points)
        assert np.nanmax(np.abs(d)) <= 2e-4
    assert doc["layer"]["volume_m3"] == pytest.approx(doc_ply["layer"]["volume_m3"], rel=2e-3)
    assert doc["layer"]["per_m2"]["mean_cm"] == pytest.approx(doc_ply["layer"]["per_m2"]["mean_cm"], abs=0.02)
    # on the PLY run's before-mesh (--mesh, in the scan's units), face by face
    mesh_arg = os.path.join(measured["cyl"], "mesh.ply")
    if units == "mm":
        mm = trimesh.Trimesh(mesh_ply.vertices * 1000.0, mesh_ply.faces, process=False)
        mesh_arg = str(tmp_path / "mesh_mm.ply")
        mm.export(mesh_arg)
    rc, _, se = call(["measure", "--before", before, "--after", after, "--units", units, "--mesh", mesh_arg,
                      "--out", tmp_path / "m2"])
    assert rc == 0, se
    _, t2, _ = _load(str(tmp_path / "m2"))
    ok = np.isfinite(t2) & np.isfinite(t_ply)
    assert len(t2) == len(t_ply) and ok.mean() > 0.95
    tol = 2e-4 if fmt == "las" else 1e-6                  # LAS: 0.1 mm integers; E57 and PLY: float64
    assert np.percentile(np.abs(t2 - t_ply)[ok], 99) <= tol
    if fmt == "e57":
        import pye57

        e = pye57.E57(os.path.join(scan_pair["dir"], "after.e57"))
        assert e.scan_count == 2 and "sphericalRange" in e.get_header(1).point_fields


def test_outputs_read_back(measured):
    import duckdb
    import pandas as pd

    d = measured["cyl"]
    mesh, t, doc = _load(d)
    df = pd.read_parquet(os.path.join(d, "thickness.parquet"))
    assert list(df["face"]) == list(range(len(mesh.faces)))
    np.testing.assert_allclose(df["thickness_m"].to_numpy(), t, rtol=1e-6, atol=1e-9, equal_nan=True)
    assert set(df["flag"].cat.categories) == set(M.FLAG_NAMES)
    assert (df.loc[df["flag"] == "unmeasured", "thickness_m"].isna()).all()
    assert (df.loc[df["flag"] == "measured", "n_points"] >= 4).all()
    cen, _, _ = M.face_frames(mesh.vertices, mesh.faces)
    np.testing.assert_allclose(df[["centroid_x_m", "centroid_y_m", "centroid_z_m"]].to_numpy(), cen, atol=1e-9)
    n_cells = duckdb.sql(f"select count(distinct cell) from '{os.path.join(d, 'thickness.parquet')}' "
                         "where judged and cell_mean_m is not null").fetchall()[0][0]
    assert n_cells == doc["layer"]["per_m2"]["cells"]
    assert os.path.getsize(os.path.join(d, "thickness.png")) > 10_000
    rc, so, se = call(["view", d, "--json"])
    assert rc == 0, se
    assert json.loads(so)["kind"] == "measure"


def test_profile_scan_measures_with_interpolated_faces(scan_pair, tmp_path):
    d = scan_pair["profile"]
    rc, _, se = call(["measure", "--before", os.path.join(d, "before.ply"), "--after", os.path.join(d, "after.ply"),
                      "--out", tmp_path / "m"])
    assert rc == 0, se
    mesh, t, doc = _load(str(tmp_path / "m"))
    prof = doc["before_mesh"]["profile"]
    assert prof["spacing_m"] == pytest.approx(0.5, abs=0.03) and prof["profiles"] == 4
    import pandas as pd

    flags = np.asarray(pd.read_parquet(tmp_path / "m" / "thickness.parquet")["flag"])
    assert 0.75 < np.mean(flags == "interpolated") < 0.95 and np.mean(flags == "measured") > 0.05
    true = _truth(mesh, scan_pair)
    err = _cells(mesh, doc, t) - _cells(mesh, doc, true)
    sprayed = _cells(mesh, doc, true) > 0.01
    assert np.percentile(np.abs(err[sprayed]), 95) <= 0.010


# ------------------------------------------------------------------------------------------ parts
def test_robust_layer_against_a_float64_reference():
    from scipy.stats import mstats, trim_mean

    rng = np.random.default_rng(4)
    n_faces = 60
    face = rng.integers(0, n_faces, 3000)
    t = rng.normal(0.05, 0.003, len(face)) + (rng.random(len(face)) < 0.05) * rng.uniform(0.05, 0.4, len(face))
    thick, sigma, n = M.robust_layer(face, t, n_faces + 2, 4)
    for f in range(n_faces):
        v = t[face == f]
        assert n[f] == len(v)
        if len(v) < 4:
            assert np.isnan(thick[f])
            continue
        assert thick[f] == pytest.approx(trim_mean(v, M.TRIM), abs=1e-12)
        g = int(np.floor(M.TRIM * len(v)))
        w = np.sort(v)
        w[:g], w[len(w) - g:] = w[g], w[len(w) - g - 1]
        assert sigma[f] == pytest.approx(np.std(w, ddof=1) / ((1 - 2 * M.TRIM) * np.sqrt(len(v))), rel=1e-9)
        assert np.std(np.asarray(mstats.winsorize(v, (g / len(v), g / len(v)))), ddof=1) == \
            pytest.approx(np.std(w, ddof=1), rel=1e-9)
    assert np.isnan(thick[n_faces:]).all() and (n[n_faces:] == 0).all()      # faces without points: NaN, not 0


def test_fill_from_neighbours_is_linear_between_fixed_rows():
    from planner.scene_build import flat_wall

    wall = flat_wall(width=1.0, height=1.0, x=1.5, face_area_cm2=20.0)
    cen = wall.triangles_center
    fixed = (cen[:, 1] < -0.45) | (cen[:, 1] > 0.45)
    v = np.where(fixed, np.where(cen[:, 1] < 0, 0.02, 0.06), np.nan)
    lone = np.zeros(len(cen), bool)
    out = M.fill_from_neighbours(wall.faces, v, ~fixed)
    inner = ~fixed & (np.abs(cen[:, 1]) < 0.3)
    fit = np.polyfit(cen[inner, 1], out[inner], 1)
    assert fit[0] == pytest.approx(0.04 / 0.92, rel=0.1) and fit[1] == pytest.approx(0.04, abs=1e-3)
    assert np.corrcoef(cen[inner, 1], out[inner])[0, 1] > 0.85
    assert np.all((out[~fixed] > 0.02) & (out[~fixed] < 0.06))           # a membrane: no over- or undershoot
    assert np.isfinite(out).all() and (out[fixed] == v[fixed]).all()
    assert np.isnan(M.fill_from_neighbours(wall.faces, np.full(len(cen), np.nan), ~lone)).all()   # nothing to hold


def test_unmeasured_faces_are_nan_never_zero(scan_pair):
    from planner.scan import read_scan, tunnel_mesh

    before, _ = read_scan(os.path.join(scan_pair["dir"], "before.ply"))
    after, _ = read_scan(os.path.join(scan_pair["dir"], "after.ply"))
    mesh, _ = tunnel_mesh(before, 9.0, name="before")
    shadow = (after[:, 1] > -0.3) & (after[:, 1] < 0.0) & (after[:, 0] > 1.0)
    layer = M.measure_layer(mesh, after[~shadow], M.MeasureSpec())
    cen, _, _ = M.face_frames(mesh.vertices, mesh.faces)
    inside = (cen[:, 1] > -0.25) & (cen[:, 1] < -0.05) & (cen[:, 0] > 1.1)
    assert inside.sum() > 100
    assert np.isnan(layer.thickness_m[inside]).all() and (layer.flag[inside] == M.UNMEASURED).all()
    assert np.isnan(layer.sigma_m[inside]).all() and (layer.n_points[inside] < 4).all()
    assert np.isfinite(layer.thickness_m[~inside & (cen[:, 1] < -0.5)]).mean() > 0.98


# ------------------------------------------------------------------------------------------ bad input
def test_bad_input_gets_one_line(scan_pair, tmp_path):
    from planner.scan_write import write_ply_points
    from planner.scan import read_scan

    d = scan_pair["dir"]
    before, after = os.path.join(d, "before.ply"), os.path.join(d, "after.ply")
    pts, _ = read_scan(after)
    write_ply_points(tmp_path / "far.ply", pts + [0.0, 30.0, 0.0])
    rc, _, se = call(["measure", "--before", before, "--after", tmp_path / "far.ply", "--out", tmp_path / "o1"])
    assert_one_error_line(rc, se, "do not overlap")
    rc, _, se = call(["measure", "--before", before, "--after", after, "--reference-y", "30,40",
                      "--out", tmp_path / "o3"])
    assert_one_error_line(rc, se, "registration reference", "no measured face")
    write_ply_points(tmp_path / "no_floor.ply", pts[pts[:, 2] > 0.5])          # the after scan missed the floor
    rc, _, se = call(["measure", "--before", before, "--after", tmp_path / "no_floor.ply", "--out", tmp_path / "o2"])
    assert_one_error_line(rc, se, "registration reference", "no measured face")
    rng = np.random.default_rng(1)
    plane = np.column_stack([rng.uniform(-3, 3, 50_000), rng.uniform(-1, 1, 50_000), rng.normal(0, 0.003, 50_000)])
    write_ply_points(tmp_path / "plane.ply", plane)
    rc, _, se = call(["measure", "--before", tmp_path / "plane.ply", "--after", after, "--out", tmp_path / "o4"])
    assert_one_error_line(rc, se, "not a tunnel")
    rc, _, se = call(["measure", "--before", before, "--after", after, "--radius-m", "0", "--out", tmp_path / "o5"])
    assert_one_error_line(rc, se, "--radius-m")
    rc, _, se = call(["measure", "--before", before, "--after", os.path.join(scan_pair["run"], "mesh.ply"),
                      "--out", tmp_path / "o6"])
    assert_one_error_line(rc, se, "is a mesh")
    rc, _, se = call(["measure", "--before", os.path.join(scan_pair["mm"], "before.ply"), "--after",
                      os.path.join(scan_pair["mm"], "after.ply"), "--out", tmp_path / "o7"])
    assert_one_error_line(rc, se, "use --units mm")
    assert not any(os.path.exists(tmp_path / f"o{i}" / "measure.json") for i in range(1, 8))


def test_misregistered_scans_are_refused(scan_pair, tmp_path):
    rc, _, se = call(["scan", "synth", "--layer", scan_pair["run"], "--stations", "1", "--spacing-m", "0.02",
                      "--formats", "ply", "--misregister-mm", "15", "--misregister-deg", "0.3", "--out", tmp_path / "s"])
    assert rc == 0, se
    rc, _, se = call(["measure", "--before", tmp_path / "s" / "before.ply", "--after", tmp_path / "s" / "after.ply",
                      "--out", tmp_path / "m"])
    assert_one_error_line(rc, se, "misregistered", "reference region")
    rc, _, se = call(["measure", "--before", tmp_path / "s" / "before.ply", "--after", tmp_path / "s" / "after.ply",
                      "--registration-limit-mm", "none", "--out", tmp_path / "m2"])
    assert rc == 0, se


# ------------------------------------------------------------------------------------------ requirements
def test_compliance_on_the_measured_layer_equals_that_on_the_true_one(scan_pair, measured, tmp_path):
    """`measure --require bane-nor --design czech-single-160`: per rule, pass/fail on the measured layer equals
    that on the exact layer (planner.compliance on the same faces), the per-m² minimum within 2 mm of the
    exact one; the 1 cm patch is a failing patch at its place (y 0.3..0.6 m, θ 1.4 rad) with a missing volume
    near the exact one; compliance.json, thickness.parquet's failing/target columns and measure.json agree."""
    import pandas as pd

    from planner.compliance import compliance
    from planner.design_line import design_polyline, overbreak_m
    from shotsim.goal import DesignLine, Goal

    d = scan_pair["dir"]
    out = tmp_path / "judged"
    rc, so, se = call(["measure", "--before", os.path.join(d, "before.ply"), "--after", os.path.join(d, "after.ply"),
                       "--require", "bane-nor", "--design", "czech-single-160", "--design-thickness", "2",
                       "--out", out])
    assert rc == 0, se
    assert "require  FAIL: mean ≥ 6 cm:" in so and "tight spots" in so
    mesh, t, doc = _load(out)
    with open(out / "compliance.json") as fh:
        comp = json.load(fh)
    assert doc["compliance"]["passes"] is False and "patches" not in doc["compliance"]["rules"][0]
    assert doc["files"][-2:] == ["compliance.json", "measure.json"]
    df = pd.read_parquet(out / "thickness.parquet")
    cen, _, area = M.face_frames(mesh.vertices, mesh.faces)
    wall = df["judged"].to_numpy()
    ch = face_chart(cen, doc["axis_xz_m"])
    goal = Goal.preset("bane-nor")
    for g in (goal, Goal.parse("mean>=4.5cm,min>=0.5cm/m2,p10>=3cm"), Goal.parse("min>=2cm/m2"),
              Goal.parse("p5>=2cm")):
        meas = compliance(g, t, mesh.faces, area, ch, judged=wall)
        true = compliance(g, _truth(mesh, scan_pair), mesh.faces, area, ch, judged=wall)
        assert [r["pass"] for r in meas["rules"]] == [r["pass"] for r in true["rules"]], g.describe()
        for rm, rt in zip(meas["rules"], true["rules"]):
            assert rm["actual"] == pytest.approx(rt["actual"], abs=0.2), rm["rule"]       # cm
    true = compliance(goal, _truth(mesh, scan_pair), mesh.faces, area, ch, judged=wall)
    assert [r["pass"] for r in comp["rules"]] == [False, False] == [r["pass"] for r in true["rules"]]
    assert comp["stats"]["m2_min_cm"] == pytest.approx(true["stats"]["m2_min_cm"], abs=0.2)
    thin = Goal.parse("min>=2cm")
    meas = compliance(thin, t, mesh.faces, area, ch, judged=wall)["rules"][0]
    exact = compliance(thin, _truth(mesh, scan_pair), mesh.faces, area, ch, judged=wall)["rules"][0]
    def at_crown(patches):                      # the 1 cm patch (the other patches: the layer's taper to the floor)
        (p,) = [p for p in patches if 0.3 <= p["y_m"] <= 0.6 and abs(np.radians(p["theta_deg"]) - 1.4) < 0.1]
        return p
    pm, pt = at_crown(meas["patches"]), at_crown(exact["patches"])
    assert pm["thinnest_cm"] == pytest.approx(1.0, abs=0.4) and pm["area_m2"] == pytest.approx(pt["area_m2"], rel=0.25)
    assert pm["missing_m3"] == pytest.approx(pt["missing_m3"], rel=0.25)
    ob = overbreak_m(cen, design_polyline(DesignLine("czech-single-160")))
    np.testing.assert_allclose(df["overbreak_m"], ob, atol=1e-6)                  # mesh.ply is float32
    np.testing.assert_allclose(df["target_cm"], np.maximum(4.0, 100 * ob + 2.0), atol=1e-4)
    assert "failing_faces" not in comp["rules"][0]                   # a mean has no failing faces: the per-m² min has
    assert df["failing"].to_numpy().sum() == comp["rules"][1]["failing_faces"] > 0
    assert comp["design"]["overbreak_max_cm"] > 5.0 and comp["design"]["design_thickness_cm"] == 2.0
    from results.report import measure_html                 # the HTML report's section of this directory
    title, body = measure_html(str(out))
    assert title == "Measured layer: judged" and "the layer <b>FAILS</b>" in body and "Failing patches" in body
    assert "min ≥ 4 cm per m2" in body and "tight spot" in body and body.count("data:image/png;base64,") == 1
    assert f"{doc['layer']['volume_m3']:.3f}".rstrip("0") in body


def test_bad_requirements_get_one_line(scan_pair, tmp_path):
    d = scan_pair["dir"]
    base = ["measure", "--before", os.path.join(d, "before.ply"), "--after", os.path.join(d, "after.ply")]
    for extra, needle in ((["--require", "mean>=6cn"], "bad rule"), (["--require", "below_target<=0.1"],
                          "needs a design line"), (["--design", "oval"], "unknown design profile"),
                          (["--design-thickness", "3"], "needs --design"),
                          (["--design", "horseshoe", "--design-thickness", "-1"], "design-thickness"),
                          (["--require", str(tmp_path / "none.toml")], "cannot read the requirement file")):
        rc, _, se = call(base + extra + ["--out", tmp_path / "o"])
        assert_one_error_line(rc, se, needle)
    assert not os.path.exists(tmp_path / "o" / "measure.json")
