"""shotsim_cli: `shotsim tunnel`, `shotsim simulate` (files, JSON, scene cache, parameters) and the error
contract (one `shotsim: error:` line on stderr, exit 2, no traceback).

Fast: every simulation is `straight` at 0.5 m/s on a 2 m tunnel with 40 cm² faces (one JIT compilation for
the whole module), run in-process through `main(argv)`; two runs go through the installed console script.
"""
from __future__ import annotations

import contextlib
import html as html_mod
import io
import json
import math
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from cli_util import assert_one_error_line, cache, call, coarse_mesh, work  # noqa: F401 (fixtures)

STEP_COLUMNS = ["t_s", "tcp_x", "tcp_y", "tcp_z", "axis_x", "axis_y", "axis_z", "nozzle_x", "nozzle_y",
                "nozzle_z", "volume_m3"]
METRICS_KEYS = {"params", "steps", "projection_time_s", "section_width_m", "section_y_lo_m", "section_y_hi_m",
                "section_bounds_m", "sections", "profile", "mesh", "shotsim_version", "lining", "ledger"}
LINING_KEYS = {"increment_m", "mean_cm", "std_cm", "nstd", "max_cm", "coverage", "advance_m_per_min",
               "concrete_m3_per_m", "in_place_m3_per_m"}
PARTS = ("1/3", "2/3", "3/3")
FIVE = {"mean_cm", "std_cm", "nstd", "max_cm", "coverage"}
FAST = ["--path", "straight", "--speed", "0.5"]


@pytest.fixture(scope="module")
def coarse(coarse_mesh):
    return coarse_mesh


@pytest.fixture(scope="module")
def first(coarse, work):
    """The first simulate on the coarse mesh (builds and caches the scene, compiles)."""
    out_dir = work / "run1"
    rc, out, err = call(["simulate", "--mesh", coarse[0], *FAST, "--out", out_dir])
    assert rc == 0, err
    return out_dir, out


# ------------------------------------------------------------------------------------------ tunnel
def test_tunnel_writes_loadable_mesh(coarse):
    from planner.mesh_io import load_mesh

    path, out = coarse
    mesh = load_mesh(path)
    lines = out.splitlines()
    assert len(lines) == 1
    assert f"{len(mesh.faces)} faces" in lines[0] and f"{len(mesh.vertices)} vertices" in lines[0]
    assert "cm²" in lines[0] and str(path) in lines[0]
    y = mesh.vertices[:, 1]
    assert math.isclose(y.min(), -1.0) and math.isclose(y.max(), 1.0)


def test_tunnel_obj_and_bad_extension(work):
    from planner.mesh_io import load_mesh

    rc, out, err = call(["tunnel", "--out", work / "sub" / "t.obj", "--length", 1, "--face-area-cm2", 200,
                         "--profile", "horseshoe", "--seed", 3])
    assert rc == 0, err
    assert len(load_mesh(work / "sub" / "t.obj").faces) > 0
    rc, _, err = call(["tunnel", "--out", work / "t.xyz", "--length", 1])
    assert_one_error_line(rc, err)
    assert "unsupported mesh format" in err
    rc, _, err = call(["tunnel", "--out", work / "t2.ply", "--length", -1])
    assert_one_error_line(rc, err)


def test_tunnel_json_summary(work):
    from planner.mesh_io import load_mesh

    out = work / "j.ply"
    rc, stdout, err = call(["tunnel", "--out", out, "--length", 1, "--face-area-cm2", 200, "--seed", 2, "--json"])
    assert rc == 0 and err == "", err
    s = json.loads(stdout)                                    # stdout is one JSON object
    mesh = load_mesh(out)
    assert s["out"] == str(out) and s["faces"] == len(mesh.faces) and s["vertices"] == len(mesh.vertices)
    assert s["face_area_cm2_mean"] == pytest.approx(mesh.area_faces.mean() * 1e4, rel=1e-6)
    assert (s["length_m"], s["seed"], s["profile"]) == (1.0, 2, "czech-single-160")


