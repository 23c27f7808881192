"""Per-section schedules against the design line: the target-relative objective (shotsim.section_objective)
against a float64 NumPy twin and central finite differences in float64 (in the layer, and through a run of
sections in the knots, the off-speed factors and the increments), the exact metrics on an analytic layer, and
the study (sweeps.section_schedule) end to end on a small tunnel: the schedule never ends with a larger share
below target than the best uniform plan, its knots 1 reproduce the uniform run exactly, and the CLI's bad input."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cli_util import assert_one_error_line, call
from shotsim import Simulator, Trajectory
from shotsim.objective import objective_sizes
from shotsim.section_objective import (TargetSpec, exact_target_metrics, run_objective, soft_plus, target_terms)

TS = TargetSpec(eps_cm=0.5, w_deficit=6.0, w_below=1.0, share_eps_cm=0.3, w_share=50.0, share_tol=0.01)
TS_JUDGED = TargetSpec(eps_cm=0.5, w_deficit=0.0, share_eps_cm=0.3, w_share=50.0, share_tol=0.01)  # sweep's form


def _twin(h, t, a, s: TargetSpec, cap: float = 1.0):
    """target_terms in float64 NumPy (softplus = logaddexp(0, x)), share cap `cap`."""
    eps, es = s.eps_cm / 100, s.share_eps_cm / 100
    sp = lambda x, e: e * np.logaddexp(0.0, x / e)
    d = h - t
    ex, de = (a * sp(d, eps)).sum(), (a * sp(-d, eps)).sum()
    below = (a / (1 + np.exp(d / es))).sum() / a.sum()
    J = (ex + s.w_deficit * de) / a.sum() / (s.scale_cm / 100) + s.w_below * below + s.w_share * sp(below - cap, s.share_tol)
    return J, ex, de, below


def test_target_terms_match_float64_twin_and_finite_differences():
    rng = np.random.default_rng(3)
    n = 400
    t = rng.uniform(0.05, 0.15, n)
    h = t + rng.normal(0, 0.02, n)
    a = rng.uniform(0.0, 1e-3, n) * (rng.uniform(size=n) > 0.1)
    below0 = _twin(h, t, a, TS)[3]
    # the volume form (cap 1: no share penalty) and the judged form (w_deficit 0, the share's hinge active)
    for spec, cap in ((TS, 1.0), (TS_JUDGED, below0 - 0.02), (TS_JUDGED, below0 + 0.005)):
        J, ex, de, below = _twin(h, t, a, spec, cap)
        with jax.enable_x64(True):
            aux = target_terms(jnp.asarray(h), jnp.asarray(t), jnp.asarray(a), spec, jnp.float64(cap))
            for k, v in (("objective", J), ("excess_m3", ex), ("deficit_m3", de), ("below", below)):
                assert float(aux[k]) == pytest.approx(v, rel=1e-12), k
            g = np.asarray(jax.grad(lambda x: target_terms(x, jnp.asarray(t), jnp.asarray(a), spec,
                                                           jnp.float64(cap))["objective"])(jnp.asarray(h)))
        step = 1e-5        # 0.01 mm: truncation (step / 3 mm)^2 and rounding (J / step) both about 1e-5 relative
        for i in rng.choice(n, 12, replace=False):
            e = np.zeros(n)
            e[i] = step
            fd = (_twin(h + e, t, a, spec, cap)[0] - _twin(h - e, t, a, spec, cap)[0]) / (2 * step)
            assert g[i] == pytest.approx(fd, rel=1e-4, abs=1e-9)
        if spec is TS_JUDGED and cap < below0:          # the hinge is what moves J: the share's penalty is on
            assert float(aux["share_penalty"]) > 0.5 * spec.w_share * 0.02
    J = _twin(h, t, a, TS)[0]
    # the float32 objective agrees with the twin, and its gradient is finite far from the target
    aux32 = target_terms(jnp.asarray(h, jnp.float32), jnp.asarray(t, jnp.float32), jnp.asarray(a, jnp.float32), TS)
    assert float(aux32["objective"]) == pytest.approx(J, rel=1e-4)
    far = jnp.asarray([-5.0, -1e-3, 0.0, 1e-3, 5.0], jnp.float32)
    gs = jax.grad(lambda x: jnp.sum(soft_plus(x, 0.005)))(far)
    assert np.isfinite(np.asarray(gs)).all() and float(gs[0]) == 0.0 and float(gs[-1]) == pytest.approx(1.0)


def test_exact_metrics_of_an_analytic_layer():
    """Half the area 1 cm over a 6 cm target, half 2 cm under it: excess A/2 1 cm, deficit A/2 2 cm, share 1/2."""
    t = np.full(4, 0.06)
    h = np.array([0.07, 0.07, 0.04, 0.04])
    a = np.array([1.0, 1.0, 1.0, 1.0])
    m = exact_target_metrics(h, t, a)
    assert m["excess_m3"] == pytest.approx(0.02) and m["deficit_m3"] == pytest.approx(0.04)
    assert m["below_share"] == 0.5 and m["area_m2"] == 4.0
    assert m["mean_cm"] == pytest.approx(5.5) and m["mean_target_cm"] == pytest.approx(6.0)
    assert exact_target_metrics(h, t, np.array([1.0, 0.0, 0.0, 0.0]))["below_share"] == 0.0   # weights judge


@pytest.fixture(scope="module")
def small_sim():
    """A 3 m tunnel of 80 cm^2 faces (the default profile, seeded relief): room for a run of 5 sections."""
    from planner.scene_build import build_scene
    from planner.tunnel import make_tunnel
    return Simulator(build_scene(make_tunnel(length=3.0, face_area_cm2=80.0, seed=2), name="sections3"))


BASE = Trajectory(radius=0.15, frequency=4.0, points_per_circle=8, dt=0.5, speed=0.4, duty=0.75, period=2.0)


def _f64(tree):
    return jax.tree_util.tree_map(
        lambda x: jnp.asarray(x, jnp.float64) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x, tree)


def test_run_objective_gradient_matches_central_differences_float64(small_sim):
    """d J / d (knots, off factors, increments) of a run of 3 straight sections against float64 central differences
    (steps h and 2h, relative 1e-7: kinks where a step passes a polygon vertex); most are well conditioned. J is
    the sweep's form: the excess volume plus the hinge on the smooth share below target (active here)."""
    from sweeps.section_schedule import SectionsOptions, run_targets, section_trajectories

    sim = small_sim
    o = SectionsOptions(sections=3, increment=0.25, knots=3)
    straight = dataclasses.replace(BASE, path="straight", speed=0.25, dt=0.25)
    tg = run_targets(sim, straight, dataclasses.replace(o, sections=5))
    y0s = np.array([0.25, 0.0, -0.25])
    kb = dataclasses.replace(straight, speed_knots=(1.0,) * 3)
    nv, ns = objective_sizes(sim.measure(section_trajectories(kb, y0s, np.full((3, 3), 0.7))), sim.ladder)
    spec = sim.spec(kb, n_vertices=nv, n_steps=ns, n_phases=1)
    rng = np.random.default_rng(5)
    knots = rng.uniform(0.8, 1.2, (3, 3))
    f = np.array([0.3, 0.5, 0.8])
    inc = np.array([0.25, 0.26])
    with jax.enable_x64(True):
        dev, arr = _f64(sim.dev), _f64(kb.arrays())
        tgt, w = jnp.asarray(tg["target_m"]), jnp.asarray(tg["weight_m2"])

        def J(x, dv, a, tg_m, w_m2):
            k, ff, ii = x[:9].reshape(3, 3), x[9:12], x[12:]
            # the sweep's judged form: excess + the share's hinge, active (cap 0: every smooth share is above it)
            return run_objective(dv, a, jnp.float64(0.25), k, ff, ii, tg_m, w_m2, spec, TS_JUDGED,
                                 share_max=jnp.float64(0.0))[0]

        data = (dev, arr, tgt, w)       # arguments of both programs, not constants captured by their traces
        x0 = np.concatenate([knots.ravel(), f, inc])
        g = np.asarray(jax.jit(jax.grad(J))(jnp.asarray(x0), *data))
        idx = [0, 4, 8, 9, 10, 12, 13]
        steps = [1e-7 * max(abs(x0[i]), 0.1) for i in idx]
        pts = []
        for i, s in zip(idx, steps):
            for m in (1, -1, 2, -2):
                e = np.zeros_like(x0)
                e[i] = m * s
                pts.append(x0 + e)
        vals = np.asarray(jax.jit(jax.vmap(J, in_axes=(0, None, None, None, None)))(jnp.asarray(np.array(pts)), *data))
    checked, rows = 0, []
    for n, (i, s) in enumerate(zip(idx, steps)):
        v = vals[4 * n: 4 * n + 4]
        fd1, fd2 = (v[0] - v[1]) / (2 * s), (v[2] - v[3]) / (4 * s)
        well = abs(fd1 - fd2) <= 1e-3 * abs(fd1) and abs(fd1) > 1e-6
        rows.append((i, g[i], fd1, fd2, well))
        if well:
            checked += 1
            assert g[i] == pytest.approx(fd1, rel=1e-2), rows
    assert checked >= 0.7 * len(idx), rows


