"""`shotsim simulate`'s lining (issue 12): metrics.json's `lining` object equals shotsim.lining on the written
heightmap, `--increment DY` fixes it, `--sections N --increment DY` reports the lining over the middle period
of the exact run and it equals the prediction from one section within the issue's tolerance (0.03 nstd, 3 %
mean), and the bad increments get one error line. A 2 m tunnel with 40 cm² faces (the raster cell follows
the coarser faces, shotsim.lining.raster_cell)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from cli_util import assert_one_error_line, cache, call, coarse_mesh, work  # noqa: F401 (fixtures)
from shotsim.device import to_sorted_order
from shotsim.goal import judged_wall

SET = ["--path", "straight-circles", "--speed", 0.4, "--radius", 0.2, "--frequency", 3, "--points-per-circle", 8]
LINING_KEYS = {"increment_m", "mean_cm", "std_cm", "nstd", "max_cm", "coverage", "min_cm", "p5_cm",
               "advance_m_per_min", "concrete_m3_per_m", "in_place_m3_per_m", "meets_goal", "mean_gap_cm",
               "coverage_gap", "fixed", "increments"}


def simulate(work, name, *extra):
    out = work / name
    rc, stdout, err = call(["simulate", *SET, "--out", out, *extra])
    assert rc == 0, err
    return json.loads((out / "metrics.json").read_text()), stdout, out


@pytest.fixture(scope="module")
def mesh(coarse_mesh):
    return coarse_mesh[0]


def test_metrics_json_lining_equals_the_core(work, mesh):
    from planner.scene_cache import load_scene_for
    from shotsim import Simulator
    from shotsim.lining import (advance_m_per_min, choose_increment, default_increments, lining_metrics,
                                lining_plan, lining_reach)

    m, stdout, out = simulate(work, "one", "--mesh", mesh)
    lin = m["lining"]
    assert set(lin) == LINING_KEYS and lin["fixed"] is False
    assert "lining   increment " in stdout
    assert lin["increments"] == pytest.approx(default_increments(m["section_width_m"]).tolist())
    sim = Simulator(load_scene_for(str(mesh))[0])
    h = to_sorted_order(sim.dev, np.load(out / "heightmap.npy"))
    plan = lining_plan(sim, np.array(lin["increments"]), centre_m=0.0,
                       reach_m=lining_reach(m["section_y_lo_m"], m["section_y_hi_m"], 0.0))
    best = choose_increment(lining_metrics(plan, h))
    assert lin["increment_m"] == pytest.approx(float(best["increment_m"]), abs=1e-6)
    for k in ("mean_cm", "std_cm", "nstd", "max_cm", "coverage", "min_cm", "p5_cm"):
        assert lin[k] == pytest.approx(float(best[k]), rel=1e-5), k
    assert 0 <= lin["min_cm"] <= lin["p5_cm"] <= lin["mean_cm"]
    assert lin["advance_m_per_min"] == pytest.approx(advance_m_per_min(lin["increment_m"], m["projection_time_s"]))
    assert lin["meets_goal"] == bool(best["meets_goal"]) and lin["meets_goal"]
    assert abs(lin["mean_cm"] - 5.0) <= 0.5 and lin["coverage"] >= 0.9
    # another goal picks another increment (the mean scales like 1 / increment)
    m2, _, _ = simulate(work, "one-8cm", "--mesh", mesh, "--target-mean-cm", 8)
    assert m2["lining"]["increment_m"] < lin["increment_m"] and abs(m2["lining"]["mean_cm"] - 8) <= 0.5


def test_sections_run_middle_equals_the_prediction(work, mesh):
    """5 sections at 0.3 m from y0 0.6: the run's middle is y = 0; the exact middle period against the
    prediction of the same command (its first section, at y0 0.6) and of a section simulated at y = 0."""
    m, stdout, out = simulate(work, "run", "--mesh", mesh, "--y0", 0.6, "--sections", 5, "--increment", 0.3,
                              "--require", "mean>=1cm,p5>=0.5cm,min>=0.2cm/m2,below_target<=0.5",
                              "--design", "czech-single-160", "--design-thickness", 1)
    pred, run = m["lining"], m["sections_run"]["lining"]
    assert pred["fixed"] is True and pred["increments"] == [0.3] and pred["increment_m"] == 0.3
    assert abs(run["centre_m"]) < 0.03 and run["increment_m"] == pytest.approx(0.3)
    assert json.loads((out / "sections" / "metrics.json").read_text())["lining"] == run
    assert "sections middle period (the run's lining)" in stdout
    mid, _, _ = simulate(work, "mid", "--mesh", mesh, "--increment", 0.3)
    for p in (pred, mid["lining"]):
        assert abs(p["nstd"] - run["nstd"]) <= 0.03, (p, run)
        assert abs(p["mean_cm"] / run["mean_cm"] - 1) <= 0.03, (p, run)
        assert abs(p["coverage"] - run["coverage"]) <= 0.01, (p, run)
    assert run["advance_m_per_min"] == pytest.approx(pred["advance_m_per_min"])
    _check_sections_compliance(mesh, out, m, stdout)


def _check_sections_compliance(mesh, out, m, stdout):
    """--require/--design on the --sections run: sections/compliance.json judges the middle period's faces;
    its statistics are the area-weighted ones of the written layer there, each rule's verdict is its value
    against its bound, the targets max(t_min, overbreak + D) with the overbreak of the exact profile."""
    from planner.design_line import design_polyline, overbreak_m
    from planner.mesh_io import load_mesh
    from shotsim.goal import DesignLine

    comp = json.loads((out / "sections" / "compliance.json").read_text())
    summ = m["sections_run"]["compliance"]
    assert summ["file"] == "sections/compliance.json" and summ["passes"] == comp["passes"]
    assert "require  " in stdout and "design   czech-single-160 + 1 cm" in stdout
    rock = load_mesh(str(mesh), check=False)
    h = np.load(out / "sections" / "heightmap.npy").astype(np.float64)
    cen, area = np.asarray(rock.triangles_center), np.asarray(rock.area_faces)
    lo, hi = comp["window_m"]
    assert hi - lo == pytest.approx(0.3) and abs(0.5 * (lo + hi)) < 0.03
    judged = judged_wall(cen[:, 2], 0.0) & (cen[:, 1] >= lo) & (cen[:, 1] <= hi)    # above the floor band
    st = comp["stats"]
    assert st["faces"] == int(judged.sum()) > 100
    assert st["mean_cm"] == pytest.approx(100 * np.average(h[judged], weights=area[judged]), rel=1e-5)
    assert st["min_cm"] == pytest.approx(100 * h[judged].min(), rel=1e-5, abs=1e-6)
    ob = overbreak_m(cen, design_polyline(DesignLine("czech-single-160")))
    tgt = np.maximum(0.2, 100 * ob + 1.0)
    below = area[judged][100 * h[judged] < tgt[judged]].sum() / area[judged].sum()
    assert st["below_target"] == pytest.approx(below, rel=1e-5)
    for r in comp["rules"]:
        v, b = r["actual"], r["value"]
        assert r["pass"] == (v >= b - 1e-12 if r["op"] == ">=" else v <= b + 1e-12), r
    assert comp["design"]["target_mean_cm"] == pytest.approx(np.average(tgt[judged], weights=area[judged]), rel=1e-6)


@pytest.mark.parametrize("extra, needle", [
    (["--increment", 0], "--increment must be > 0 m, got 0"),
    (["--increment", -0.4], "--increment must be > 0 m, got -0.4"),
    (["--increment", 1.99], "--increment 1.99 m is wider than the mesh allows"),
    (["--y0", 0.6, "--increment", 1.0], "--increment 1 m is wider than the mesh allows: one period around y 0.6 m"),
    (["--sections", 3], "--sections 3 needs --increment DY > 0"),
    (["--require", "min>=2cm"], "add --sections N"),
    (["--sections", 2, "--increment", 0.3, "--require", "below_target<=0.1"], "needs a design line"),
])
def test_bad_increment(work, mesh, extra, needle):
    rc, out, err = call(["simulate", *SET, "--mesh", mesh, "--out", work / "bad", *extra])
    assert_one_error_line(rc, err, needle)
    assert not (work / "bad" / "metrics.json").exists()