# ------------------------------------------------------------------------------------------ simulate
def test_simulate_writes_every_file(first, coarse):
    import pyarrow.parquet as pq
    import trimesh

    from results.export import read_ply_vertex_property
    from shotsim import Trajectory

    out_dir, out = first
    for name in ("metrics.json", "steps.parquet", "heightmap.npy", "mesh.ply", "shotcrete.ply", "heightmap.png",
                 "profile.png"):
        assert (out_dir / name).is_file(), name
    for name in ("heightmap.png", "profile.png"):
        assert (out_dir / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    m = json.loads((out_dir / "metrics.json").read_text())
    assert set(m) == METRICS_KEYS
    assert LINING_KEYS <= set(m["lining"]) and m["lining"]["increment_m"] > 0
    assert m["params"] == Trajectory(path="straight", speed=0.5).to_dict()
    assert set(m["sections"]) == set(PARTS) and set(m["section_bounds_m"]) == set(PARTS)
    for p in PARTS:
        assert set(m["sections"][p]) == FIVE
        assert all(isinstance(v, float) and math.isfinite(v) for v in m["sections"][p].values())
        lo, hi = m["section_bounds_m"][p]
        assert lo < hi
    assert m["section_bounds_m"]["1/3"][0] > m["section_bounds_m"]["2/3"][0] > m["section_bounds_m"]["3/3"][0]
    assert m["section_bounds_m"]["3/3"] == [m["section_y_lo_m"], m["section_y_hi_m"]]   # one quantity, one name
    assert math.isclose(m["section_bounds_m"]["3/3"][1] - m["section_bounds_m"]["3/3"][0], m["section_width_m"],
                        rel_tol=1e-6)
    assert 0 < m["sections"]["3/3"]["coverage"] <= 1 and m["sections"]["3/3"]["mean_cm"] > 0
    assert len(m["profile"]["arc_m"]) == len(m["profile"]["thickness_cm"]) > 10
    assert max(m["profile"]["thickness_cm"]) > 0
    # the concrete ledger: the steps' volumes pumped, per metre at the lining's increment (the lining's columns)
    led, lin = m["ledger"], m["lining"]
    assert led["source"] == "planned" and abs(led["balance"]) < 1e-9
    assert led["pumped_m3"] == pytest.approx(sum(pq.read_table(out_dir / "steps.parquet").column("volume_m3")
                                                 .to_pylist()), rel=1e-5)
    assert led["per_metre"]["increment_m"] == lin["increment_m"]
    assert lin["concrete_m3_per_m"] == pytest.approx(led["pumped_m3"] / lin["increment_m"], rel=1e-12)
    assert lin["in_place_m3_per_m"] == pytest.approx(led["in_place_m3"] / lin["increment_m"], rel=1e-12)
    assert set(led["zones"]) == {"invert", "walls", "crown"} and led["co2_kg_per_m3"] == 475.0

    mesh = trimesh.load(out_dir / "mesh.ply", process=False)
    nf = len(mesh.faces)
    assert m["mesh"]["faces"] == nf and len(m["mesh"]["sha256"]) == 64
    assert m["mesh"]["path"] == os.path.abspath(coarse[0]) and m["mesh"]["units"] == "m"
    h = np.load(out_dir / "heightmap.npy")
    assert h.shape == (nf,) and h.dtype == np.float32
    assert np.all(np.isfinite(h)) and h.min() >= 0
    assert h.max() * 100 >= m["sections"]["3/3"]["max_cm"] * (1 - 1e-6)

    table = pq.read_table(out_dir / "steps.parquet")
    assert table.column_names == STEP_COLUMNS
    st = {c: table.column(c).to_numpy() for c in STEP_COLUMNS}
    n = m["steps"]
    assert len(st["t_s"]) == n > 100
    assert np.allclose(st["t_s"], 0.2 * np.arange(1, n + 1))
    tcp = np.stack([st["tcp_x"], st["tcp_y"], st["tcp_z"]], -1)
    axis = np.stack([st["axis_x"], st["axis_y"], st["axis_z"]], -1)
    nozzle = np.stack([st["nozzle_x"], st["nozzle_y"], st["nozzle_z"]], -1)
    assert np.allclose(np.linalg.norm(axis, axis=1), 1.0, atol=1e-5)
    assert np.allclose(nozzle, tcp - 1.5 * axis, atol=1e-9)
    assert np.all(np.abs(tcp[:, 1]) < 0.01)                  # a straight path at y0 = 0
    P, d, q = 3.0, 2.0 / 3.0, 0.004                           # pump: 4 L/s on 2/3 of a 3 s period
    t = n * 0.2
    assert math.isclose(st["volume_m3"].sum(), q * (math.floor(t / P) * d * P + min(t % P, d * P)),
                        rel_tol=1e-4)
    assert math.isclose(m["projection_time_s"], n * 0.2, abs_tol=0.21)

    shot = trimesh.load(out_dir / "shotcrete.ply", process=False)
    assert len(shot.vertices) == len(mesh.vertices) and len(shot.faces) == nf
    vt = read_ply_vertex_property(out_dir / "shotcrete.ply", "thickness_m")
    assert vt.shape == (len(mesh.vertices),) and vt.max() > 0

    for p in PARTS:
        assert p in out
    assert "wall time" in out and str(out_dir) in out


def test_second_run_hits_scene_cache_and_json(first, coarse, work, cache, monkeypatch):
    import planner.scene_build

    files = sorted(cache.glob("mesh-scene-*.npz"))
    assert len(files) == 1
    mtime = files[0].stat().st_mtime_ns

    def no_build(*a, **kw):
        raise AssertionError("scene rebuilt despite the cache")

    monkeypatch.setattr(planner.scene_build, "scene_from_mesh_file", no_build)
    rc, out, err = call(["simulate", "--mesh", coarse[0], *FAST, "--out", work / "run2"])
    assert rc == 0, err
    assert "from cache" in out
    rc, out, err = call(["simulate", "--mesh", coarse[0], *FAST, "--out", work / "run3", "--json"])
    assert rc == 0, err
    assert sorted(cache.glob("mesh-scene-*.npz")) == files and files[0].stat().st_mtime_ns == mtime
    printed = json.loads(out)                                 # stdout holds the JSON and nothing else
    on_disk = json.loads((work / "run3" / "metrics.json").read_text())
    assert printed == on_disk
    first_m = json.loads((first[0] / "metrics.json").read_text())
    assert on_disk == first_m                                 # same inputs, same results
    assert np.array_equal(np.load(work / "run3" / "heightmap.npy"), np.load(first[0] / "heightmap.npy"))


def test_simulate_progress_bar_and_quiet(first, coarse, work, monkeypatch):
    """--progress draws the bar over the runs into a non-terminal stderr; -q (even with --progress) prints the
    metric table only, no notes and no bar."""
    monkeypatch.delenv("SHOTSIM_PROGRESS", raising=False)
    rc, out, err = call(["simulate", "--mesh", coarse[0], *FAST, "--out", work / "run4", "--progress"])
    assert rc == 0, err
    assert "simulate: 100%" in err and "1/1" in err and "done" in err
    rc, out, err = call(["simulate", "--mesh", coarse[0], *FAST, "--out", work / "run5", "-q", "--progress"])
    assert rc == 0 and err == "", err
    assert out.splitlines()[0].startswith("section") and "scene" not in out and "simulate " not in out
    assert json.loads((work / "run5" / "metrics.json").read_text()) == json.loads((first[0] / "metrics.json")
                                                                                   .read_text())


def test_view_json_summary(first, tmp_path):
    """`shotsim view --json`: one JSON object naming the page it wrote and what it drew."""
    import trimesh

    page = tmp_path / "v.html"
    rc, stdout, err = call(["view", first[0], "--out", page, "--json"])
    assert rc == 0, err
    s = json.loads(stdout)
    assert s["out"] == str(page) and s["bytes"] == page.stat().st_size and s["kind"] == "simulate"
    assert s["faces_total"] == len(trimesh.load(first[0] / "mesh.ply", process=False).faces)
    assert 0 < s["faces_drawn"] <= s["faces_cropped"] <= s["faces_total"] and s["vmax_cm"] > 0


def test_units_mm_converts(first, work):
    import trimesh

    from planner.mesh_io import load_mesh

    mesh = load_mesh(work / "coarse.ply")
    mm = work / "coarse_mm.ply"
    trimesh.Trimesh(mesh.vertices * 1000.0, mesh.faces, process=False).export(mm)
    rc, _, err = call(["simulate", "--mesh", mm, *FAST, "--out", work / "mm_bad"])
    assert_one_error_line(rc, err)
    assert "mm" in err
    rc, out, err = call(["simulate", "--mesh", mm, "--units", "mm", *FAST, "--out", work / "mm", "--json"])
    assert rc == 0, err
    m = json.loads(out)
    ref = json.loads((first[0] / "metrics.json").read_text())
    assert m["mesh"]["units"] == "mm" and m["mesh"]["faces"] == ref["mesh"]["faces"]
    assert math.isclose(m["sections"]["3/3"]["mean_cm"], ref["sections"]["3/3"]["mean_cm"], rel_tol=0.02)


def test_params_file_and_precedence(work):
    from shotsim_cli.main import build_parser
    from shotsim_cli.params import trajectory_from_args

    def traj(*argv):
        argv = ["simulate", "--out", str(work / "x"), *map(str, argv)]
        return trajectory_from_args(build_parser(argv).parse_args(argv))

    p = work / "p.json"
    p.write_text(json.dumps({"path": "zigzag-circles", "speed": 0.3, "h_dist": 0.2, "v_dist": 0.1,
                             "points_per_circle": 12}))
    t = traj("--params", p, "--speed", 0.4, "--frequency", 3)
    assert (t.path, t.speed, t.frequency, t.h_dist, t.v_dist, t.points_per_circle) == \
        ("zigzag-circles", 0.4, 3.0, 0.2, 0.1, 12)
    assert t.radius == 0.35 and t.dt == 0.2                  # Trajectory defaults
    mj = work / "metrics_like.json"
    mj.write_text(json.dumps({"params": dict(t.to_dict()), "steps": 3, "sections": {}}))
    assert traj("--params", mj) == t                          # a metrics.json works as --params
    assert traj("--points-per-circle", 8).points_per_circle == 8


def test_flags_follow_trajectory_fields():
    import dataclasses

    from shotsim import Trajectory
    from shotsim_cli.main import build_parser

    argv = ["simulate", "--out", "x"]
    args = build_parser(argv).parse_args(argv)
    for f in dataclasses.fields(Trajectory):
        assert hasattr(args, f.name) and getattr(args, f.name) is None
    rc, help_text, _ = call(["simulate", "--help"])
    assert rc == 0
    for f in dataclasses.fields(Trajectory):
        assert "--" + f.name.replace("_", "-") in help_text


# ------------------------------------------------------------------------------------------ errors
def _bad_meshes(work, coarse_path):
    import trimesh

    from planner.mesh_io import load_mesh

    mesh = load_mesh(coarse_path)
    (work / "empty.ply").write_bytes(b"")
    v = mesh.vertices.copy()
    v[5] = np.nan
    trimesh.Trimesh(v, mesh.faces, process=False).export(work / "nan.ply")
    (work / "quad.off").write_text("OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n")
    c = mesh.triangles_center
    keep = ~((np.abs(c[:, 1]) < 0.15) & (c[:, 2] > 6.5))
    trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False).export(work / "hole.ply")


