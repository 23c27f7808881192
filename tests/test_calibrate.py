"""Calibration of the spray parameters (shotsim.calibrate, sweeps.calibrate, `shotsim calibrate`, model.json).

One synthetic pair shared by the module: a 2 m tunnel of 40 cm² faces (`shotsim tunnel`), one straight-circles
section executed at constant speed (its log written as the emulator writes one), the "true" layer from hidden
parameters (efficiency 0.85, spread 1.15, the crown's zone term 1.5x, rebound on concrete 0.05) with 3 mm noise
per face; the fit is `shotsim calibrate`'s on that pair, read back from its files. The fit must recover every
identifiable parameter within 5 %, predict another trajectory within 10 mm per m² at p95 (the prior model
missing it by more), and its gradients must match float64 finite differences of the loss computed by
shotsim.reference.
"""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from cli_util import assert_one_error_line, cache, call, work, write_measured_dir  # noqa: F401  (fixtures)

import tolerances as tol

HIDDEN = dict(efficiency=0.85, spread=1.15, rebound_zone=0.225, rebound_concrete=0.05)
TRAJ = dict(path="straight-circles", speed=0.5, radius=0.2, frequency=3.0, points_per_circle=8, y0=0.0)
OTHER = dict(path="straight-circles", speed=0.4, radius=0.3, frequency=2.0, points_per_circle=8, y0=0.1)
NOISE_M = 0.003


def _steps(sim, traj):
    from shotsim.executed import executed_steps, planned_log

    out = sim.run(traj)
    n = int(out.n_steps)
    t, p, a, s = planned_log(np.asarray(out.tcp)[:n], np.asarray(out.axis)[:n], speed=traj.speed)
    return (t, p, a, s), executed_steps(t, p, a, s, dt=traj.dt, period=traj.period, duty=traj.duty,
                                        flow_high=traj.flow_high)


@pytest.fixture(scope="module")
def pair(work):
    """The synthetic pair: mesh, run dir (simulate --executed), measured dir; the sim (calibration model), the
    executed steps, the true layer and the fit."""
    from planner.scene_cache import load_scene_for
    from robot_link.emulator import write_log_arrays
    from shotsim import SprayParams, Simulator, Trajectory
    from sweeps import calibrate as cal

    mesh = work / "tunnel.ply"
    rc, _, err = call(["tunnel", "--out", mesh, "--length", 2, "--face-area-cm2", 40, "--seed", 3])
    assert rc == 0, err
    scene, _ = load_scene_for(str(mesh))
    sim = Simulator(scene, cal.calibration_model())
    traj = Trajectory(**TRAJ)
    (t, p, a, s), steps = _steps(sim, traj)
    log = work / "executed.csv"
    n = t.shape[0]
    write_log_arrays(str(log), {"t_s": t, "seq": np.zeros(n, int), "q": np.zeros((n, 6)), "tcp": p, "axis": a,
                                "spray": s})
    (work / "traj.json").write_text(json.dumps(traj.to_dict()))
    run = work / "run"
    rc, _, err = call(["simulate", "--mesh", mesh, "--params", work / "traj.json", "--executed", log, "--out", run,
                       "-q"])
    assert rc == 0, err
    true = SprayParams.of(**HIDDEN)
    h = cal.predict_layer(sim, steps, true)
    rng = np.random.default_rng(7)
    noisy = h + rng.normal(0.0, NOISE_M, h.shape)
    measured = write_measured_dir(work / "measured", scene, noisy, np.full(h.shape, NOISE_M))
    meas = cal.read_measured(str(measured), scene)
    # the fit is the command's (`shotsim calibrate`, sweeps.calibrate.fit_params on the run's executed log), read
    # back from what it wrote: model.json's parameters and calibration.json's fit
    out = work / "cal"
    rc, stdout, err = call(["calibrate", "--measured", measured, "--run", run, "--out", out, "--no-validate"])
    assert rc == 0, err
    from shotsim.model_file import read_model_file
    doc = json.loads((out / "calibration.json").read_text())
    fit = SimpleNamespace(**doc["fit"], params=read_model_file(str(out / "model.json"))[1])
    return {"mesh": mesh, "run": run, "measured": measured, "sim": sim, "steps": steps, "true": true, "meas": meas,
            "fit": fit, "log": log, "cal_out": out, "cal_stdout": stdout}


