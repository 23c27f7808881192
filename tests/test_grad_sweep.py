"""`shotsim sweep grad` / sweeps.grad: optimisation of vmapped starts, the end points' exact rows (grid
schema, equal to Simulator.run), the side dataset, resume, no recompilation for new values, bad input.

Fast: a 2 m tunnel with 40 cm² faces, straight-circles with dt = 1 s, 2-3 starts of 2-3 adam steps."""
from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pyarrow.parquet as pq
import pytest

import tolerances as tol

from cli_util import assert_one_error_line, cache, call, coarse_mesh, optimisers_made, work  # noqa: F401 (fixtures)

FIXED = (("dt", 1.0), ("points_per_circle", 8))
BOX = {"speed": (0.3, 0.5), "radius": (0.1, 0.4), "frequency": (1.0, 4.0), "z_start": (0.3, 0.7)}


@pytest.fixture(scope="module")
def sim(coarse_mesh):
    """A Simulator of the CLI test's mesh (the scene `--mesh` loads): the library's lining sweep and the CLI's are
    the same program (box, goal, starts, phase samples), so the CLI's compilations come from the XLA cache."""
    from planner.scene_cache import load_scene_for
    from shotsim import Simulator
    return Simulator(load_scene_for(str(coarse_mesh[0]))[0])


def _cfg(**kw):
    from shotsim.goal import Goal
    from sweeps import grad
    goal = Goal.of(2.0, 0.6, 0.8)                       # the objective: target 0.02 m, slack 0.003 m, coverage 0.8
    objective = kw.pop("objective", "section")
    box = grad.make_box("straight-circles", BOX, increment=(0.2, 0.8) if objective == "lining" else None)
    return grad.GradConfig(path="straight-circles", box=box, goal=goal, steps=kw.pop("steps", 3), fixed=FIXED,
                           objective_kind=objective, **kw)


@pytest.fixture(scope="module")
def grad_run(sim, tmp_path_factory):
    """One section-objective grad sweep (2 starts x 3 adam steps) with the Optimiser it built captured:
    {"cfg", "starts", "out", "summary", "opt"}; the end-to-end test's sweep, and the no-recompilation test
    reruns that very Optimiser (no new trace of the step)."""
    from sweeps import grad

    cfg = _cfg()
    starts = np.array([[0.45, 0.3, 2.0, 0.5], [0.35, 0.2, 3.0, 0.5]])
    out = str(tmp_path_factory.mktemp("grad") / "g")
    with optimisers_made(grad.GradConfig) as made:
        s = grad.run_grad(sim, cfg, starts, out)
    assert len(made) == 1
    return {"cfg": cfg, "starts": starts, "out": out, "summary": s, "opt": made[0]}