def test_study_end_to_end_on_a_small_tunnel(small_sim):
    """Uniform scan, adam on the per-section knots (box limits), exact evaluation: the schedule's share below
    target is at most the best uniform plan's, the reported numbers are those of its layer, and knots 1
    reproduce the uniform run (scheduled and unscheduled code paths agree)."""
    from sweeps.section_schedule import (SectionsOptions, exact_run, run_section_schedule, run_targets,
                                         section_trajectories)

    sim = small_sim
    o = SectionsOptions(sections=5, increment=0.3, knots=4, limits="box", steps=1, uniform_speeds="0.3,0.45",
                        learning_rate=0.05)
    r = run_section_schedule(sim, BASE, o)
    u, s = r["best_uniform"], r["schedule"]
    assert u["speed_mps"] in (0.3, 0.45) and len(r["uniform"]) == 2
    assert s["below_share"] <= u["below_share"] + 1e-12
    assert np.array(s["knots"]).shape == (5, 4) and len(s["y0_m"]) == 5
    assert 0.0 < s["adam"]["share_cap"] < 1.0          # the start's smooth share below target caps the objective's
    lo, hi = np.array(s["knot_box"]["lo"]), np.array(s["knot_box"]["hi"])
    assert np.all(np.array(s["knots"]) <= hi * (1 + 1e-9))
    tg = r["_targets"]
    m = exact_target_metrics(r["_h"]["schedule"], tg["target_m"], tg["weight_m2"])
    assert m["excess_m3"] == pytest.approx(s["excess_m3"], rel=1e-9)
    assert r["excess_reduction"] == pytest.approx(1 - s["excess_m3"] / u["excess_m3"], rel=1e-9)
    base = dataclasses.replace(BASE, speed=u["speed_mps"])
    ones = exact_run(sim, section_trajectories(base, tg["y0s"], np.ones((5, 4))), run_targets(sim, base, o))
    assert ones["excess_m3"] == pytest.approx(u["excess_m3"], rel=1e-4)
    assert ones["below_share"] == pytest.approx(u["below_share"], abs=2e-3)