BAD = {
    "empty mesh": (["--mesh", "empty.ply"], "empty"),
    "nan vertices": (["--mesh", "nan.ply"], "NaN"),
    "quad mesh": (["--mesh", "quad.off"], "triangles"),
    "mesh with a hole": (["--mesh", "hole.ply"], "hole"),
    "missing mesh": (["--mesh", "missing.ply"], "missing.ply"),
    "negative speed": (["--mesh", "coarse.ply", "--path", "straight", "--speed", "-0.5"], "speed"),
    "radius 0": (["--mesh", "coarse.ply", "--path", "straight-circles", "--radius", "0"], "radius"),
    "zigzag without h_dist": (["--mesh", "coarse.ply", "--path", "zigzag"], "h_dist"),
    "path leaves the wall": (["--mesh", "coarse.ply", *FAST, "--y0", "5"], "leaves the wall"),
    "path partly off the mesh": (["--mesh", "coarse.ply", "--y0", "0.9"], "leaves the wall"),
    "unknown params key": (["--mesh", "coarse.ply", "--params", "unknown.json"], "bogus"),
    "params not json": (["--mesh", "coarse.ply", "--params", "empty.ply"], "JSON"),
    "bad flag value": (["--speed", "fast"], "--speed"),
    "unknown flag": (["--sped", "0.5"], "--sped"),
    "bad path type": (["--path", "spiral"], "spiral"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_error_line(case, first, work):
    if not (work / "empty.ply").exists():
        _bad_meshes(work, work / "coarse.ply")
        (work / "unknown.json").write_text(json.dumps({"speed": 0.5, "bogus": 1}))
    argv, needle = BAD[case]
    argv = [str(work / a) if a.endswith((".ply", ".off", ".json")) else a for a in argv]
    rc, _, err = call(["simulate", *argv, "--out", work / "bad" / "out"])
    assert_one_error_line(rc, err)
    assert needle in err
    assert not (work / "bad").exists()                        # a failed run creates no output directory


def test_missing_command_and_out():
    rc, _, err = call([])
    assert_one_error_line(rc, err)
    rc, _, err = call(["simulate", "--path", "straight"])
    assert_one_error_line(rc, err)
    assert "--out" in err
    rc, out, err = call(["--help"])
    assert rc == 0 and "simulate" in out and "tunnel" in out


INTERNAL = "(a bug in shotsim, not in your input: rerun with SHOTSIM_DEBUG=1 for the traceback)"


def test_internal_error_is_one_line(monkeypatch, work):
    import shotsim_cli.tunnel_cmd

    def boom(args):
        raise RuntimeError("kaboom\nsecond line")

    monkeypatch.setattr(shotsim_cli.tunnel_cmd, "run", boom)
    monkeypatch.delenv("SHOTSIM_DEBUG", raising=False)
    rc, _, err = call(["tunnel", "--out", work / "never.ply"])
    assert rc == 1
    assert err.splitlines() == [f"shotsim: internal error: RuntimeError: kaboom second line {INTERNAL}"]


def test_internal_value_error_exits_1_and_bad_input_exits_2(monkeypatch, work):
    """A ValueError raised inside the library (a bug, not the user's input) is an internal error: exit 1 and the
    internal-error line, with the traceback under SHOTSIM_DEBUG=1; an InputError with the same text, and a
    real bad input of the same command, exit 2 with the `error:` line."""
    import planner.tunnel
    from shotsim.errors import InputError

    def bad_math(*a, **kw):
        raise ValueError("operands could not be broadcast together with shapes (3,) (4,)")

    monkeypatch.delenv("SHOTSIM_DEBUG", raising=False)
    monkeypatch.setattr(planner.tunnel, "make_tunnel", bad_math)
    rc, _, err = call(["tunnel", "--out", work / "never.ply"])
    assert rc == 1
    assert err.splitlines() == ["shotsim: internal error: ValueError: operands could not be broadcast together "
                                f"with shapes (3,) (4,) {INTERNAL}"]
    monkeypatch.setenv("SHOTSIM_DEBUG", "1")
    rc, _, err = call(["tunnel", "--out", work / "never.ply"])
    assert rc == 1 and "Traceback" in err and "bad_math" in err and err.splitlines()[-1].endswith(INTERNAL)
    monkeypatch.delenv("SHOTSIM_DEBUG")

    def bad_input(*a, **kw):
        raise InputError("operands could not be broadcast together with shapes (3,) (4,)")

    monkeypatch.setattr(planner.tunnel, "make_tunnel", bad_input)
    rc, _, err = call(["tunnel", "--out", work / "never.ply"])
    assert_one_error_line(rc, err)
    assert err == "shotsim: error: operands could not be broadcast together with shapes (3,) (4,)\n"
    monkeypatch.undo()
    rc, _, err = call(["tunnel", "--out", work / "never.ply", "--length", "-1"])
    assert_one_error_line(rc, err)
    assert "tunnel length must be a positive number" in err and not (work / "never.ply").exists()


# ------------------------------------------------------------------------------------------ console script
def _console_script():
    exe = os.path.join(os.path.dirname(sys.executable), "shotsim")
    if not os.access(exe, os.X_OK):
        pytest.skip("console script `shotsim` not installed next to the interpreter")
    return exe


@pytest.mark.parametrize("argv,needle", [
    (["simulate", "--mesh", "does-not-exist.ply", "--out", "o"], "does-not-exist.ply"),
    (["simulate", "--path", "straight-circles", "--radius", "0", "--out", "o"], "radius"),
])
def test_console_script_errors(argv, needle, tmp_path):
    r = subprocess.run([_console_script(), *argv], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, SHOTSIM_CACHE=str(tmp_path / "cache")))
    assert r.returncode == 2, r.stderr
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("shotsim: error: ") and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr


# ------------------------------------------------------------------------------------------ demo
# two sets of Table 1 (its fixed dt 0.2 s and 16 points per circle are the defaults), of the circles the full
# demo chooses (r 0.1 m, 6 circles/m): the run's own first pass meets the site's requirement
# (demo_loop.SITE_REQUIRE) as the full demo's does; with r 0.5 m, 5 circles/m its thinnest m² misses it already
DEMO_GRID = """path = "straight-circles"
[vary]
speed = [0.4, 0.5]
radius = [0.1]
frequency = [6]
"""


@pytest.mark.slow
def test_demo_end_to_end(tmp_path, monkeypatch, cache):
    """make demo on a two-set subset of Table 1: sweep -> choice by the executed lining (--executable 5: both
    sets) -> a run of sections at the chosen increment planned -> emulator over loopback -> planned and
    executed run simulated -> the site's loop (stand-in tunnel, scans, measure, calibrate, touch-up) -> report;
    summary.json holds chosen, planned and executed, and the executed lining is within 5 % (mean) and 0.03
    (nstd) of the planned one; its `loop` as _check_demo_loop says."""
    from shotsim_cli import demo

    (tmp_path / "grid.toml").write_text(DEMO_GRID)
    monkeypatch.setenv("SHOTSIM_RUNS", str(tmp_path))
    monkeypatch.setenv("SHOTSIM_DEMO_GRID", str(tmp_path / "grid.toml"))
    out_s, err_s = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out_s), contextlib.redirect_stderr(err_s):
        rc = demo.main()
    assert rc == 0, err_s.getvalue()
    d = tmp_path / "demo"
    best = json.loads((d / "best.json").read_text())
    s = json.loads((d / "summary.json").read_text())
    ex = best["executable"]
    assert ex["candidates"] == 2 and ex["meets_goal"] and s["executable"] == ex
    assert ex["increment_m"] == best["lining"]["increment_m"]
    _check_demo_schedule(d, best, s)
    # chosen: the params and the increment of the set that ran (scheduled when the schedule won, else constant)
    ran = json.loads((d / "schedule.json").read_text()) if s["schedule"]["used"] else best
    assert s["chosen"]["increment_m"] == ran["lining"]["increment_m"]
    assert {k: s["chosen"][k] for k in ran["params"]} == ran["params"]
    run = s["run"]
    from results.executable import RUN_MIN_M
    assert run["sections"] * run["increment_m"] >= RUN_MIN_M - 1e-9
    plan = json.loads((d / "plan" / "plan.json").read_text())
    assert len(plan["sections"]) == run["sections"] and plan["params"]["speed"] == ran["params"]["speed"]
    assert plan["sections"][0]["y0"] == pytest.approx(run["y0_first_m"])
    assert plan["params"].get("speed_knots", []) == ran["params"].get("speed_knots", [])
    assert ("speed_schedule" in plan) == bool(ran["params"].get("speed_knots")) and \
        s["schedule"]["plan_speed_schedule"] == plan.get("speed_schedule")
    for side in ("planned", "executed"):
        assert set(s[side]) >= {"projection_time_s", "section", "lining"}
        assert set(s[side]["section"]) >= {"mean_cm", "nstd", "coverage"}
        assert set(s[side]["lining"]) >= {"mean_cm", "std_cm", "nstd", "max_cm", "coverage", "increment_m",
                                          "advance_m_per_min"}
    p, e = s["planned"]["lining"], s["executed"]["lining"]
    assert abs(e["mean_cm"] / p["mean_cm"] - 1.0) < 0.05 and abs(e["nstd"] - p["nstd"]) < 0.03     # the must-show
    # the planned run's middle period as `simulate --sections` reports it
    sec = json.loads((d / "simulate" / "sections" / "metrics.json").read_text())
    assert sec["lining"]["nstd"] == pytest.approx(p["nstd"], abs=0.005)   # (its window: the middle of the bounds)
    from robot_link.emulator import read_log
    log = read_log(str(d / "executed.csv"))
    assert log["spray"].any() and s["emulator"]["executed"] == s["emulator"]["points"] == len(plan["targets"])
    html = (d / "report.html").read_text()
    assert "planned and executed run side by side" in html and "Executed-aware choice" in html
    # the page opens with what the robot runs (the set after the schedule step), then the sweep's own best
    first = html.index("<h2>The answer: what the robot runs</h2>")
    sweep_best = html.index("<h2>The sweep&#x27;s best")                    # (the heading HTML-escaped)
    assert first < sweep_best and html.index("<h2>") == first
    lead = html[first:sweep_best]
    assert f"run_id {s['chosen']['run_id']}" in lead and f"the <b>{s['schedule']['set']}</b> set" in lead
    assert f"<td>{s['executed']['lining']['nstd']:.3f}</td>" in lead
    led = s["ledger"]                  # the concrete ledger of the planned section and of the executed run
    for side in ("planned", "executed"):
        assert abs(led[side]["balance"]) < 1e-9 and abs(led[side]["beyond_m3"]) < 2e-3 * led[side]["pumped_m3"]
    assert led["executed"]["per_metre"]["increment_m"] == pytest.approx(run["sections"] * run["increment_m"])
    if led["executed"]["log_pumped_m3"] is not None:          # the emulator's pump columns
        assert led["executed"]["pumped_m3"] == pytest.approx(led["executed"]["log_pumped_m3"], rel=1e-3)
    assert "The concrete ledger" in html and "ACI 506: 25-50 %" in html
    _check_demo_loop(s, lead)
    assert "Speed schedule" in html and s["schedule"]["command"] in html
    assert "lining nstd against advance rate" in html and html.count("data:image/png;base64,") >= 8
    for label in ("dataset", "chosen set", "plan", "executed log", "simulation", "loop measure", "loop touchup",
                  "summary", "report"):
        assert label in out_s.getvalue()