def test_grad_sweep_end_to_end_and_resume(sim, grad_run):
    from shotsim import Trajectory
    from sweeps import dataset, grad

    cfg, starts, out, s = (grad_run[k] for k in ("cfg", "starts", "out", "summary"))
    assert (s.starts, s.optimised, s.evaluated) == (2, 2, len({r for r in grad.done_starts(out).values()
                                                                   for r in [r["run_id"]]}))
    assert s.simulations == 2 * 2 * cfg.steps + s.evaluated
    side = pq.ParquetDataset(os.path.join(out, "grad")).read().to_pylist()
    assert sorted(r["start"] for r in side) == [0, 1]
    rows = {r["run_id"]: r for r in dataset.read_metrics(out).to_pylist()}
    schema = pq.read_schema(os.path.join(out, "metrics", os.listdir(os.path.join(out, "metrics"))[0]))
    assert schema.names == dataset.metrics_schema().names             # same schema as a grid row
    ends = {r["run_id"]: Trajectory(path=cfg.path, **dict(FIXED), **{n: r["end_" + n] for n in cfg.names})
            for r in side}
    shapes = sim.common_shapes(list(ends.values()))   # the sizes of the 2 starts' batch: no new sizing pass
    for r in side:
        assert len(r["objective_trace"]) == cfg.steps
        assert r["objective_final"] == pytest.approx(min(r["objective_trace"]))
        assert [r["start_" + n] for n in cfg.names] == pytest.approx(starts[r["start"]].tolist(), rel=1e-6)
        for n, lo, hi in cfg.box:
            assert lo <= r["end_" + n] <= hi                            # box constraints hold
        # the final row is the exact kernel at the end point
        res = sim.run(ends[r["run_id"]], shapes)
        m, row = res.metrics, rows[r["run_id"]]
        bounds = tol.section_tolerances(m, np.asarray(res.heightmap), int(res.n_steps), sim.dev.face_y,
                                        sim.dev.face_z, sim.scene.ground_z)
        for k in ("nstd", "mean_cm", "coverage", "nstd_1_3"):
            rtol, atol = bounds[k]
            assert row[k] == pytest.approx(float(m[k]), rel=rtol, abs=atol), k
    # adam moved the points: at least one start ends away from where it began
    assert max(abs(r["end_speed"] - r["start_speed"]) for r in side) > 1e-4

    # resume: nothing to do
    s2 = grad.run_grad(sim, cfg, starts, out)
    assert (s2.optimised, s2.evaluated, s2.simulations) == (0, 0, 0)
    # a lost metrics shard is re-evaluated alone (no optimisation)
    for f in os.listdir(os.path.join(out, "metrics")):
        os.unlink(os.path.join(out, "metrics", f))
    s3 = grad.run_grad(sim, cfg, starts, out)
    assert s3.optimised == 0 and s3.evaluated == len(rows)
    assert set(dataset.read_metrics(out).column("run_id").to_pylist()) == set(rows)
    # another sweep into the same DIR is refused
    with pytest.raises(dataset.SweepDirError):
        grad.run_grad(sim, _cfg(steps=4), starts, out)


def test_lining_objective_sweep(sim, tmp_path):
    """The lining objective: the trajectory and the increment optimised together (adam moves the
    increment), the end points' rows carry the lining columns on one setup whose grid holds the optimised
    increments, and the best row is the lining's."""
    import json

    from sweeps import dataset, grad

    cfg = _cfg(objective="lining", steps=3, n_phases=2)          # the CLI test's sweep (its --phase-samples 2)
    assert cfg.names[-1] == "increment" and cfg.selection_goal().part == "lining"
    starts = np.array([[0.45, 0.3, 2.0, 0.5, 0.35], [0.35, 0.2, 3.0, 0.5, 0.6]])
    out = str(tmp_path / "gl")
    s = grad.run_grad(sim, cfg, starts, out)
    side = {r["start"]: r for r in grad.done_starts(out).values()}
    assert all(0.2 <= r["end_increment"] <= 0.8 for r in side.values())
    assert max(abs(r["end_increment"] - r["start_increment"]) for r in side.values()) > 1e-4
    rows = dataset.read_metrics(out).to_pylist()
    assert all(np.isfinite(r["lining_nstd"]) and r["increment_m"] > 0 for r in rows)
    setup = json.loads(open(os.path.join(out, "sweep.json")).read())
    assert setup["identity"]["definition"]["objective_kind"] == "lining"
    incs = dataset.read_metrics(out)["increment_m"].to_pylist()
    assert s.best is None or s.best["lining_nstd"] == min(
        r["lining_nstd"] for r in rows if abs(r["lining_mean_cm"] - 2.0) <= 0.6 and r["lining_coverage"] >= 0.8)
    assert all(0.1 <= i <= 1.5 for i in incs)
    with pytest.raises(grad.GradError, match="needs the increment in the box"):
        grad.run_grad(sim, _cfg(objective="lining").__class__(**{**_cfg().__dict__, "objective_kind": "lining"}),
                      starts[:, :4], str(tmp_path / "bad"))


