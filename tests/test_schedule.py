"""Speed schedules (issue 16, shotsim.schedule, docs/model.md "Speed schedules"): step positions against the
float64 ODE reference (shotsim.reference.scheduled_arc), the culled kernel against the dense reference deposit,
unscheduled results unchanged, gradients of the lining objective in the knots and the off-speed factor
against float64 central differences, T_end in analytic cases. Small scenes, few compilations."""
import dataclasses
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from cli_util import use_cache

from shotsim import ParamError, Simulator, Trajectory, reference, schedule, stack_arrays
from shotsim.simulate import Shapes, trajectory_steps

import tolerances as tol



@pytest.fixture(scope="module")
def sim(coarse_scene):
    return Simulator(coarse_scene)


def _pump(t: Trajectory) -> dict:
    f32 = lambda x: float(np.float32(x))          # the kernel's float32 values
    return dict(period=f32(t.period), duty=f32(t.duty), phase=f32(t.phase), off_speed_factor=f32(t.off_speed_factor),
                tcp_accel=f32(t.tcp_accel))


def _reference_steps(t: Trajectory, points, axes, sigma, n: int, extra: int = 0):
    """The ODE reference's steps 1..n (tcp, axis) along the kernel's own polygon, and T_end."""
    times = np.arange(1, n + 1 + extra) * float(np.float32(t.dt))
    s, t_end = reference.scheduled_arc(points, sigma, t.speed_knots, times, speed=float(np.float32(t.speed)),
                                       **_pump(t))
    tcp, axis = reference.polygon_points(points, axes, s[:n])
    return tcp, axis, t_end


# ---- (a) step positions against the ODE reference; (b) the culled kernel against the dense reference -------

# a ~40 m polygon (float32 keeps its steps within 1e-5 m of the float64 ODE)
CIRCLES = Trajectory(path="straight-circles", speed=0.5, radius=0.3, frequency=1.0, points_per_circle=8, dt=0.5)
CIRCLE_CASES = [     # one spec (K = 4, fixed sizes): one compilation of simulate_one for all of them and ONES
    dataclasses.replace(CIRCLES, speed_knots=(1.0, 1.6, 0.7, 1.2), off_speed_factor=0.5),                   # ramps
    dataclasses.replace(CIRCLES, speed_knots=(1.0, 1.6, 0.7, 1.2), off_speed_factor=0.0, tcp_accel=1e6),   # none
    dataclasses.replace(CIRCLES, speed_knots=(0.8, 1.3, 1.3, 0.9), off_speed_factor=1.5, phase=0.7),
    dataclasses.replace(CIRCLES, speed_knots=(1.4, 0.6, 1.0, 1.0)),                                       # f = 1
]
ONES = dataclasses.replace(CIRCLES, speed_knots=(1.0, 1.0, 1.0, 1.0))
CIRCLE_SHAPES = Shapes(n_vertices=256, n_steps=256, n_steps_real=0)     # what Simulator.measure gives them
ZIGZAG_CASES = [   # f = 0 with ramps as long as the gap (they meet), and f = 0.5 without ramps
    Trajectory(path="zigzag", speed=0.5, h_dist=0.4, v_dist=0.5, dt=0.5, speed_knots=(1.0, 0.6, 1.4),
               off_speed_factor=0.0, tcp_accel=0.5),
    Trajectory(path="zigzag", speed=0.4, h_dist=0.4, v_dist=0.5, dt=0.5, speed_knots=(0.9, 1.3, 1.0),
               off_speed_factor=0.5, tcp_accel=1e6, phase=1.2),
]


@pytest.fixture(scope="module")
def circle_runs(sim):
    """sim.run of each CIRCLE_CASES set and of ONES (all one compilation) and their PathVertices."""
    return [(sim.run(t, CIRCLE_SHAPES), sim.path(t, CIRCLE_SHAPES.n_vertices)) for t in CIRCLE_CASES + [ONES]]


