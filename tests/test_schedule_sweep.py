"""`shotsim sweep schedule` / sweeps.schedule, sweeps.robustness: the CLI end to end on a tiny case (the end
point's exact row in the grid schema, equal to Simulator.run), resume, no recompilation for new values, knot
boxes inside the robot's limits, the pump-error study (perturbation 0 is the nominal set bit for bit;
open-loop and locked coincide when the speed does not change in the gaps), bad input.

Cheap (issue 11 item 8): the 2 m coarse tunnel (the CLI needs a mesh file), straight-circles with dt = 1 s
and 8 points per circle, 3 knots, 2 starts of 2 adam steps. Every kernel compiles once in the file, the
test code being shaped to share the CLI's compilations (tracing is per process, executables are cached by
shapes and static sizes):
- ONE `sweep schedule` through the CLI (the module fixture `sched`) serves the end-to-end test and the
  no-recompilation test, which reruns the very Optimiser the CLI built (captured): no new trace at all;
- the --from dataset is written by the sweep engine with its sets as 3 knots of 1 (the end points' kind),
  so the engine's batch and the sizing passes are the end points' evaluation's;
- Simulator.run on the common sizes of 2 sets, the robustness study on 2 sets x 13 perturbations: the
  CLI's batches (2 end points, 2 x 13 robustness rows);
- the bad inputs all exit before any scene is loaded or anything compiled."""
from __future__ import annotations

import json
import os

import numpy as np
import pyarrow.parquet as pq
import pytest

import tolerances as tol

from cli_util import assert_one_error_line, cache, call, coarse_mesh, optimisers_made, work  # noqa: F401 (fixtures)

GOAL = ["--target-mean-cm", 2, "--tol-cm", 0.6, "--min-coverage", 0.8]
BOX = ["--box", "speed=0.3:0.5", "--box", "radius=0.1:0.4", "--box", "frequency=1:4"]
FIXED = (("dt", 1.0), ("points_per_circle", 8))
KNOTS = ("knot_0", "knot_1", "knot_2", "off_speed_factor")


@pytest.fixture(scope="module")
def sim(coarse_mesh):
    """A Simulator of the CLI tests' mesh (the scene `--mesh` loads: equal sizes share compilations)."""
    from planner.scene_cache import load_scene_for
    from shotsim import Simulator
    return Simulator(load_scene_for(str(coarse_mesh[0]))[0])


@pytest.fixture(scope="module")
def grid_dir(sim, work):
    """A 2-set dataset on the coarse tunnel (the --from of the CLI tests), written by the sweep engine: speeds
    0.4 and 0.45 m/s held constant, stored as 3 knots of 1 (the same kind of set as the schedule's end
    points, so the engine's batch and sizing passes compile once for both)."""
    from shotsim.goal import Goal
    from shotsim import Trajectory
    from sweeps import dataset, engine
    from sweeps import lining as lining_mod

    ts = [Trajectory(path="straight-circles", speed=v, radius=0.2, frequency=2.0, speed_knots=(1.0,) * 3, **dict(FIXED))
          for v in (0.4, 0.45)]
    sha = sim.scene.mesh_sha256
    out = str(work / "grid")
    dataset.prepare_dir(out, {"identity": {"definition": {"kind": "test", "sets": [t.to_dict() for t in ts]},
                                          "mesh_sha256": sha}, "kind": "grid", "n_sets": 2, "keep_heightmaps": False}, keep_heightmaps=False)
    setup = lining_mod.setup_for(sim.scene, ts, goal=Goal.of(target_mean_cm=2.0, tol_cm=0.6, min_coverage=0.8))
    engine.run_sets(sim, ts, [dataset.run_id(t, sha, sim.model_record) for t in ts], out,
                    prov=engine.provenance(sha), lining=setup)
    rows = dataset.read_metrics(out).to_pylist()
    assert len(rows) == 2 and all(r["speed_knots"] == [1.0] * 3 and np.isfinite(r["lining_nstd"]) for r in rows)
    return work / "grid"