def test_final_rows_keep_the_optimised_increment_for_least_concrete(sim):
    """The end points' final rows (grad.final_batches): a least-concrete goal evaluates each end point at its OWN
    optimised increment (a fixed setup each: the concrete per metre it was optimised for); the nstd goal puts
    all end points on one setup whose grid holds the optimised increments, for the chooser."""
    from shotsim import Trajectory
    from shotsim.goal import CONCRETE, Goal, parse_rules
    from sweeps import grad

    ends = {"a": Trajectory(speed=0.3, radius=0.2), "b": Trajectory(speed=0.4, radius=0.3)}
    done = {0: {"run_id": "a", "end_increment": 0.37}, 1: {"run_id": "b", "end_increment": 0.52}}
    least = dataclasses.replace(_cfg(objective="lining"), goal=Goal(rules=parse_rules("mean>=2cm"), minimise=CONCRETE))
    batches = grad.final_batches(sim, least, dict(ends), ends, done)
    assert [(ids, s.fixed, s.increments) for _, ids, s in batches] == [(["a"], True, (0.37,)), (["b"], True, (0.52,))]
    one = grad.final_batches(sim, _cfg(objective="lining"), dict(ends), ends, done)
    assert len(one) == 1 and one[0][1] == ["a", "b"] and not one[0][2].fixed
    assert {0.37, 0.52} <= set(one[0][2].increments) and len(one[0][2].increments) > 2


def test_no_recompile_for_new_values_and_box_reparametrisation(grad_run):
    opt = grad_run["opt"]                         # the sweep's Optimiser: its step was traced once there
    assert opt.traces == 1
    a = opt.run(np.array([[0.45, 0.3, 2.0, 0.5], [0.4, 0.25, 2.5, 0.5]]))
    sizes = opt.sizes
    b = opt.run(np.array([[0.46, 0.31, 2.1, 0.5], [0.41, 0.24, 2.4, 0.5]]))
    assert opt.sizes == sizes
    assert opt.traces == 1                        # one compilation serves the sweep's and new values
    assert not np.allclose(a["trace"], b["trace"])
    # sigmoid box: any u maps inside the box, and the start maps back to itself
    P = np.asarray(opt.params_of(np.array([[-50.0, 0.0, 50.0, 0.0]], np.float32)))
    assert P[0, 0] == pytest.approx(0.3) and P[0, 1] == pytest.approx(0.25) and P[0, 2] == pytest.approx(4.0)


@pytest.mark.slow          # ~2 min: the vmapped zoom line search compiles a large while loop
def test_lbfgs_runs_and_counts_line_search(sim):
    from sweeps import grad

    opt = grad.Optimiser(sim, _cfg(steps=2, optimizer="lbfgs"))
    r = opt.run(np.array([[0.45, 0.3, 2.0, 0.5]]))
    assert np.isfinite(r["trace"]).all()
    assert r["simulations"][0] >= 2 * 2            # at least one value_and_grad per iteration
    assert r["trace"][0, 1] <= r["trace"][0, 0] + 1e-6    # the line search never accepts an increase


def test_fixed_parameters_leave_the_box():
    """--fixed NAME=VALUE takes NAME out of the optimisation even when the path's default box has it."""
    from sweeps import grad

    box = grad.make_box("straight", None)
    assert [b[0] for b in box] == ["speed", "z_start"]
    assert grad.drop_fixed(box, {"z_start": 0.1, "dt": 0.5}) == (box[0],)
    with pytest.raises(grad.GradError, match="nothing left to optimise"):
        grad.drop_fixed(box, {"z_start": 0.1, "speed": 0.2})
    with pytest.raises(grad.GradError, match="given both as --fixed and as --box"):
        grad.drop_fixed(box, {"speed": 0.2}, {"speed": (0.1, 0.3)})


def analysis_load(d):
    from results import analysis
    return analysis.load(str(d))