def _check_steps(t, tcp, axis, valid, vols, pv, n):
    """Steps 1..n of one set against the ODE reference; returns the reference's T_end."""
    assert n > 100 and bool(valid[:n].all()) and not bool(valid[n:].any())
    assert int(pv.n_valid) < len(np.asarray(pv.points))                    # the padded sizes hold the path
    ref_tcp, ref_axis, t_end = _reference_steps(t, np.asarray(pv.points), np.asarray(pv.axes),
                                                np.asarray(pv.sigma), n, extra=3)
    assert np.abs(tcp[:n] - ref_tcp).max() <= 1.5e-5, np.abs(tcp[:n] - ref_tcp).max()
    assert np.abs(axis[:n] - ref_axis).max() <= 1e-5
    assert n == int(np.floor(t_end / float(np.float32(t.dt)) + 1e-6))
    assert float(vols[n:].sum()) == 0.0 and float(vols[:n].sum()) > 0
    return t_end


def test_step_positions_match_the_ode_reference_circles(circle_runs):
    """Each step's TCP and axis from the closed-form Phi^-1(speed G(i dt)) against RK4 of ds/dt = speed k g
    (float64) along the same polygon: within 1.5e-5 m (float32 times and arc lengths), the real step count
    floor(T_end / dt), projection_time_s = T_end within 2e-5 s."""
    for t, (out, pv) in zip(CIRCLE_CASES, circle_runs):
        t_end = _check_steps(t, np.asarray(out.tcp), np.asarray(out.axis), np.asarray(out.valid),
                             np.asarray(out.volume), pv, int(out.n_steps))
        assert float(out.metrics["projection_time_s"]) == pytest.approx(t_end, abs=2e-5)


def test_step_positions_match_the_ode_reference_zigzag(sim):
    """As the circles, for a zigzag (trajectory_steps alone, no deposit: a cheap compilation)."""
    spec = sim.spec(ZIGZAG_CASES[0], n_vertices=2048, n_steps=512)
    pv, st, vols, n_real = jax.jit(jax.vmap(lambda d, a: trajectory_steps(d, a, spec), in_axes=(None, 0)))(
        sim.dev, stack_arrays(ZIGZAG_CASES))          # the scene an argument, not a constant of the trace
    for b, t in enumerate(ZIGZAG_CASES):
        one = jax.tree_util.tree_map(lambda x: np.asarray(x)[b], pv)
        _check_steps(t, np.asarray(st.tcp[b]), np.asarray(st.axis[b]), np.asarray(st.valid[b]),
                     np.asarray(vols[b])[:, 0], one, int(n_real[b]))


def test_culled_kernel_matches_reference_deposit(sim, coarse_scene, circle_runs):
    """The scheduled steps' heightmap (culled kernel) against the dense float64 reference deposit of the ODE
    reference's steps and the reference flow volumes: within 1e-4 x max."""
    t = CIRCLE_CASES[0]
    out, pv = circle_runs[0]
    n = int(out.n_steps)
    tcp, axis, _ = _reference_steps(t, np.asarray(pv.points), np.asarray(pv.axes), np.asarray(pv.sigma), n)
    vol = reference.step_volumes(n, t.dt, t.period, t.duty, t.flow_high, t.phase)
    ref = reference.deposit(coarse_scene.vertices, coarse_scene.faces, tcp, axis, vol)
    h = sim.to_mesh_order(out.heightmap)
    assert ref.max() > 0
    assert np.abs(h - ref).max() <= 1e-4 * ref.max(), (np.abs(h - ref).max(), ref.max())


def test_batch_rows_equal_single_runs(sim, circle_runs):
    """The flat batched path (run_many) gives each scheduled set's single-run step count, projection time
    and heightmap (within 2e-4 x max: the batched kernel sums in another order). Three sets: each step's
    search of its own set's Phi table in the flat (B K,) view (two sets would not catch a search that
    strays into the next set's table)."""
    shapes = [CIRCLE_SHAPES._replace(n_steps_real=int(o.n_steps) + 1) for o, _ in circle_runs[:3]]
    res = sim.run_many(CIRCLE_CASES[:3], shapes=shapes)       # known sizes: no sizing compilations
    for k, (out, _) in enumerate(circle_runs[:3]):
        assert int(res.steps[k]) == int(out.n_steps)
        ref_max = float(np.asarray(out.heightmap).max())
        assert np.abs(res.heightmaps[k] - np.asarray(out.heightmap)).max() <= 2e-4 * ref_max
        assert float(res.metrics["projection_time_s"][k]) == pytest.approx(float(out.metrics["projection_time_s"]),
                                                                          rel=1e-6)