@pytest.fixture(scope="module")
def sched(coarse_mesh, work, grid_dir):
    """One `sweep schedule` (3 knots, pump sync, box limits, 2 starts x 2 adam steps) through the CLI, with
    the Optimiser it built captured: {"argv", "out", "stdout", "opt"}. 2 starts: 26 robustness rows, the
    batch of test_robustness_zero_perturbation_is_nominal (its sizing passes compile once for both)."""
    from sweeps import schedule as sch

    mesh, _ = coarse_mesh
    out = work / "sched"
    argv = (["sweep", "schedule", "--from", grid_dir, "--mesh", mesh, "--knots", 3, "--pump-sync", "--limits", "box",
             "--starts", 2, "--steps", 2, "--out", out] + GOAL + BOX)
    with optimisers_made(sch.ScheduleConfig) as made:
        rc, so, se = call(argv + ["-q"])
    assert rc == 0, se
    assert len(made) == 1
    return {"argv": argv, "out": out, "stdout": so, "opt": made[0]}


def test_cli_schedule_end_to_end_resume(sched):
    from shotsim import Trajectory
    from sweeps import dataset, robustness

    out, argv, so, sim = sched["out"], sched["argv"], sched["stdout"], sched["opt"].sim
    assert so.startswith("schedule done: 2 optimised, 2 evaluated, 2 starts, 10 simulations") and so.count("\n") == 1, so
    rec = json.loads((out / "sweep.json").read_text())
    assert rec["kind"] == "schedule" and rec["identity"]["definition"]["kind"] == "schedule"
    names = [b[0] for b in rec["identity"]["definition"]["box"]]
    assert names[-4:] == list(KNOTS)
    schema = pq.read_schema(os.path.join(out, "metrics", os.listdir(out / "metrics")[0]))
    assert schema.names == dataset.metrics_schema().names               # the grid schema
    rows = dataset.read_metrics(str(out)).to_pylist()
    sides = {r["run_id"]: r for r in pq.ParquetDataset(str(out / "grad")).read().to_pylist()}
    assert len(rows) == 2 and {r["run_id"] for r in rows} == set(sides)
    rob = pq.ParquetDataset(str(out / robustness.ROBUSTNESS_DIR)).read().to_pylist()
    # the robustness table: per end point nominal + 2 modes x (4 period + 2 phase errors)
    assert len(rob) == 26 and {r["run_id"] for r in rob} == set(sides)
    assert all(np.isfinite(r["lining_nstd"]) and r["lining_mean_cm"] > 0 for r in rob)
    ends = {r["run_id"]: Trajectory.from_dict({k: r[k] for k in Trajectory.__dataclass_fields__}) for r in rows}
    shapes = sim.common_shapes(list(ends.values()))      # the batch of 2 the sweep sized: no new sizing pass
    for row in rows:
        side = sides[row["run_id"]]
        assert len(row["speed_knots"]) == 3
        assert row["speed_knots"] == pytest.approx([side[f"end_knot_{j}"] for j in range(3)])
        assert all(0.5 <= k <= 2.0 for k in row["speed_knots"]) and 0.0 <= row["off_speed_factor"] <= 1.0
        moved = [abs(side[f"end_{n}"] - side[f"start_{n}"]) for n in KNOTS]
        assert max(moved) > 1e-4                                         # adam moved the schedule
        # the row is the exact kernel at the end point
        res = sim.run(ends[row["run_id"]], shapes)
        m, h = res.metrics, np.asarray(res.heightmap)
        bounds = tol.section_tolerances(m, h, int(res.n_steps), sim.dev.face_y, sim.dev.face_z, sim.scene.ground_z)
        for k in ("nstd", "mean_cm", "coverage"):
            rtol, atol = bounds[k]
            assert row[k] == pytest.approx(float(m[k]), rel=rtol, abs=atol), k
        # T_end from the knots' Phi table (a cumulative sum over the vertices) and the pump's inverse
        t_end = float(m["projection_time_s"])
        assert row["projection_time_s"] == pytest.approx(t_end, rel=tol.projection_time(t_end, row["speed"],
                                                                                        shapes.n_vertices))
        nom = next(r for r in rob if r["mode"] == "nominal" and r["run_id"] == row["run_id"])
        assert nom["lining_nstd"] == pytest.approx(row["lining_nstd"], rel=2e-3)
        rtol, atol = bounds["nstd"]
        assert nom["nstd"] == pytest.approx(row["nstd"], rel=2 * rtol, abs=2 * atol)      # both within it of m

    # resume: nothing optimised, evaluated or studied again
    shards = sorted(os.listdir(out / robustness.ROBUSTNESS_DIR))
    rc, so, se = call(argv + ["--json"])
    assert rc == 0, se
    s = json.loads(so)
    assert (s["optimised"], s["evaluated"], s["simulations"]) == (0, 0, 0)
    assert s["best"] is None or s["best"]["run_id"] in sides
    assert len(s["robustness"]) == 26 and sorted(os.listdir(out / robustness.ROBUSTNESS_DIR)) == shards
    # another schedule sweep into the same DIR is refused
    rc, so, se = call([a if a != 3 else 4 for a in argv] + ["-q"])
    assert_one_error_line(rc, se, "holds a different sweep")