def test_starts_from_grid_and_bad_dirs(tmp_path):
    from shotsim import Trajectory
    from shotsim.goal import Goal
    from sweeps import dataset, grad

    d = tmp_path / "grid"
    (d / "metrics").mkdir(parents=True)
    trajs = [Trajectory(speed=v, radius=0.2, frequency=3.0) for v in (0.3, 0.4, 0.5)]
    m = {k: np.zeros(3) for k in ("section_y_lo_m", "section_y_hi_m", "section_width_m", "projection_time_s")}
    for k in dataset.METRIC_COLUMNS:
        m[k] = np.full(3, 0.5)
    m["mean_cm"] = np.array([6.0, 5.1, 4.2])
    m["coverage"] = np.array([0.95, 0.95, 0.95])
    m["nstd"] = np.array([0.3, 0.5, 0.4])
    for k in ("mean_cm", "std_cm", "nstd", "max_cm", "coverage"):      # the lining as the section here
        m["lining_" + k] = m[k]
    m["increment_m"], m["advance_m_per_min"] = np.array([0.3, 0.4, 0.5]), np.full(3, 0.1)
    from sweeps.lining import LINING_RULE_COLUMNS, LINING_TARGET_COLUMNS
    m.update({k: np.full(3, np.nan) for k in LINING_RULE_COLUMNS + LINING_TARGET_COLUMNS})   # not read here
    m["lining_min_cm"], m["lining_p5_cm"] = np.full(3, 3.0), np.full(3, 3.5)       # the rules' columns
    dataset.write_batch(str(d), trajs, ["a", "b", "c"], m, np.array([1, 2, 3]), provenance={"batch_wall_s": 0.0})
    goal = Goal()                                       # mean 5 ± 0.5 cm, coverage >= 0.9
    box = grad.make_box("straight-circles")
    P, fixed = grad.starts_from_grid(str(d), "straight-circles", 2, goal, box)
    # rows meeting the constraints first (v 0.4, nstd 0.5), then the nearest miss (v 0.5, mean 4.2)
    assert P[:, 0].tolist() == pytest.approx([0.4, 0.5], abs=0.01)
    assert fixed["dt"] == 0.2 and fixed["points_per_circle"] == 16 and "speed" not in fixed
    # the lining objective's starts carry their rows' increments; the section objective reads the section
    lbox = grad.make_box("straight-circles", increment=(0.1, 1.0))
    P2, _ = grad.starts_from_grid(str(d), "straight-circles", 2, goal, lbox)
    assert [b[0] for b in lbox][-2:] == ["z_start", "increment"] and P2[:, -1].tolist() == pytest.approx([0.4, 0.5])
    P3, _ = grad.starts_from_grid(str(d), "straight-circles", 2, goal, box, objective_kind="section")
    np.testing.assert_allclose(P3, P)
    # a least-concrete goal without a mean target: the passing row (v 0.3, mean 6), then the least total miss
    from shotsim.goal import CONCRETE
    P4, _ = grad.starts_from_grid(str(d), "straight-circles", 2, Goal.parse("mean>=5.5cm", minimise=CONCRETE), box)
    assert P4[:, 0].tolist() == pytest.approx([0.3, 0.4], abs=0.01)
    # with the concrete columns: the least concrete once each row is slowed to meet the rules (k = max over the
    # mean and min rules of bound / value; the layer goes as 1 / speed), each start at its scaled speed
    d2 = tmp_path / "grid_concrete"
    (d2 / "metrics").mkdir(parents=True)
    m["concrete_m3_per_m"] = np.array([1.0, 1.2, 0.8])
    dataset.write_batch(str(d2), trajs, ["a", "b", "c"], m, np.array([1, 2, 3]), provenance={"batch_wall_s": 0.0})
    least = Goal.parse("mean>=5.5cm,min>=3.3cm", minimise=CONCRETE)
    k = np.array([max(5.5 / mu, 3.3 / 3.0) for mu in (6.0, 5.1, 4.2)])
    np.testing.assert_allclose(grad.speed_scale(analysis_load(d2), grad.selection_goal(least)), k, rtol=1e-12)
    P5, _ = grad.starts_from_grid(str(d2), "straight-circles", 2, least, box)
    assert P5[:, 0].tolist() == pytest.approx([0.5 / k[2], 0.3 / k[0]], rel=1e-9)    # c (1.048 m3/m), a (1.1)
    assert grad.speed_scale(analysis_load(d2), Goal.parse("coverage>=0.9", minimise=CONCRETE)) is None
    with pytest.raises(grad.GradError, match="no zigzag rows"):
        grad.starts_from_grid(str(d), "zigzag", 2, goal, grad.make_box("zigzag"))
    with pytest.raises(grad.GradError, match="no sweep dataset"):
        grad.starts_from_grid(str(tmp_path), "straight-circles", 2, goal, box)
    with pytest.raises(grad.GradError, match="empty box"):
        grad.make_box("straight", {"speed": (0.5, 0.5)})