# pump sync with the robot waiting through each gap, no ramps, k = 1: the speed is g alone
LOCKED = dataclasses.replace(CIRCLES, speed_knots=(1.0, 1.0, 1.0, 1.0), off_speed_factor=0.0, tcp_accel=1e6,
                             phase=0.4)


def test_pump_phases_are_locked_under_a_schedule(sim):
    """simulate_phases of a scheduled set over K = 3 pump phases: phase k is the set with its phase (flow AND
    g's sync_phase) moved by k P / K run alone (K = 1), within tol.heightmap of max: two float32 evaluations
    of one trajectory, the phase shifted inside the kernel in one and in the set in the other (3.8e-4 x max
    here; 1.3e-6 m of 0.06 m measured under AVX2). The open-loop phase (only the flow's phase moved, g on the
    nominal clock) differs by > 5 % of max (54 % and 86 % here)."""
    from shotsim.objective import simulate_phases

    K = 3
    sizes = dict(n_vertices=CIRCLE_SHAPES.n_vertices, n_steps=CIRCLE_SHAPES.n_steps)
    a = LOCKED.arrays()
    h, n_real, _, _ = jax.jit(lambda d, t: simulate_phases(d, t, sim.spec(LOCKED, n_phases=K, **sizes)))(sim.dev, a)
    h = np.asarray(h)
    shift = [a.period * np.float32(k) / np.float32(K) for k in range(K)]          # the kernel's float32 shifts
    alone = [a._replace(phase=a.phase + s, sync_phase=a.sync_phase + s) for s in shift]
    open_loop = [a._replace(phase=a.phase + s) for s in shift[1:]]
    one = sim.spec(LOCKED, **sizes)
    stacked = jax.tree_util.tree_map(lambda *x: np.stack(x), *(alone + open_loop))
    ref, n_ref, _, _ = jax.jit(jax.vmap(lambda d, t: simulate_phases(d, t, one), in_axes=(None, 0)))(sim.dev, stacked)
    ref = np.asarray(ref)[:, 0]
    assert int(n_real) == int(n_ref[0]) and int(np.max(n_ref)) < CIRCLE_SHAPES.n_steps - 8
    bound = tol.heightmap(int(n_real))
    for k in range(K):
        assert np.abs(h[k] - ref[k]).max() <= bound * ref[k].max(), (k, np.abs(h[k] - ref[k]).max(), ref[k].max())
        if k:
            gap = np.abs(h[k] - ref[K + k - 1]).max()
            assert gap > 0.05 * ref[k].max(), (k, gap)


# ---- (c) unscheduled results unchanged ----------------------------------------------------------------

# recorded with the code before speed schedules (commit 70e078f): sim.run(CIRCLES, CIRCLE_SHAPES) on the
# coarse tunnel (the heightmap's bytes were identical too: sha256 cbad433a992cbd7b...)
BASE_RECORD = dict(steps=141, projection_time_s=70.99533081054688, mean_cm=0.7376807332038879,
                   nstd=1.3422746658325195, max_cm=5.222565174102783, h_sum=38.41841045291591)


_RECORDED_RUN = """
import json, sys
import numpy as np
from shotsim import Simulator, Trajectory, load_scene
from shotsim.simulate import Shapes
scene, traj, shapes = load_scene(sys.argv[1]), Trajectory(**json.loads(sys.argv[2])), Shapes(*json.loads(sys.argv[3]))
out = Simulator(scene).run(traj, shapes)
h = np.asarray(out.heightmap)
np.save(sys.argv[4], h)
print(json.dumps({"steps": int(out.n_steps), "h_sum": float(h.astype(np.float64).sum()),
                  **{k: float(v) for k, v in out.metrics.items()}}))
"""