def test_no_recompile_for_new_values(sched):
    """The CLI's Optimiser (compiled once for its 2 steps) runs new knots and factor without tracing again."""
    opt = sched["opt"]
    cfg = opt.cfg
    assert opt.traces == 1 and cfg.names[-4:] == KNOTS
    sides = pq.ParquetDataset(str(sched["out"] / "grad")).read().to_pylist()
    sides.sort(key=lambda r: r["start"])
    new = np.array([[side["end_" + n] for n in cfg.names] for side in sides])
    new[:, -4:] = [1.3, 1.1, 1.2, 0.8]                  # other knots and factor (a shorter run: same sizes)
    sizes = opt.sizes
    b = opt.run(new)
    assert opt.sizes == sizes
    assert opt.traces == 1                              # one compilation serves new knots and factors
    assert np.isfinite(b["trace"]).all()
    for j, side in enumerate(sides):
        assert not np.allclose(b["trace"][j], side["objective_trace"])
    # the box point's knots reach TrajArrays.speed_knots; the Trajectory of a point carries them
    t = cfg.point_trajectory(new[0])
    assert t.speed_knots == pytest.approx((1.3, 1.1, 1.2)) and t.off_speed_factor == pytest.approx(0.8)
    arr = opt.traj_arrays(np.asarray(new[0], np.float32))
    np.testing.assert_allclose(np.asarray(arr.speed_knots), [1.3, 1.1, 1.2], rtol=1e-6)


def test_robustness_zero_perturbation_is_nominal(sim):
    from shotsim import Trajectory
    from sweeps import lining as lining_mod
    from sweeps import robustness as rob

    base = dict(FIXED, path="straight-circles", speed=0.4, radius=0.2, frequency=2.0)
    sets = {"f1": Trajectory(**base, speed_knots=(0.8, 1.2, 1.0)),
            "f05": Trajectory(**base, speed_knots=(0.8, 1.2, 1.0), off_speed_factor=0.5)}
    setup = lining_mod.setup_for(sim.scene, list(sets.values()))
    t = rob.robustness(sim, sets, {"f1": 0.4, "f05": 0.4}, setup, period_errors=(-0.03, 0.0, 0.03),
                       phase_errors=(-0.25, 0.0, 0.25))       # 26 rows: the CLI's batch (2 end points x 13)
    rows = t.to_pylist()
    assert len(rows) == 2 * (1 + 2 * 6)
    for r in rows:
        nom = next(x for x in rows if x["run_id"] == r["run_id"] and x["mode"] == "nominal")
        if r["error"] == 0.0:                      # perturbation 0 is the nominal set, bit for bit
            for k in ("lining_nstd", "lining_mean_cm", "lining_coverage", "nstd", "mean_cm"):
                assert r[k] == nom[k], (r, k)
            assert r["d_lining_nstd"] == 0.0
        assert r["d_lining_nstd"] == pytest.approx(r["lining_nstd"] - nom["lining_nstd"])
    pick = lambda rid, mode, kind, e: next(x for x in rows if (x["run_id"], x["mode"], x["kind"], x["error"]) ==
                                           (rid, mode, kind, e))
    # f = 1: the speed does not follow the pump, so open-loop and locked are the same runs
    for kind, e in (("period", 0.03), ("phase", 0.25)):
        assert pick("f1", "open-loop", kind, e)["lining_nstd"] == pick("f1", "locked", kind, e)["lining_nstd"]
    # f = 0.5: a 3 % period error changes the open-loop run (the slow spells drift off the gaps), locked differs
    assert pick("f05", "open-loop", "period", 0.03)["lining_nstd"] != pick("f05", "locked", "period", 0.03)["lining_nstd"]
    assert pick("f05", "open-loop", "period", 0.03)["d_lining_nstd"] != 0.0
    # the nominal section metrics are the exact kernel's
    shapes = sim.common_shapes(list(sets.values()))
    for rid, tr in sets.items():
        res = sim.run(tr, shapes)
        h = np.asarray(res.heightmap)
        bounds = tol.section_tolerances(res.metrics, h, int(res.n_steps), sim.dev.face_y, sim.dev.face_z,
                                        sim.scene.ground_z)
        for k in ("nstd", "mean_cm"):
            rtol, atol = bounds[k]
            assert pick(rid, "nominal", "none", 0.0)[k] == pytest.approx(float(res.metrics[k]), rel=rtol, abs=atol), k
    # the printed table: one line per perturbation and the header
    lines = rob.table_lines(t, "f05")
    assert len(lines) == 2 + 6 and "period +3 %" in lines[-4] and "phase +0.25 s" in lines[-1]