def _check_demo_loop(s: dict, lead: str) -> None:
    """summary.json's `loop` (shotsim_cli.demo_loop) and the report's lead: the stand-in's parameters; the
    measured layer is the stand-in's within 1 mm per m² at p95 and the calibrated prediction the measured
    layer's within 2 mm (the default model's misses it by more); every fitted parameter the stand-in differs
    in lies closer to it than the default, the others within 0.01 of it; after the touch-up the predicted layer
    passes the requirement (which the default prediction meets and the measured layer misses), as does its plan
    as executed (collision-checked) and the stand-in's with the executed plan; the ledger of both passes balances,
    pass 1 pumps what the executed log pumped; the lead shows every stage, the parameters and the ledger."""
    from shotsim_cli import demo_loop

    lp = s["loop"]
    assert lp["requirement"] == demo_loop.SITE_REQUIRE and lp["true_params"] == demo_loop.TRUE_PARAMS
    planned, executed, measured, calibrated, after, after_executed, after_true = lp["stages"]
    assert planned["stage"].startswith("predicted: the plan") and after_true["stage"].endswith("(stand-in)")
    err = lp["errors"]
    assert err["measured_vs_tunnel"]["p95_mm"] <= 1.0 and err["calibrated_vs_measured"]["p95_mm"] <= 2.0, err
    assert err["default_vs_measured"]["p95_mm"] > 2 * err["calibrated_vs_measured"]["p95_mm"], err
    assert abs(calibrated["mean_cm"] - measured["mean_cm"]) <= 0.05 and measured["mean_cm"] < 0.95 * executed["mean_cm"]
    p = lp["params"]
    for k in p["free"]:
        if p["stand_in"][k] != p["default"][k]:
            assert abs(p["fitted"][k] - p["stand_in"][k]) < abs(p["default"][k] - p["stand_in"][k]), (k, p)
        else:
            assert abs(p["fitted"][k] - p["stand_in"][k]) <= 0.01, (k, p)
    assert {"efficiency", "spread"} <= set(p["free"])
    assert after["passes"] and after_executed["passes"] and after_true["passes"], lp["stages"]
    led = lp["ledger"]
    assert led["pass 1, calibrated"]["pumped_m3"] == pytest.approx(s["ledger"]["executed"]["pumped_m3"], rel=1e-6)
    # the site's requirement is one the default prediction meets and the stand-in misses: a touch-up is needed,
    # its passes are in the ledger, and its plan is collision-checked (no fallback)
    assert executed["passes"] and not measured["passes"], lp["stages"]
    assert lp["touchup"]["passes"] and {"touch-up, calibrated", "touch-up, stand-in"} <= set(led)
    assert after["concrete_m3_per_m"] > measured["concrete_m3_per_m"]
    assert lp["touchup"].get("plan_error") is None, lp["touchup"].get("plan_error")
    for v in led.values():
        assert abs(v["balance"]) < 1e-6
    assert "The site's loop" in lead and "is a stand-in" in lead and "The concrete ledger of both passes" in lead
    for st in lp["stages"]:
        assert html_mod.escape(st["stage"]) in lead
    assert "stand-in tunnel" in lead and "fitted" in lead