def _recorded_run(scene, tmp_path):
    """sim.run(CIRCLES, CIRCLE_SHAPES) in a child process under the user's XLA flags (conftest.py: the suite
    itself compiles with LLVM optimisation level 0, whose float32 results may differ in the last bit from
    the default's, at which the record was made): (metrics dict with steps and h_sum, heightmap (nf,))."""
    from shotsim.scene import save_scene

    save_scene(scene, tmp_path / "coarse.npz")
    env = {**os.environ, "XLA_FLAGS": os.environ.get("SHOTSIM_TEST_USER_XLA_FLAGS", "")}
    args = [str(tmp_path / "coarse.npz"), json.dumps(dataclasses.asdict(CIRCLES)), json.dumps(list(CIRCLE_SHAPES)),
            str(tmp_path / "h.npy")]
    done = subprocess.run([sys.executable, "-c", _RECORDED_RUN, *args], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1]), np.load(tmp_path / "h.npy")


def test_unscheduled_results_unchanged(sim, circle_runs, tmp_path):
    """The default set runs the unscheduled code path: its values are those recorded before schedules (run
    as a user runs it: XLA's default code generation, in a child process), the step count exactly, the
    times, means and heightmap within the float32 bounds of tests/tolerances.py (the record was made on one
    CPU; another emits other machine code); knots all 1 run the scheduled path to the same steps and
    heightmap within the same bounds."""
    rec, h_rec = _recorded_run(sim.scene, tmp_path)          # the recorded run's sizes
    steps, n_faces = BASE_RECORD["steps"], int(np.count_nonzero(h_rec))
    length_m = BASE_RECORD["projection_time_s"] * CIRCLES.speed
    t_tol = tol.path_length(CIRCLE_SHAPES.n_vertices - 1, length_m)
    nstd_tol = tol.nstd(n_faces, steps, BASE_RECORD["nstd"], BASE_RECORD["max_cm"] / BASE_RECORD["mean_cm"])
    assert rec["steps"] == steps
    assert rec["projection_time_s"] == pytest.approx(BASE_RECORD["projection_time_s"], rel=t_tol, abs=0)
    assert rec["mean_cm"] == pytest.approx(BASE_RECORD["mean_cm"], rel=tol.mean(n_faces, steps), abs=0)
    assert rec["nstd"] == pytest.approx(BASE_RECORD["nstd"], rel=nstd_tol, abs=0)
    assert rec["max_cm"] == pytest.approx(BASE_RECORD["max_cm"], rel=tol.heightmap(steps), abs=0)
    assert rec["h_sum"] == pytest.approx(BASE_RECORD["h_sum"], rel=tol.layer_sum(steps), abs=0)
    out = sim.run(CIRCLES, CIRCLE_SHAPES)         # in this process (LLVM level 0): another code generation
    h = np.asarray(out.heightmap)
    m = {k: float(v) for k, v in out.metrics.items()}
    assert int(out.n_steps) == rec["steps"] and np.abs(h - h_rec).max() <= tol.heightmap(steps) * h_rec.max()
    ones, _ = circle_runs[-1]
    assert int(ones.n_steps) == BASE_RECORD["steps"]
    assert float(ones.metrics["projection_time_s"]) == pytest.approx(m["projection_time_s"], rel=t_tol)
    assert np.abs(np.asarray(ones.heightmap) - h).max() <= tol.heightmap(steps) * h.max()
    assert float(ones.metrics["nstd"]) == pytest.approx(m["nstd"], rel=nstd_tol)


# ---- (d) gradients of the lining objective in the knots and the off-speed factor: tests/test_lining_objective.py
# (test_gradient_in_trajectory_and_increment_float64: float64 central differences and a no-NaN grid of (knot, f),
# in the one compilation that checks the trajectory's and the increment's gradients)


# ---- (e) T_end and the kinematics in analytic cases ------------------------------------------------------

PHI_TABLE, PHI_INVERSE = jax.jit(schedule.phi_table), jax.jit(schedule.phi_inverse)
END_TIME, PUMP_TIME, PUMP_TIME_INVERSE = (jax.jit(schedule.end_time), jax.jit(schedule.pump_time),
                                          jax.jit(schedule.pump_time_inverse))


def _pump_arrays(**kw):
    t = dataclasses.replace(Trajectory(), **kw)
    return t.arrays()