def test_knot_boxes_keep_the_robot_limits():
    """Every schedule in the knot boxes built from SpeedBounds is feasible for the robot (speed, floor and
    the TCP acceleration of the knots' slope), at the corners of the speed and factor boxes."""
    from planner.speed_limits import SpeedBounds
    from sweeps import schedule as sch

    n = 41
    sigma = np.linspace(0.0, 1.0, n)
    v_max = 0.9 - 0.5 * np.exp(-((sigma - 0.6) / 0.1) ** 2)            # a slow spot at sigma 0.6
    l = 6.0 * sigma
    b = SpeedBounds(sigma, v_max, 0.15, 0.02, v_max, np.full(n, np.inf), np.zeros(n, int), l, np.ones((n, 6)))
    speed_box, f_hi = (0.2, 0.5), 1.5
    lo, hi = sch.knot_boxes(6, sch.KNOT_BOX, b, speed_box, f_hi)
    assert np.all(lo >= 0.5) and np.all(hi <= 2.0) and np.all(lo < hi)
    assert hi[3] < hi[0]                                               # the slow spot lowers its knots
    lo_q, hi_q = sch.knot_boxes(6, sch.KNOT_BOX, b._replace(a_tcp=10.0), speed_box, f_hi, quantile=0.5)
    lo_s, hi_s = sch.knot_boxes(6, sch.KNOT_BOX, b._replace(a_tcp=10.0), speed_box, f_hi)
    assert hi_q[3] > hi_s[3] and np.all(hi_q >= hi_s - 1e-12)            # a quantile of v_max: looser
    rng = np.random.default_rng(0)
    for _ in range(200):
        k = lo + (hi - lo) * rng.uniform(size=6)
        for v in speed_box:
            for f in (0.0, 1.0, f_hi):
                assert b.feasible(v, k, f), (v, f, k, b.violations(v, k, f))
    # a lower acceleration limit narrows the boxes around a common centre
    tight = b._replace(a_tcp=0.02)
    lo2, hi2 = sch.knot_boxes(6, sch.KNOT_BOX, tight, speed_box, f_hi)
    assert np.max(hi2) - np.min(lo2) < np.max(hi) - np.min(lo)
    for _ in range(100):
        k = lo2 + (hi2 - lo2) * rng.uniform(size=6)
        assert tight.feasible(speed_box[1], k, f_hi), tight.violations(speed_box[1], k, f_hi)
    # a robot cap below the box's bottom: [cap / 2, cap]; below the floor: one clear error
    lo3, hi3 = sch.knot_boxes(6, sch.KNOT_BOX, b._replace(v_max=np.full(n, 0.3), a_tcp=10.0), speed_box, f_hi)
    np.testing.assert_allclose(hi3, 0.3 / (0.5 * 1.5))
    np.testing.assert_allclose(lo3, 0.2)
    with pytest.raises(sch.ScheduleError, match="no speed for knot"):
        sch.knot_boxes(6, sch.KNOT_BOX, b._replace(v_max=np.full(n, 0.01)), speed_box, f_hi)


def test_robot_limits_hold_the_planned_geometry():
    """With --limits robot the path geometry the limits were computed for stays fixed, unless boxed/fixed."""
    from shotsim import Trajectory
    from sweeps import grad, schedule as sch

    ref = Trajectory(path="straight", speed=0.2, z_start=0.1, y0=0.5)
    held = sch.held_geometry(ref, {"z_start": (0.05, 0.2)}, {"y0": 0.4})
    assert held == {"radius": ref.radius, "frequency": ref.frequency, "h_dist": 0.0, "v_dist": 0.0}
    box = grad.drop_fixed(grad.make_box("straight", None), {**held, "y0": 0.4})
    assert [b[0] for b in box] == ["speed", "z_start"]
    assert [b[0] for b in grad.drop_fixed(grad.make_box("straight", None), sch.held_geometry(ref, {}, {}))] == ["speed"]