def test_cli_grad_end_to_end_and_bad_input(coarse_mesh, work):
    mesh, _ = coarse_mesh
    out = work / "grad"
    base = ["sweep", "grad", "--mesh", mesh, "--path", "straight-circles", "--target-mean-cm", 2, "--tol-cm", 0.6,
            "--min-coverage", 0.8, "--starts", 2, "--steps", 3, "--box", "speed=0.3:0.5", "--box", "radius=0.1:0.4",
            "--box", "frequency=1:4", "--box", "z_start=0.3:0.7", "--fixed", "dt=1", "--fixed", "points_per_circle=8",
            "--phase-samples", 2]
    run = ["--box", "increment=0.2:0.8"]                          # test_lining_objective_sweep's sweep: one program
    rc, so, se = call(base + run + ["--out", out, "-q"])
    assert rc == 0, se
    assert so.startswith("grad done: 2 optimised") and so.count("\n") == 1, so
    side = pq.ParquetDataset(str(out / "grad")).read().to_pylist()
    for r in side:
        assert r["n_phases"] == 2 and r["nstd_phase_max"] >= r["nstd_phase_mean"] > 0
    rec = json.loads((out / "sweep.json").read_text())
    assert rec["kind"] == "grad" and rec["identity"]["definition"]["n_phases"] == 2
    rc, so, se = call(base + run + ["--out", out, "--json"])           # resume: nothing left
    assert rc == 0, se
    s = json.loads(so)                                                 # --json: stdout is one JSON object
    assert (s["optimised"], s["evaluated"], s["starts"]) == (0, 0, 2) and "grad done: 0 optimised" in se
    assert s["objective"] == "lining" and s["out"] == str(out)
    ok = [r for r in pq.ParquetDataset(str(out / "metrics")).read().to_pylist()      # the goal, by hand
          if abs(r["lining_mean_cm"] - 2) <= 0.6 and r["lining_coverage"] >= 0.8]
    if ok:
        best = min(ok, key=lambda r: r["lining_nstd"])
        assert s["best"]["run_id"] == best["run_id"] and s["best"]["lining_nstd"] == best["lining_nstd"]
    else:
        assert s["best"] is None

    bad = work / "bad"
    for args, needle in ((["--target-mean-cm", 0], "target-mean-cm must be > 0"),
                         (["--target-mean-cm", -1], "target-mean-cm must be > 0"),
                         (["--box", "speed=0.5:0.5"], "empty box for speed"),
                         (["--box", "speed=0.5"], "expected NAME=LO:HI"),
                         (["--box", "colour=1:2"], "not a continuous trajectory parameter"),
                         (["--fixed", "speed=0.3", "--box", "speed=0.2:0.4"], "given both as --fixed and as --box"),
                         (["--box", "increment=0:0.5"], "the increment must be > 0 m"),
                         (["--box", "increment=0.2:1.99"], "the increment box's top 1.991 m is wider than the mesh allows"),
                         (["--objective", "section", "--box", "increment=0.2:0.5"], "only with --objective lining"),
                         (["--from", work], "no sweep dataset"),
                         (["--from", work / "nope"], "no such directory")):
        rc, so, se = call(base + args + ["--out", bad])
        assert_one_error_line(rc, se, needle)
        assert not bad.exists()