def test_phi_table_analytic():
    """k = c: Phi = L / c; k from a to b over one segment: D ln(b / a) / (b - a); equal knots too."""
    L = jnp.array([0.0, 0.3, 0.3, 1.0, 2.5])
    np.testing.assert_allclose(np.asarray(PHI_TABLE(L, jnp.full(5, 1.25))), np.asarray(L) / 1.25, rtol=1e-6)
    phi = PHI_TABLE(jnp.array([0.0, 2.0]), jnp.array([0.5, 2.0]))
    assert float(phi[-1]) == pytest.approx(2.0 * np.log(4.0) / 1.5, rel=1e-6)
    # the inverse returns the arc length of each time, including inside a segment with varying k
    k = jnp.array([1.0, 0.5, 0.5, 2.0, 1.0])
    phi = PHI_TABLE(L, k)
    s = jnp.linspace(0.0, 2.5, 41)
    Lf, kf = np.asarray(L), np.asarray(k)
    want = []
    for x in np.asarray(s):        # Phi(x) by quadrature of 1 / k, k linear in l between vertices
        u = np.linspace(0.0, x, 20001)
        kk = np.interp(u, Lf[[0, 1, 3, 4]], kf[[0, 1, 3, 4]])
        want.append(np.trapezoid(1.0 / kk, u))
    np.testing.assert_allclose(np.asarray(PHI_INVERSE(L, phi, k, jnp.asarray(want, jnp.float32))),
                               np.asarray(s), atol=2e-6)


def test_end_time_analytic():
    """T_end = G^-1(Phi(L) / speed): f = 1 is L / (speed c) for k = c; f = 0 without ramps is whole periods
    of on time plus the rest; f = 0 with ramps ends each on time h after the edge (the ramp's end); and
    G^-1(G(t)) = t wherever g > 0."""
    a = _pump_arrays(speed=0.5, speed_knots=(1.5, 1.5))
    assert float(END_TIME(jnp.float32(40.0 / 1.5), a)) == pytest.approx(40.0 / (0.5 * 1.5), rel=1e-6)
    P, d = 3.0, 2.0 / 3.0
    for Y, phase in ((10.3, 0.0), (7.0, 0.4)):
        a = _pump_arrays(speed=0.5, period=P, duty=d, phase=phase, off_speed_factor=0.0, tcp_accel=1e9)
        r0 = phase % P                                      # local time at t = 0; on while r < d P
        z = Y + min(r0, d * P)                              # on time counted from the period's start
        m, rest = np.floor(z / (d * P)), z % (d * P)
        want = m * P + rest - r0 if rest > 1e-9 else (m - 1) * P + d * P - r0
        assert float(END_TIME(jnp.float32(Y * 0.5), a)) == pytest.approx(want, abs=2e-5), (Y, phase)
    # f = 0 with ramps (h = 0.125 s), starting mid-gap: five whole on times, ramps included, end h after the
    # fifth on -> off edge (t = 0.5 + 4 P + d P)
    a = _pump_arrays(speed=0.5, period=P, duty=d, phase=2.5, off_speed_factor=0.0, tcp_accel=2.0)
    assert float(END_TIME(jnp.float32(5 * d * P * 0.5), a)) == pytest.approx(0.5 + 4 * P + d * P + 0.125,
                                                                                      abs=2e-5)
    tt = np.linspace(0.0, 40.0, 40001)
    for f in (0.0, 0.4, 1.7):
        pump = dict(period=P, duty=d, phase=0.9, off_speed_factor=f, tcp_accel=1.5)
        pm = schedule.pump_of(_pump_arrays(speed=0.8, **pump))
        t = jnp.linspace(0.05, 40.0, 301)
        G = PUMP_TIME(t, pm)
        g = np.array([reference.pump_factor(x, speed=0.8, **pump) for x in tt])     # G by quadrature of g
        Gq = np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(tt))])
        np.testing.assert_allclose(np.asarray(G), np.interp(np.asarray(t), tt, Gq), atol=2e-5)
        back = np.asarray(PUMP_TIME_INVERSE(G, pm))
        moving = np.interp(np.asarray(t), tt, g) > 0.05
        np.testing.assert_allclose(back[moving], np.asarray(t)[moving], atol=1e-4)
        if f == 0.0:                 # in a gap the inverse is the earliest time: the end of the ramp down
            gap_t = np.asarray(t)[~moving]
            assert (back[~moving] <= gap_t + 1e-4).all() and (back[~moving] < gap_t - 0.01).any()