def _check_demo_schedule(d, best, s) -> None:
    """summary.json's schedule block against the demo's datasets: the constant side is the sweep's row of the
    constant choice, the scheduled side the schedule dataset's best row (knots, factor, lining), the decision
    follows the rule (goal met and a lower lining nstd), the run's planned/executed lining is the summary's."""
    from results import analysis, dataset
    from shotsim_cli import demo

    sc = s["schedule"]
    assert sc["command"].startswith(f"shotsim sweep schedule --from {d / 'sweep'} --starts ") and \
        "--limits robot" in sc["command"] and sc["wall_s"] > 0
    sweep = {r["run_id"]: r for r in dataset.read(str(d / "sweep")).to_pylist()}
    row = sweep[best["run_id"]]
    assert sc["constant"]["run_id"] == best["run_id"] and sc["constant"]["params"] == best["params"]
    assert sc["constant"]["executed_lining"] == best["executable"]["executed"]["lining"]
    for k, col in (("nstd", "lining_nstd"), ("mean_cm", "lining_mean_cm"), ("increment_m", "increment_m"),
                   ("advance_m_per_min", "advance_m_per_min")):
        assert sc["constant"]["lining"][k] == pytest.approx(row[col], rel=1e-6)
    rows = dataset.read(str(d / "schedule")).to_pylist()
    assert rows and all(len(r["speed_knots"]) == 6 for r in rows)
    if sc["scheduled"] is None:                      # no end point meets the goal: the constant set ran
        assert not sc["used"] and sc["set"] == "constant" and sc["why"].startswith("constant speed kept")
        with pytest.raises(analysis.NoMatchError):
            analysis.select(analysis.load(str(d / "schedule")), analysis.Goal())
        return
    top = analysis.select(analysis.load(str(d / "schedule")), analysis.Goal())
    sch = sc["scheduled"]
    assert sch["run_id"] == top["run_id"] and sc["speed_knots"] == pytest.approx(top["speed_knots"])
    assert sc["off_speed_factor"] == top["off_speed_factor"] == 1.0 and sc["pump_sync"] is False
    for k, col in (("nstd", "lining_nstd"), ("mean_cm", "lining_mean_cm"), ("increment_m", "increment_m"),
                   ("advance_m_per_min", "advance_m_per_min")):
        assert sch["lining"][k] == pytest.approx(top[col], rel=1e-6)
    assert abs(top["lining_mean_cm"] - 5.0) <= 0.5 and top["lining_coverage"] >= 0.9      # it meets the goal
    ex_s = json.loads((d / "schedule.json").read_text())["executable"]
    assert ex_s["candidates"] == 1 and sch["executed_lining"] == ex_s["executed"]["lining"]
    assert ex_s["planned"]["lining"]["nstd"] == pytest.approx(top["lining_nstd"], abs=0.005)  # the same set re-simulated
    c_e, s_e = best["executable"]["executed"]["lining"]["nstd"], ex_s["executed"]["lining"]["nstd"]
    assert sc["rule"] == demo.SCHEDULE_RULE == "executed"
    assert sc["used"] == (ex_s["meets_goal"] and s_e < c_e) and sc["set"] == ("scheduled" if sc["used"] else "constant")
    assert sc["gain_rel"] == pytest.approx(1 - top["lining_nstd"] / row["lining_nstd"], rel=1e-6)
    assert sc["gain_rel_executed"] == pytest.approx(1 - s_e / c_e, rel=1e-9)
    for side in ("planned", "executed"):
        assert sc["run"][side] == {k: s[side]["lining"][k] for k in ("mean_cm", "nstd", "coverage", "advance_m_per_min")}


