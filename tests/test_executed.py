"""shotsim.executed: executed log -> deposition steps with exact pump volumes -> heightmap and metrics; a
constant-speed log reproduces the planned simulation, a slowed one thickens where the TCP dwells."""
import math

import numpy as np
import pytest

from shotsim import Simulator, Trajectory
from shotsim.executed import deposit_steps, dwell_explanation, executed_steps, planned_log
from shotsim.flow import LITRE, host_interval_volume, interval_volume

TRAJ = Trajectory(path="straight", speed=0.5, y0=0.0, dt=0.2)
FLOW = dict(dt=TRAJ.dt, period=TRAJ.period, duty=TRAJ.duty, flow_high=TRAJ.flow_high, phase=TRAJ.phase)


@pytest.fixture(scope="module")
def sim(coarse_scene):
    return Simulator(coarse_scene)


@pytest.fixture(scope="module")
def path(sim):
    pv = sim.path(TRAJ)
    K = int(np.sum(np.any(np.diff(np.asarray(pv.points), axis=0) != 0, axis=1))) + 1
    return np.asarray(pv.points, np.float64)[:K], np.asarray(pv.axes, np.float64)[:K]


def test_step_volumes_are_exact_with_spray_gaps():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.001, 0.03, 400))
    spray = np.ones(400, bool)
    spray[:20] = False
    spray[150:190] = False                                   # a gap: the pump is off, its clock runs on
    tcp = np.stack([np.ones(400), t * 0.1, np.full(400, 2.0)], axis=1)
    axis = np.tile([1.0, 0, 0], (400, 1))
    st = executed_steps(t, tcp, axis, spray, **FLOW)
    t_on = t[20]
    assert st.t_on == t_on
    on = spray[:-1]
    want = sum(float(interval_volume(a - t_on, b - t_on, period=3.0, duty=2 / 3, flow_high=4.0))
               for a, b in zip(t[:-1][on & (t[:-1] >= t_on)], t[1:][on & (t[:-1] >= t_on)]))
    assert st.volume.sum() == pytest.approx(want, rel=1e-5)
    # constant flow: volume = flow x sprayed time, step by step
    st1 = executed_steps(t, tcp, axis, spray, dt=0.2, period=3.0, duty=1.0, flow_high=4.0)
    sprayed = np.sum(np.diff(t)[on & (t[:-1] >= t_on)])
    assert st1.volume.sum() == pytest.approx(4.0 * LITRE * sprayed, rel=1e-5)
    assert st1.volume.max() <= 4.0 * LITRE * 0.2 * (1 + 1e-5)
    np.testing.assert_allclose(np.diff(st1.t_s), 0.2, atol=1e-9)
    with pytest.raises(ValueError, match="never on"):
        executed_steps(t, tcp, axis, np.zeros(400, bool), **FLOW)


def test_host_volumes_are_the_eager_jax_bits():
    """shotsim.flow.host_interval_volume (numpy, what executed_steps uses: no program compiled per log length)
    equals eager jax's interval_volume bit for bit in float32: piece ends up to 10^4 s (whole periods between
    them), spray gaps' zero-length pieces, the settings as Python floats and as numpy float64 scalars (a
    Trajectory's fields read from Parquet), a phase and duty 1."""
    import jax.numpy as jnp

    rng = np.random.default_rng(4)
    a = np.concatenate([np.sort(rng.uniform(0.0, 1e4, 3000)), np.sort(rng.uniform(0.0, 9.0, 1000))])
    b = a + np.concatenate([rng.uniform(0.0, 40.0, 3000), rng.uniform(0.0, 0.3, 999), [0.0]])
    for period, duty, flow, phase in ((3.0, 2 / 3, 4.0, 0.0), (np.float64(2.7), np.float64(0.55), np.float64(3.3),
                                                                np.float64(0.4)), (1.0, 1.0, 5.0, 0.25)):
        want = np.asarray(interval_volume(jnp.asarray(a), jnp.asarray(b), period=period, duty=duty, flow_high=flow,
                                          phase=phase))
        got = host_interval_volume(a, b, period=period, duty=duty, flow_high=flow, phase=phase)
        assert got.dtype == want.dtype == np.float32 and got.shape == want.shape
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), (period, np.flatnonzero(got != want)[:5])


def test_constant_speed_log_reproduces_the_planned_simulation(sim, path):
    out = sim.run(TRAJ)
    n = int(out.n_steps)
    h_plan = np.asarray(sim.to_mesh_order(out.heightmap), np.float64)
    t, tcp, axis, spray = planned_log(*path, speed=TRAJ.speed)
    st = executed_steps(t, tcp, axis, spray, **FLOW)
    assert abs(st.tcp.shape[0] - n) <= 1
    np.testing.assert_allclose(st.tcp[:n], np.asarray(out.tcp)[:n], atol=2e-4)
    np.testing.assert_allclose(st.volume[:n], np.asarray(out.volume)[:n], rtol=1e-4, atol=1e-9)
    h, m = deposit_steps(sim, st)
    extra = st.volume[n:].sum() / st.volume.sum()            # a last partial step the planned run drops
    assert np.abs(h - h_plan).sum() / h_plan.sum() < 2e-3 + 2 * extra
    assert m["nstd"] == pytest.approx(float(out.metrics["nstd"]), rel=5e-3)
    assert m["speed_mean_mps"] == pytest.approx(TRAJ.speed, rel=1e-2)          # chords cut the vertices