@pytest.mark.parametrize("argv, needle", [
    (["--sections", "2"], "--sections must be >= 3"),
    (["--limits", "box", "--uniform-speeds", "0.3,x"], "--uniform-speeds"),
    (["--increment-slack-m", "0.7"], "--increment-slack-m"),
])
def test_cli_bad_input_is_one_line(tmp_path, argv, needle):
    rc, _, err = call(["sweep", "sections", "--out", tmp_path / "o", *argv])
    assert_one_error_line(rc, err, needle)


def test_per_section_knots_flow_into_the_plan_rapid_and_the_link(coarse_scene):
    """A plan of two sections with their own knots: each section's linear moves run at speed k_s(sigma) of its
    own knots (plan.json speed_mps, speed_schedule.section_knots); the RAPID module, replayed as the controller
    reads it, and the link's plan reader (robot_link.joint_plan) give the same speeds."""
    from planner.export import plan_dict
    from planner.rapid import rapid_modules
    from rapid_check import compare, problems, replay
    from results.executable import plan_set_sections
    from robot_link.joint_plan import plan_from_dict
    from shotsim.schedule import knot_factor

    traj = Trajectory(path="straight", speed=0.3, y0=0.25)
    rob, cell, secs = plan_set_sections(coarse_scene, traj, sections=2, increment=0.5, collisions=False)
    knots = [(1.0, 1.3, 0.8), (0.7, 1.0, 1.25)]
    plan = plan_dict(rob, cell, secs, traj, section_knots=knots)
    assert plan["speed_schedule"]["section_knots"] == [list(k) for k in knots]
    for i, sp in enumerate(secs):
        lin = [t for t in plan["targets"] if t["section"] == sp.index and t["motion"] == "linear" and not t["via"]]
        want = 0.3 * knot_factor(np.array(knots[i]), np.asarray(sp.sigma))[1:][: len(lin)]
        got = np.array([t["speed_mps"] for t in lin])
        np.testing.assert_allclose(got[: len(want)], want[: len(got)], rtol=1e-9)
    s0 = [t["speed_mps"] for t in plan["targets"] if t["section"] == secs[0].index and t["motion"] == "linear"]
    s1 = [t["speed_mps"] for t in plan["targets"] if t["section"] == secs[1].index and t["motion"] == "linear"]
    assert max(s0) == pytest.approx(0.39, rel=0.02) and max(s1) == pytest.approx(0.375, rel=0.02)
    r = compare(replay(rapid_modules(plan, rob)), plan)
    assert problems(r) == [], problems(r)
    link = plan_from_dict(plan)
    np.testing.assert_allclose(link.speed, [t["speed_mps"] for t in plan["targets"]], rtol=1e-12)
    with pytest.raises(Exception, match="per-section knots for 1 sections"):
        plan_dict(rob, cell, secs, traj, section_knots=knots[:1])