def test_recovers_the_identifiable_parameters(pair):
    fit = pair["fit"]
    assert {"efficiency", "spread", "rebound_zone"} <= set(fit.free)
    for name in fit.free:
        truth = float(np.asarray(getattr(pair["true"], name)))
        assert abs(fit.values[name] - truth) <= 0.05 * truth, (name, fit.values[name], truth, fit.se)
        assert 0 < fit.se[name] < 0.05 * truth
    # efficiency against the base rebound: the data cannot separate them, so the base is held at its prior
    assert "rebound_base" in fit.held and fit.values["rebound_base"] == pytest.approx(0.1)
    for name, why in fit.held.items():
        assert "not separable" in why or "not determined" in why
    assert fit.chi2_reduced == pytest.approx(1.0, abs=0.1)       # the noise the pair was made with
    # the identifiability checks at the prior and the optimum and the covariance reuse the solver's Jacobians at
    # its start and end: one evaluation per trial step and one for the start, at most the iterations counted
    assert 2 <= fit.jacobians <= fit.iterations, (fit.jacobians, fit.iterations)
    assert all(abs(v) <= 1.0 for row in fit.corr.values() for v in row.values())


def test_predicts_another_trajectory(pair):
    from shotsim import SprayParams, Trajectory
    from sweeps import calibrate as cal

    sim = pair["sim"]
    _, steps = _steps(sim, Trajectory(**OTHER))
    truth = cal.predict_layer(sim, steps, pair["true"])
    wall = sim.scene.face_centroids[:, 2] > sim.scene.ground_z + 0.01
    fitted = cal.cell_errors(sim.scene, cal.predict_layer(sim, steps, pair["fit"].params), truth, wall)
    prior = cal.cell_errors(sim.scene, cal.predict_layer(sim, steps, SprayParams.of()), truth, wall)
    assert fitted["cells"] > 10
    assert fitted["p95_mm"] <= 10.0
    assert prior["p95_mm"] > 2 * fitted["p95_mm"], (fitted, prior)


def test_rebound_on_concrete_zero_changes_nothing(pair):
    """The default (rebound on concrete 0): the layered model is one kernel call up to float32 summation order,
    and a layer already on the wall changes no bit of a step's deposit."""
    import jax.numpy as jnp

    from shotsim import calibrate as sc
    from shotsim.kernel import deposit
    from shotsim.model import SprayParams
    from shotsim.device import device_params

    sim, steps = pair["sim"], pair["steps"]
    dev = sim.dev.with_params(device_params(SprayParams.of()))
    tcp, axis, vol = (jnp.asarray(x) for x in sc.pad_steps(steps.tcp, steps.axis, steps.volume))
    one = np.asarray(deposit(dev, sim.layout, tcp, axis, vol))
    layer = jnp.full(one.shape, 0.01, jnp.float32)
    assert np.array_equal(np.asarray(deposit(dev, sim.layout, tcp, axis, vol, layer0=layer)), one)
    blocks = np.asarray(sc.predict(dev, tcp, axis, vol, jnp.zeros_like(layer), lay=sim.layout))
    # two float32 programs for one trajectory's deposit (tests/tolerances.py), over its real steps
    bound = tol.heightmap(int(np.count_nonzero(np.asarray(vol))))
    np.testing.assert_allclose(blocks, one, rtol=0, atol=bound * one.max())