# ---- the parameter object -----------------------------------------------------------------------------

def test_schedule_parameters_validate_and_round_trip():
    t = Trajectory(speed_knots=[1, 1.2, 0.9], off_speed_factor=0, tcp_accel=3)
    assert t.speed_knots == (1.0, 1.2, 0.9) and t.scheduled and t.n_knots == 3
    assert Trajectory.from_dict(t.to_dict()) == t and t.to_dict()["speed_knots"] == [1.0, 1.2, 0.9]
    assert not Trajectory().scheduled and Trajectory().n_knots == 0
    assert Trajectory(off_speed_factor=0.5).n_knots == 2
    np.testing.assert_array_equal(Trajectory(off_speed_factor=0.5).arrays().speed_knots, [1.0, 1.0])
    assert Trajectory().arrays().speed_knots.shape == (0,)
    for bad, msg in (((1.0,), "2 to 64"), ((1.0, 0.0), "> 0"), ((1.0, float("inf")), "> 0"),
                     ((1.0,) * 65, "2 to 64"), ((1.0, -2.0), "> 0")):
        with pytest.raises(ParamError, match=msg):
            Trajectory(speed_knots=bad).validate()
    with pytest.raises(ParamError, match="off_speed_factor"):
        Trajectory(off_speed_factor=-0.1).validate()
    with pytest.raises(ParamError, match="tcp_accel"):
        Trajectory(tcp_accel=0.0).validate()
    with pytest.raises(ParamError, match="speed_knots"):
        Trajectory.from_dict({"speed_knots": "1,2"})


def test_knot_factor():
    np.testing.assert_allclose(schedule.knot_factor(np.array([1.0, 2.0, 0.5]), np.array([0.0, 0.25, 0.75, 1.0, 1.5])),
                               [1.0, 1.5, 1.25, 0.5, 0.5])
    np.testing.assert_array_equal(schedule.knot_factor(np.zeros(0), np.array([0.2, 0.9])), [1.0, 1.0])
    got = schedule.knot_factor(jnp.array([1.0, 2.0, 0.5]), jnp.array([0.25]))
    assert isinstance(got, jax.Array) and float(got[0]) == pytest.approx(1.5)


def test_batch_needs_one_knot_count(sim):
    with pytest.raises(ParamError, match="speed knots"):
        sim.measure([CIRCLES, ONES, dataclasses.replace(CIRCLES, speed_knots=(1.0, 1.0, 1.0))])


# ---- Parquet, run ids, the command line ---------------------------------------------------------------

def test_parquet_list_column_round_trip(tmp_path):
    """speed_knots is a list<double> column; a row reads back into the same Trajectory (an unscheduled one
    as an empty list); run ids of unscheduled sets are those of datasets written before the schedule."""
    import pyarrow as pa

    from results.analysis import trajectory_of
    from results.dataset import read
    from sweeps import dataset

    assert dataset.metrics_schema().field("speed_knots").type == pa.list_(pa.float64())
    trajs = [Trajectory(speed_knots=(1.0, 1.25, 0.75), off_speed_factor=0.0, tcp_accel=1.5), Trajectory()]
    cols = dataset.METRIC_COLUMNS + dataset.EXTRA_COLUMNS + dataset.LINING_COLUMNS
    (tmp_path / "metrics").mkdir()
    dataset.write_batch(str(tmp_path), trajs, ["a", "b"], {c: np.zeros(2) for c in cols}, [1, 2], provenance={"batch_wall_s": 0.0})
    rows = read(str(tmp_path)).to_pylist()
    assert [r["speed_knots"] for r in rows] == [[1.0, 1.25, 0.75], []]
    assert [trajectory_of(r) for r in rows] == trajs
    # ids recorded with the code before speed schedules (commit 70e078f)
    assert dataset.run_id(Trajectory(), "abc", {"m": 1}) == "b640ec44213a63fa"
    assert dataset.run_id(Trajectory(path="zigzag", h_dist=0.3, v_dist=0.2), "abc", {"m": 1}) == "2efe7b78099db7d4"
    assert dataset.run_id(Trajectory(off_speed_factor=0.5), "abc", {"m": 1}) != "b640ec44213a63fa"