@pytest.mark.parametrize("dy, width, n", [(0.4, 1.45, 7), (1.2, 1.45, 5), (1.45, 1.45, 3), (0.3, 0.44, 8)])
def test_demo_run_geometry(dy, width, n):
    """The demo's run: at least 2.4 m of tunnel (N increments) and a steady middle period (every section whose
    layer reaches the middle window is in the run), centred on the chosen set's y0."""
    from results.executable import RUN_MIN_M, run_geometry

    run = run_geometry(dy, width, 0.3)
    assert run["sections"] == n and n * dy >= RUN_MIN_M - 1e-9
    k = math.ceil((width / 2 + dy / 2) / dy - 1e-9)             # sections on either side reaching the window
    assert n >= 2 * k + 1
    assert run["y0_first_m"] - (n - 1) / 2 * dy == pytest.approx(0.3) and run["centre_m"] == 0.3


def test_demo_summary_structure_and_numbers(coarse_scene, tmp_path):
    """The fast path of the demo's summary.json (the slow end-to-end test runs the rest):
    results.executable.run_summary from a run's planned and executed layers and the executed log's spray time:
    `planned` and `executed` with projection_time_s, section (the "3/3" metrics of the run's layer) and lining
    (the middle period), and their difference. Analytic layers: 5 cm everywhere above ground planned, 10 cm
    executed; the log sprays 6 of its 10 s."""
    from results.executable import run_geometry, run_summary, spray_time_s
    from robot_link.emulator import LOG_COLUMNS
    from shotsim.model import GROUND_TOL_M

    sc = coarse_scene
    above = sc.face_centroids[:, 2] > sc.ground_z + GROUND_TOL_M
    h = np.where(above, 0.05, 0.0).astype(np.float32)
    lump = above & (sc.face_centroids[:, 1] > 0.8) & (np.abs(sc.face_centroids[:, 0]) < 0.5)
    h_ex = np.where(lump, 0.2, 2 * h).astype(np.float32)
    sd = {"count": 3, "length_m": 1.0, "share": 0.1, "extra_s": 4.0, "lookahead_m": 0.19, "sections": [],
          "stretches": [{"section": 0}]}
    plan = {"flow": {"follows_speed": True}, "slowdowns": sd, "sections": [{"roll_deg": -120.0}]}
    log = tmp_path / "executed.csv"
    rows = [",".join(LOG_COLUMNS)] + [f"{t:.2f},0" + ",0" * 12 + f",{int(t < 6)}" for t in np.arange(0, 10.01, 0.5)]
    log.write_text("\n".join(rows) + "\n")
    run = run_geometry(0.4, 0.6, 0.0)
    chosen = {"params": {"path": "straight", "speed": 0.3, "y0": 0.0}, "run_id": "r1", "executable": {"goal": "g"}}
    assert spray_time_s(str(log)) == pytest.approx(6.0)
    s = run_summary(sc, chosen, run, h, h_ex, planned_time_s=run["sections"] * 100.0,
                    executed_time_s=spray_time_s(str(log)), plan=plan)
    assert s["chosen"]["increment_m"] == 0.4 and s["chosen"]["speed"] == 0.3 and s["run"] == run
    assert s["flow"] == {"follows_speed": True} and s["rolls_deg"] == [-120.0]
    assert s["slowdowns"] == {k: v for k, v in sd.items() if k != "stretches"}
    p, e = s["planned"], s["executed"]
    # lumps against 1.5 x the lining mean: none on the even 5 cm, the 20 cm patch (outside the middle period) on 10
    assert (p["lumps"]["spots"], p["lumps"]["max_ratio"]) == (0, pytest.approx(1.0, rel=1e-5))
    assert e["lumps"]["spots"] >= 1 and e["lumps"]["max_cm"] == pytest.approx(20.0, rel=1e-5)
    assert e["lumps"]["max_ratio"] == pytest.approx(2.0, rel=1e-4) and e["lumps"]["area_m2"] == pytest.approx(
        float(sc.face_areas[lump].sum()), rel=1e-6)
    for side in (p, e):
        assert set(side) == {"projection_time_s", "section", "lining", "lumps"}
        assert set(side["section"]) == {"mean_cm", "std_cm", "nstd", "max_cm", "coverage"}
        assert set(side["lining"]) == {"mean_cm", "std_cm", "nstd", "max_cm", "coverage", "increment_m",
                                       "advance_m_per_min"}
    assert p["projection_time_s"] == pytest.approx(run["sections"] * 100.0) and e["projection_time_s"] == pytest.approx(6.0)
    assert p["lining"]["mean_cm"] == pytest.approx(5.0, rel=1e-5) and e["lining"]["mean_cm"] == pytest.approx(10.0, rel=1e-5)
    assert p["lining"]["nstd"] < 1e-5 and p["lining"]["coverage"] == pytest.approx(1.0)
    assert p["section"]["mean_cm"] == pytest.approx(5.0, rel=1e-5)
    assert p["lining"]["advance_m_per_min"] == pytest.approx(run["sections"] * 0.4 / (run["sections"] * 100.0) * 60)
    assert s["difference"]["lining_mean_rel"] == pytest.approx(1.0, rel=1e-5)
    assert abs(s["difference"]["lining_nstd"]) < 1e-5
    _check_answer_section(s)