def test_gradient_matches_float64_finite_differences(flat_scene):
    """d loss / d z of the jitted float32 loss against central differences of the same loss computed with the
    float64 reference deposit (shotsim.reference), blocks and the layer already there included."""
    import jax.numpy as jnp

    from shotsim import Simulator, reference
    from shotsim import calibrate as sc
    from shotsim.model import SprayParams
    from sweeps import calibrate as cal

    sim = Simulator(flat_scene, cal.calibration_model())
    y = np.linspace(-0.4, 0.4, 24)
    tcp = np.stack([np.full_like(y, 1.5), y, 2.0 + 0.3 * np.sin(4 * y)], axis=1)
    axis = np.tile([1.0, 0.0, 0.0], (len(y), 1))
    vol = np.full(len(y), 0.0015)
    sc_tcp, sc_axis, sc_vol = sc.pad_steps(tcp, axis, vol, n_blocks=2, multiple=12)
    layer0 = np.full(flat_scene.n_faces, 0.004)
    true = SprayParams.of(**HIDDEN)
    prior = SprayParams.of(efficiency=0.9, spread=1.1, rebound_zone=0.2, rebound_concrete=0.1, rebound_beta=0.3)
    V, F = flat_scene.vertices, flat_scene.faces

    def ref_layer(params):
        h = np.zeros(flat_scene.n_faces)
        for b in range(2):
            s = slice(b * 12, (b + 1) * 12)
            h += reference.deposit(V, F, sc_tcp[s], sc_axis[s], sc_vol[s], sim.layout.model, params=params,
                                   layer=layer0 + h)
        return h

    rng = np.random.default_rng(1)
    t = ref_layer(true) + rng.normal(0, 0.001, flat_scene.n_faces)
    w = np.full(flat_scene.n_faces, 1.0 / 0.001 ** 2)

    def ref_loss(z):
        vals = sc.fitted_values(z, prior)
        p = SprayParams.of(**vals)
        return 0.5 * np.sum(w * (ref_layer(p) - t) ** 2)

    from shotsim.device import to_sorted_order
    data = sc.CalibData(jnp.asarray(sc_tcp), jnp.asarray(sc_axis), jnp.asarray(sc_vol),
                        *(jnp.asarray(to_sorted_order(sim.dev, a), jnp.float32) for a in (t, w, layer0)))
    z0 = np.array([0.01, 0.02, 0.1, -0.2, 0.1, 0.1])
    _, g = sc.loss_and_grad(jnp.asarray(z0, jnp.float32), sim.dev, data, prior, lay=sim.layout, n_blocks=2)
    g = np.asarray(g)
    eps = 1e-5
    fd = np.array([(ref_loss(z0 + eps * e) - ref_loss(z0 - eps * e)) / (2 * eps) for e in np.eye(6)])
    np.testing.assert_allclose(g, fd, rtol=2e-2, atol=2e-3 * np.abs(fd).max())
    assert np.all(np.abs(fd) > 0)                      # every parameter moves the loss here
    # (Levenberg-Marquardt's convergence to the noise floor: the module's pair, chi2_reduced ~ 1)


def test_model_file_round_trip_and_unknown_keys(tmp_path):
    from shotsim.model import ModelError, SprayModel, SprayParams
    from shotsim.model_file import model_document, model_from_dict, read_model_file

    p = SprayParams.of(**HIDDEN)
    m = SprayModel(max_spread=1.15)
    doc = model_document(m, p, calibration={"note": 1})
    f = tmp_path / "model.json"
    f.write_text(json.dumps(doc))
    m2, p2 = read_model_file(str(f))
    assert m2 == m and p2.record() == p.record()
    for bad, needle in (({"params": {"efficency": 1}}, "efficency"), ({"modle": {}}, "modle"),
                        ({"model": {"nozzle": 1}}, "nozzle"), ({"params": {"spread": "x"}}, "spread"),
                        ({"params": {"spread": 1.2}}, "max_spread")):
        with pytest.raises(ModelError, match=needle):
            model_from_dict(bad)