def test_slowed_tcp_thickens_where_it_dwells(sim, path):
    t, tcp, axis, spray = planned_log(*path, speed=TRAJ.speed)
    T = t[-1]
    # the middle third of the path at half speed: time runs twice as long there
    warp = np.where((t > T / 3) & (t < 2 * T / 3), 2.0, 1.0)
    t_slow = np.r_[0.0, np.cumsum(np.diff(t) * warp[1:])]
    st_a = executed_steps(t_slow, tcp, axis, spray, **FLOW)
    st_b = executed_steps(t, tcp, axis, spray, **FLOW)
    h_a, m_a = deposit_steps(sim, st_a)
    h_b, m_b = deposit_steps(sim, st_b)
    assert m_a["projection_time_s"] == pytest.approx(4 / 3 * m_b["projection_time_s"], abs=2 * TRAJ.dt)
    assert m_a["volume_m3"] == pytest.approx(4 / 3 * m_b["volume_m3"], rel=0.02)
    assert np.percentile(st_a.speed, 25) == pytest.approx(0.25, rel=0.03)    # half the steps are the slow third
    assert np.percentile(st_a.speed, 75) == pytest.approx(0.5, rel=0.03)
    assert m_a["mean_cm"] / m_b["mean_cm"] == pytest.approx(m_a["volume_m3"] / m_b["volume_m3"], rel=0.05)
    why = dwell_explanation(sim.scene, t_slow, tcp, spray, h_a, t, tcp, spray, h_b, n_bins=9)
    ok = np.isfinite(why["dwell_ratio"])
    assert why["dwell_ratio"][ok].max() == pytest.approx(2.0, rel=0.05)
    assert why["correlation"] > 0.9 and 0.6 < why["slope"] < 1.4


def _plan_execute_simulate(tmp, params, flow_flag: str):
    """`shotsim plan` (with flow_flag), the emulator over a socket, `shotsim simulate --executed` of its log:
    (executed metrics.json, planned metrics.json)."""
    import json

    from robot_link.emulator import Emulator
    from robot_link.joint_plan import load_plan
    from robot_link.options import EmulatorOptions, SenderOptions
    from robot_link.sender import Sender
    from shotsim_cli.main import main

    assert main(["plan", "--params", str(params), "--breaks", "1.0", flow_flag, "--out", str(tmp / "plan")]) == 0
    plan = load_plan(str(tmp / "plan"))
    jump = math.radians(90)       # the planned path passes the crown with a 61.5 deg joint-1 step
    em = Emulator(EmulatorOptions(port=0, time_scale=math.inf, max_jump_rad=jump), plan=plan).start()
    s = Sender(plan, SenderOptions(role="client", port=em.port, batch=50, max_jump_rad=jump, timeout_s=300))
    s.run()
    assert em.wait(10)
    em.stop()
    assert em.ex.reached == list(range(plan.n))
    log = tmp / "executed.csv"
    em.write_log(str(log))
    out = tmp / "sim"
    assert main(["simulate", "--params", str(params), "--executed", str(log), "--out", str(out)]) == 0
    return json.load(open(out / "executed" / "metrics.json")), json.load(open(out / "metrics.json"))


@pytest.mark.slow
def test_executed_best_straight_circles_on_default_tunnel(tmp_path):
    """Must-show: plan the report's best straight-circles path (r 0.35 m, 5 /m) at 1 m/s, where the IRB 6700's
    joint limits slow it (to ~0.7 m/s on average), execute it on the emulator over a socket and `shotsim simulate
    --executed` the log. With a pump at constant flow (`--no-flow-follows-speed`) the thickness follows the
    logged dwell time and nstd moves (0.55 -> 0.72 when written); with the flow following the speed (the
    default, TriggSpeed) the same slowdown leaves no lump: the thickness does not follow the dwell and nstd
    stays the planned one (0.550 -> 0.547). At 0.5 m/s the robot keeps the planned speed (0.49 m/s on
    average: the corner paths and blends), so there is nothing to show there."""
    import json

    params = tmp_path / "sc.json"
    params.write_text(json.dumps({"path": "straight-circles", "speed": 1.0, "radius": 0.35, "frequency": 5.0}))
    runs = {}
    for flag in ("--no-flow-follows-speed", "--flow-follows-speed"):
        (tmp_path / flag).mkdir()
        runs[flag] = _plan_execute_simulate(tmp_path / flag, params, flag)
    for flag, (ex, planned) in runs.items():
        assert ex["executed"]["speed_mean_mps"] < 0.9 * 1.0, flag       # the robot is slower than planned
        d_nstd = ex["executed"]["sections"]["3/3"]["nstd"] - planned["sections"]["3/3"]["nstd"]
        if flag == "--no-flow-follows-speed":
            assert d_nstd > 0.05
            assert ex["dwell"]["correlation"] > 0.6 and 0.7 < ex["dwell"]["slope"] < 1.3, ex["dwell"]
        else:
            assert abs(d_nstd) < 0.02
            assert abs(ex["dwell"]["slope"]) < 0.2, ex["dwell"]