def _cli(argv):
    import contextlib
    import io

    from shotsim_cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    return rc, out.getvalue(), err.getvalue()


def test_cli_schedule_flags(tmp_path):
    """The flags and --params lists reach the Trajectory; bad values: one error line and exit 2 (checked before
    any scene is loaded)."""
    import argparse
    import json

    from shotsim_cli.params import add_trajectory_arguments, trajectory_from_args

    p = argparse.ArgumentParser()
    p.add_argument("--params")
    add_trajectory_arguments(p)
    t = trajectory_from_args(p.parse_args(["--speed-knots", "1,1.2,0.9", "--off-speed-factor", "0", "--tcp-accel", "3"]))
    assert (t.speed_knots, t.off_speed_factor, t.tcp_accel) == ((1.0, 1.2, 0.9), 0.0, 3.0)
    (tmp_path / "p.json").write_text(json.dumps({"params": t.to_dict()}))
    assert trajectory_from_args(p.parse_args(["--params", str(tmp_path / "p.json")])) == t
    assert trajectory_from_args(p.parse_args(["--params", str(tmp_path / "p.json"), "--speed-knots", "none",
                                              "--off-speed-factor", "1"])) == dataclasses.replace(
        t, speed_knots=(), off_speed_factor=1.0)
    run = ["simulate", "--path", "straight", "--out", tmp_path / "bad"]
    for bad, needle in ((["--speed-knots", "1,0"], "speed_knots"), (["--speed-knots", "1"], "2 to 64"),
                        (["--speed-knots", "1,x"], "--speed-knots"), (["--off-speed-factor", "-1"], "off_speed_factor"),
                        (["--tcp-accel", "0"], "tcp_accel"), (["--speed-knots", ",".join(["1"] * 65)], "2 to 64"),
                        (["--speed-knots", "1,nan"], "speed_knots")):
        rc, _, err = _cli(run + bad)
        assert rc == 2 and len(err.splitlines()) == 1 and err.startswith("shotsim: error: ") and needle in err, err
    (tmp_path / "bad.json").write_text(json.dumps({"speed_knots": "1,2"}))
    rc, _, err = _cli(run + ["--params", tmp_path / "bad.json"])
    assert rc == 2 and len(err.splitlines()) == 1 and "list of numbers" in err, err


def test_cli_simulate_with_a_schedule(tmp_path, monkeypatch, circle_runs):
    """`shotsim simulate --speed-knots ... --off-speed-factor 0` end to end, lining included: the same steps
    and projection time as the library's run of the same set (CIRCLE_CASES[1] on the coarse tunnel, whose
    compilation it shares)."""
    import json

    use_cache(monkeypatch, str(tmp_path / "cache"))
    mesh = tmp_path / "coarse.ply"
    assert _cli(["tunnel", "--out", mesh, "--length", 2, "--face-area-cm2", 40, "--seed", 3])[0] == 0
    t = CIRCLE_CASES[1]
    rc, _, err = _cli(["simulate", "--mesh", mesh, "--path", t.path, "--speed", t.speed, "--radius", t.radius,
                       "--frequency", t.frequency, "--points-per-circle", t.points_per_circle, "--dt", t.dt,
                       "--speed-knots", ",".join(map(str, t.speed_knots)), "--off-speed-factor", "0",
                       "--tcp-accel", t.tcp_accel, "--json", "--out", tmp_path / "s"])
    assert rc == 0, err
    m = json.loads((tmp_path / "s" / "metrics.json").read_text())
    assert m["params"]["speed_knots"] == list(t.speed_knots) and m["params"]["off_speed_factor"] == 0.0
    out, _ = circle_runs[1]
    assert m["steps"] == int(out.n_steps)
    assert m["projection_time_s"] == pytest.approx(float(out.metrics["projection_time_s"]), rel=1e-5)
    assert m["lining"]["mean_cm"] > 0 and 0 < m["lining"]["nstd"] < 10