def test_calibrate_command(pair, work):
    out, stdout = pair["cal_out"], pair["cal_stdout"]
    assert "calibrated" in stdout and "held" in stdout
    doc = json.loads((out / "model.json").read_text())
    assert set(doc) == {"params", "model", "calibration"}
    assert doc["params"]["efficiency"] == pytest.approx(0.85, rel=0.05)
    assert doc["params"]["spread"] == pytest.approx(1.15, rel=0.05)
    assert doc["model"]["max_spread"] >= doc["params"]["spread"]
    ins = doc["calibration"]["in_sample"]
    assert ins["fitted"]["p95_mm"] < ins["prior"]["p95_mm"]
    rc, _, err = call(["simulate", "--mesh", pair["mesh"], "--params", work / "traj.json", "--model",
                       out / "model.json", "--out", work / "sim-fitted", "-q"])
    assert rc == 0, err
    fitted = json.loads((work / "sim-fitted" / "metrics.json").read_text())
    planned = json.loads((pair["run"] / "metrics.json").read_text())
    assert fitted["sections"]["3/3"]["mean_cm"] < planned["sections"]["3/3"]["mean_cm"]   # efficiency 0.85


def test_bad_input_one_line(pair, work, tmp_path):
    bad_model = tmp_path / "bad.json"
    bad_model.write_text(json.dumps({"params": {"effciency": 0.9}}))
    rc, _, err = call(["simulate", "--mesh", pair["mesh"], "--model", bad_model, "--out", tmp_path / "s"])
    assert_one_error_line(rc, err, "effciency")
    rc, _, err = call(["calibrate", "--measured", pair["measured"], "--run", pair["run"], "--model", bad_model,
                       "--out", tmp_path / "c"])
    assert_one_error_line(rc, err, "effciency")
    # a measured layer on another mesh
    from planner.scene_build import build_scene
    from planner.tunnel import make_tunnel
    other = build_scene(make_tunnel(length=1.0, face_area_cm2=40.0, seed=1), name="other")
    wrong = write_measured_dir(tmp_path / "wrong", other, np.zeros(other.n_faces), np.full(other.n_faces, 0.003))
    rc, _, err = call(["calibrate", "--measured", wrong, "--run", pair["run"], "--out", tmp_path / "c"])
    assert_one_error_line(rc, err, "faces")
    # a run without an executed log, and a log without sprayed steps
    rc, _, err = call(["calibrate", "--measured", pair["measured"], "--run", tmp_path, "--out", tmp_path / "c"])
    assert_one_error_line(rc, err, "metrics.json")
    import shutil
    from robot_link.emulator import read_log, write_log_arrays
    run2 = tmp_path / "run2"
    shutil.copytree(pair["run"], run2)
    log = read_log(str(pair["log"]))
    log["spray"] = np.zeros_like(log["spray"])
    write_log_arrays(str(tmp_path / "off.csv"), log)
    ex = json.loads((run2 / "executed" / "metrics.json").read_text())
    ex["log"] = str(tmp_path / "off.csv")
    (run2 / "executed" / "metrics.json").write_text(json.dumps(ex))
    rc, _, err = call(["calibrate", "--measured", pair["measured"], "--run", run2, "--out", tmp_path / "c"])
    assert_one_error_line(rc, err, "never on")