def test_cli_bad_input(coarse_mesh, work, grid_dir):
    mesh, _ = coarse_mesh
    bad = work / "bad"
    base = ["sweep", "schedule", "--from", grid_dir, "--mesh", mesh, "--limits", "box", "--starts", 1, "--steps", 1,
            "--out", bad] + GOAL
    for args, needle in ((["--knots", 1], "--knots must be in [2, 64], got 1"),
                         (["--knots", 65], "--knots must be in [2, 64], got 65"),
                         (["--box", "knot=0:1"], "knots must be > 0"),
                         (["--box", "knot=-1:1"], "knots must be > 0"),
                         (["--pump-sync", "--box", "off_speed_factor=-0.5:1"], "the factor must be >= 0"),
                         (["--fixed", "off_speed_factor=-1"], "off_speed_factor must be >= 0"),
                         (["--pump-sync", "--fixed", "duty=1"], "no gaps to follow"),
                         (["--target-mean-cm", 0], "target-mean-cm must be > 0"),
                         (["--limits-quantile", 1.5], "--limits-quantile must be in [0, 1]"),
                         (["--fixed", "speed=0.3", "--box", "speed=0.2:0.4"], "given both as --fixed and as --box"),
                         (["--from", work / "nope"], "no such directory")):
        rc, so, se = call(base + args)
        assert_one_error_line(rc, se, needle)
        assert not bad.exists()


def test_against_start_as_executed(sim, grid_dir):
    """The two rows of grid_dir planned, executed in virtual time and deposited (sweeps.schedule.executed_lining):
    the planned lining nstd is the row's; the verdict returns the end point only when it is not worse as
    executed and meets the goal, whichever row plays the start; the robot's limits say whether the start is
    feasible as SpeedBounds.violations does."""
    from results import analysis
    from sweeps import dataset
    from sweeps import schedule as sch

    goal = analysis.Goal.of(2.0, 0.6, 0.8, part=analysis.LINING)
    a, b = sorted(dataset.read_metrics(str(grid_dir)).to_pylist(), key=lambda r: r["speed"])
    bounds = sch.robot_bounds(sim, analysis.trajectory_of(a))
    v = sch.against_start(sim, bounds, a, b, goal)
    ea, eb = v["start"], v["end"]
    assert ea["planned_nstd"] == pytest.approx(a["lining_nstd"], rel=2e-3)
    assert eb["planned_nstd"] == pytest.approx(b["lining_nstd"], rel=2e-3)
    assert np.isfinite(ea["executed_nstd"]) and np.isfinite(eb["executed_nstd"]) and ea["executed_nstd"] != eb["executed_nstd"]
    for start, end in ((ea, eb), (eb, ea)):
        want = "end" if end["meets_goal_executed"] and end["executed_nstd"] <= start["executed_nstd"] else "start"
        assert sch.verdict(start, end)["result"] == want
    assert v["result"] == sch.verdict(ea, eb)["result"]
    assert sch.verdict(ea, dict(eb, executed_nstd=ea["executed_nstd"] - 1e-3, meets_goal_executed=True))["result"] == "end"
    assert sch.verdict(ea, dict(eb, executed_nstd=0.0, meets_goal_executed=False))["result"] == "start"
    assert sch.verdict(ea, None)["result"] == "start"
    # a least-concrete sweep compares concrete per metre, not nstd: less concrete wins even at a worse nstd
    assert sch.compared_key(analysis.Goal(minimise="concrete_m3_per_m")) == "concrete_m3_per_m"
    assert sch.compared_key(goal) == "executed_nstd"
    cheap = dict(eb, executed_nstd=ea["executed_nstd"] + 0.1, meets_goal_executed=True,
                 concrete_m3_per_m=0.9 * (ea["concrete_m3_per_m"] or 1.0))
    start = dict(ea, concrete_m3_per_m=ea["concrete_m3_per_m"] or 1.0)
    assert sch.verdict(start, cheap, "concrete_m3_per_m")["result"] == "end"
    assert sch.verdict(start, cheap)["result"] == "start"
    dear = dict(cheap, concrete_m3_per_m=1.1 * start["concrete_m3_per_m"], executed_nstd=0.0)
    assert sch.verdict(start, dear, "concrete_m3_per_m")["result"] == "start"
    lim = v["start_limits"]
    assert lim["feasible"] == (bounds.violations(a["speed"])["speed"] <= 1.0) and lim["speed_mps"] == a["speed"]