def _check_answer_section(s: dict) -> None:
    """The report's first section from the analytic summary: the constant set with its parameters, the run's
    planned 5 cm against executed 10 cm, and the loop's stages (a requirement met: pass; missed: FAIL)."""
    from results.run_report import ANSWER_TITLE, answer_section

    title, body = answer_section(dict(s, schedule={"set": "constant", "why": "kept"}))
    assert title == ANSWER_TITLE and "the <b>constant</b> set" in body and "v 0.300 m/s" in body
    rows = dict(re.findall(r"<tr><td>([^<]+)</td><td>([^<]+)</td><td>[^<]+</td></tr>", body))
    assert rows["lining mean cm"] == "5.00" and "<td>10.00</td>" in body and "site's loop" not in body
    loop = {"requirement": "bane-nor", "stages": [{"stage": "measured", "mean_cm": 5.5, "min_cm": 3.1, "passes": False},
                                                  {"stage": "after touch-up", "mean_cm": 6.2, "min_cm": 4.2, "passes": True}]}
    _, body = answer_section(dict(s, loop=loop))
    assert "site's loop (bane-nor)" in body and body.index("FAIL") < body.index("pass</td>")


@pytest.mark.parametrize("sched_nstd, exec_nstd, meets, factor, used", [
    (0.20, 0.22, True, 1.0, True),       # lower as executed and meets the goal as executed: scheduled
    (0.20, 0.26, True, 0.5, False),      # lower planned, higher executed: constant
    (0.20, 0.22, False, 1.0, False),     # misses the goal as executed: constant
    (None, None, False, 1.0, False)])    # no end point meets the goal: constant