def test_demo_loop_on_the_pair(pair, work):
    """The demo's site loop (shotsim_cli.demo_loop.loop) on the pair's executed run: the stand-in tunnel
    (demo_loop.TRUE_PARAMS) scanned (3 mm noise, 2 % dust), measured on the run's mesh over the run's band,
    calibrated and touched up (no collision checks: tests/test_touchup.py), against a requirement the default
    model's prediction meets (95 % of its mean, 90 % of its per-m² minimum, over the faces measure judges). The
    measured layer is the stand-in's within 3 mm per m² at p95 (its noise averaged over a cell); it misses the
    requirement as the stand-in does; the fitted efficiency is the stand-in's within 0.03 and the fitted model
    predicts the measured layer better than the default one;
    after the touch-up the predicted layer passes, and so does the stand-in with the executed plan; the ledger
    of both passes balances and the touch-up's pumped volume is its executed plan's."""
    from planner.compliance import judge_layer
    from planner.measure import MeasureSpec, reference_mask
    from planner.scene_build import find_ground_z
    from shotsim.goal import Goal, judged_wall
    from shotsim_cli import demo_loop

    sim, run_dir = pair["sim"], pair["run"]
    planned = np.load(run_dir / "heightmap.npy").astype(np.float64)
    executed = np.load(run_dir / "executed" / "heightmap.npy").astype(np.float64)
    run, width = {"sections": 1, "increment_m": 0.6, "centre_m": 0.0}, 0.6
    band = demo_loop.judged_band(run, width)
    assert band == pytest.approx((-0.3, 0.3))
    sc, spec = sim.scene, MeasureSpec()
    c = sc.face_centroids                                    # the faces measure judges (planner.measure_scans)
    ground = find_ground_z(sc.vertices, sc.faces)
    judged = ~reference_mask(c, ground, spec)[0] & judged_wall(c[:, 2], ground) & (np.abs(c[:, 1]) <= 0.3)
    st = judge_layer(Goal.parse("mean>=1cm"), executed, sc.vertices, sc.faces, sc.axis_xz, judged)["stats"]
    require = f"mean>={0.95 * st['mean_cm']:.2f}cm,min>={0.9 * st['m2_min_cm']:.2f}cm/m2"
    lines = []
    out = demo_loop.loop(str(work / "loop"), str(run_dir), run, width, planned, executed, say=lines.append,
                         command=lambda *a: lines.append(" ".join(map(str, a))), require=require, collisions=False)
    names = [s["stage"] for s in out["stages"]]
    assert [n.split(":")[0] for n in names] == ["predicted", "predicted", "measured", "calibrated prediction",
                                                "after touch-up", "after touch-up", "after touch-up"], names
    pred, meas, after, after_true = (out["stages"][i] for i in (1, 2, 4, 6))
    assert pred["passes"] and not meas["passes"] and "FAIL" in meas["note"], (require, out["stages"])
    err = out["errors"]
    assert err["measured_vs_tunnel"]["p95_mm"] <= 3.0, err
    assert err["calibrated_vs_measured"]["p95_mm"] < err["default_vs_measured"]["p95_mm"], err
    p = out["params"]      # one section: the spread trades against the rebound on concrete (the demo's run separates them)
    assert "efficiency" in p["free"] and abs(p["fitted"]["efficiency"] - 0.88) < 0.03, p
    assert after["passes"] and after_true["passes"], out["stages"]
    assert after["mean_cm"] > meas["mean_cm"] and after["min_cm"] > meas["min_cm"]
    led = out["ledger"]
    assert set(led) == {"pass 1, stand-in", "pass 1, calibrated", "touch-up, calibrated", "touch-up, stand-in"}
    for v in led.values():
        assert abs(v["balance"]) < 1e-6 and v["pumped_m3"] > 0
    assert led["pass 1, stand-in"]["pumped_m3"] == led["pass 1, calibrated"]["pumped_m3"]     # the same log
    assert led["touch-up, calibrated"]["pumped_m3"] == pytest.approx(out["touchup"]["executed"]["pumped_m3"], rel=1e-9)
    from results.touchup_rounds import ROUNDS                # the rounds closing the touch-up over its execution
    rounds, ex = out["touchup"]["rounds"], out["touchup"]["executed"]
    assert 1 <= len(rounds) <= ROUNDS and [r["round"] for r in rounds] == list(range(1, len(rounds) + 1))
    kept = [r for r in rounds if "executed" in r][-1]        # (a round whose passes cannot be joined: plan_error)
    assert kept["executed"] == {k: ex[k] for k in ("mean_cm", "min_m2_cm", "passes")}, (rounds, ex)
    assert after["concrete_m3_per_m"] == pytest.approx(
        (led["pass 1, calibrated"]["pumped_m3"] + led["touch-up, calibrated"]["pumped_m3"]) / 0.6)
    files = {k: set(v["files"]) for k, v in out["outputs"].items()}
    assert {"before.ply", "after.ply", "scan.json"} <= files["scan"] and "measure.json" in files["measure"]
    assert "model.json" in files["calibrate"] and {"touchup.json", "passes.csv", "plan.json"} <= files["touchup"]
    assert any(line.startswith("touchup --measured") for line in lines)