def test_demo_schedule_decision(sched_nstd, exec_nstd, meets, factor, used):
    """The rule that keeps a schedule or the constant speed (results.executable.schedule_choice): the scheduled
    set when it meets the goal as executed with a lower executed lining nstd than the constant choice's; no
    scheduled set keeps the constant one; gain_rel (planned) and gain_rel_executed, pump sync = factor != 1;
    the "planned" rule compares the datasets' lining; then schedule_summary's plan speed range and the run's
    planned/executed lining, and the report's section of it (results.report.schedule_html)."""
    import html

    from results.executable import schedule_choice, schedule_summary, set_record
    from results.report import schedule_html

    const = {"run_id": "c", "params": {"path": "straight-circles", "speed": 0.45, "y0": 0.0},
             "lining": {"increment_m": 0.35, "mean_cm": 5.0, "nstd": 0.25, "advance_m_per_min": 0.14},
             "executable": {"meets_goal": True, "executed": {"lining": {"nstd": 0.24}}}}
    knots = [1.1, 0.9, 0.8, 0.9, 1.0, 1.2]
    block = {"command": "shotsim sweep schedule --from s --out o", "constant": set_record(const)}
    if sched_nstd is None:
        b = schedule_choice(block, None, why_none="no row meets the goal")
        assert b["scheduled"] is None and not b["used"] and b["why"] == "constant speed kept: no row meets the goal"
        return
    doc = {"run_id": "s", "params": dict(const["params"], speed=0.4, speed_knots=knots, off_speed_factor=factor),
           "lining": {"increment_m": 0.3, "mean_cm": 5.2, "nstd": sched_nstd, "advance_m_per_min": 0.12},
           "executable": {"meets_goal": meets, "executed": {"lining": {"nstd": exec_nstd}}}}
    b = schedule_choice(block, doc)
    assert b["used"] is used and b["constant"]["lining"]["nstd"] == 0.25 and b["command"] == block["command"]
    assert b["speed_knots"] == knots and b["off_speed_factor"] == factor and b["pump_sync"] is (factor != 1.0)
    assert b["gain_rel"] == pytest.approx(1 - sched_nstd / 0.25) and b["scheduled"]["lining"]["nstd"] == sched_nstd
    assert b["gain_rel_executed"] == pytest.approx(1 - exec_nstd / 0.24) and b["constant"]["executed_lining"]["nstd"] == 0.24
    assert b["why"].startswith("scheduled: executed lining nstd 0.2200 < constant 0.2400" if used else "constant speed kept")
    assert ("does not meet the goal" in b["why"]) is (not meets)
    assert schedule_choice(block, doc, "planned")["used"] is True          # 0.20 < 0.25 planned, whatever executed
    plan = {"targets": [{"spray": True, "motion": "linear", "speed_mps": v} for v in (0.3, 0.5, 0.4)]
            + [{"spray": False, "motion": "joint", "speed_mps": 2.0}], "speed_schedule": {"speed_knots": knots}}
    lin = {"mean_cm": 5.0, "nstd": 0.2, "coverage": 0.95, "advance_m_per_min": 0.12, "max_cm": 7.0}
    summary = {"planned": {"lining": lin}, "executed": {"lining": dict(lin, nstd=0.21)}}
    sc = schedule_summary(dict(b, wall_s=1.0), summary, plan)
    assert sc["set"] == ("scheduled" if used else "constant") and sc["plan_speed_schedule"] == {"speed_knots": knots}
    assert (sc["speed_mps_min"], sc["speed_mps_max"]) == (0.3, 0.5)
    assert sc["run"]["planned"]["nstd"] == 0.2 and sc["run"]["executed"]["nstd"] == 0.21 and "max_cm" not in sc["run"]["planned"]
    page = schedule_html(sc)
    assert b["command"] in page and html.escape(b["why"]) in page and "knots [1.100, 0.900, 0.800, 0.900" in page


END_PROCESS = """
import atexit, sys, threading, time
from shotsim_cli.main import end_process

class Teardown:
    def __del__(self):
        print("teardown ran", flush=True)

KEEP = Teardown()                          # freed at the interpreter's teardown, if there is one
atexit.register(lambda: print("atexit ran"))
if sys.argv[1] == "thread":                # a non-daemon thread still working: a normal exit waits for it
    threading.Thread(target=lambda: (time.sleep(0.5), open(sys.argv[2], "w").write("done"))).start()
print("buffered", end=" ")
sys.stderr.write("to stderr")
end_process(3)
"""


def test_the_console_script_skips_only_the_interpreters_teardown(tmp_path):
    """shotsim_cli.main.end_process (the console script's end): the exit status, the atexit handlers and the
    buffered stdout / stderr as a normal exit, but no teardown (a module global's __del__ never runs); with a
    non-daemon thread alive it is a normal exit, which waits for the thread. The real console path writes a
    whole file (`python -m shotsim_cli.main tunnel`, read back by trimesh)."""
    import trimesh

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=root)
    run = lambda *a: subprocess.run([sys.executable, *a], capture_output=True, text=True, timeout=120, cwd=root,
                                    env=env)
    fast = run("-c", END_PROCESS, "fast", str(tmp_path / "unused"))
    assert (fast.returncode, fast.stdout, fast.stderr) == (3, "buffered atexit ran\n", "to stderr")
    waited = run("-c", END_PROCESS, "thread", str(tmp_path / "thread.txt"))
    assert waited.returncode == 3 and waited.stdout.startswith("buffered atexit ran\n"), waited
    assert (tmp_path / "thread.txt").read_text() == "done"
    tunnel = run("-m", "shotsim_cli.main", "tunnel", "--out", str(tmp_path / "t.ply"), "--length", "1",
                 "--face-area-cm2", "60")
    assert tunnel.returncode == 0, tunnel.stderr
    mesh = trimesh.load(str(tmp_path / "t.ply"), process=False)
    assert len(mesh.faces) > 1000 and np.isfinite(mesh.vertices).all()
