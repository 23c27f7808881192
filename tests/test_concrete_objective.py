"""The least-concrete objective (shotsim.objective with minimise "concrete"): concrete per metre plus a smooth
penalty per rule of the goal (shotsim.goal.concrete_terms). Its smooth statistics against numpy on known
values (the smooth minimum tends to the minimum, the share below a percentile's bound), its concrete per
metre against the steps' volume over the increment, and its gradient in the trajectory and the increment
against float64 central differences (the pattern of tests/test_lining_objective.py)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from shotsim import Goal, Trajectory, reference
from shotsim.goal import CONCRETE, GoalError, concrete_terms
from shotsim.objective import ObjectiveSpec, concrete_value, lining_objective, objective_sizes, rule_stats
from test_lining_objective import _arrays, _f64, _value_and_grad, fd_batch, plan, sim  # noqa: F401 (the coarse scene's fixtures, shared)

BANE_NOR = Goal.parse("mean>=60mm,min>=40mm", minimise=CONCRETE)
NAMES = ("speed", "radius", "frequency", "z_start")


def test_goal_terms_and_refusals():
    spec = ObjectiveSpec.of(BANE_NOR)
    assert spec.minimise == "concrete" and spec.rules == (("mean_cm", ">=", 0.06, 0.0), ("min_cm", ">=", 0.04, 0.0))
    g = Goal.parse("p5>=4cm,coverage>=0.95,max<=15cm", minimise=CONCRETE)
    assert concrete_terms(g)["rules"] == (("p5_cm", ">=", 0.04, 0.0), ("coverage", ">=", 0.95, 0.0),
                                          ("max_cm", "<=", 0.15, 0.0))
    with pytest.raises(GoalError, match="no smooth form"):
        ObjectiveSpec.of(Goal.parse("nstd<=0.2", minimise=CONCRETE))
    assert ObjectiveSpec.of(Goal()).minimise == "nstd"             # the report's goal: today's objective


def test_rule_stats_against_numpy():
    """On known values: the mean exact; the smooth minimum and maximum between the extreme and the mean, within
    tau ln(1 / share at the extreme) of it, and -> the extreme as tau -> 0; the share below a bound -> the
    weighted share of faces below it; weights 0 leave a face out."""
    rng = np.random.default_rng(3)
    H = rng.uniform(0.03, 0.09, 400)
    w = rng.uniform(0.2, 1.0, 400)
    w[:20] = 0.0
    H[:20] = 0.001                                                   # out of the window: never the minimum
    live = w > 0
    goal = Goal.parse("mean>=6cm,min>=4cm,max<=12cm,p10>=5cm", minimise=CONCRETE)
    for tau, tol in ((2e-3, None), (1e-5, 1e-4)):
        spec = ObjectiveSpec.of(goal, softmin_m=tau)
        mean, smin, smax, share = (float(v) for v in rule_stats(jnp.asarray(H), jnp.asarray(w), spec))
        assert mean == pytest.approx(np.sum(w * H) / np.sum(w), rel=1e-6)
        lo, hi = H[live].min(), H[live].max()
        assert lo <= smin + 1e-7 and smin < mean and mean < smax <= hi + 1e-7
        if tol is not None:
            assert smin == pytest.approx(lo, abs=tol) and smax == pytest.approx(hi, abs=tol)
            want = np.sum(w[live] * (H[live] < 0.05)) / np.sum(w)
            assert share == pytest.approx(want, abs=3e-3)
    # the penalty: 0 where every rule holds, positive and growing with the miss
    spec = ObjectiveSpec.of(BANE_NOR)
    ok = float(concrete_value(2.0, [jnp.float32(0.07), jnp.float32(0.05)], spec))
    short = [float(concrete_value(2.0, [jnp.float32(0.07), jnp.float32(m)], spec)) for m in (0.039, 0.035)]
    assert ok == pytest.approx(2.0) and 2.0 < short[0] < short[1]
    assert short[1] == pytest.approx(2.0 + 1000.0 * (0.005 / 0.04) ** 2, rel=1e-5)


def test_concrete_per_metre_and_gradient_float64(sim, plan):
    """At two random points: the objective's concrete per metre is the float64 flow integral of the steps over
    the increment; central differences with steps h and 2h (relative 1e-7) of J in speed, radius, frequency,
    z_start and the increment agree with the gradient within 1e-3 where well conditioned (most must be), in
    float64; the rules are active (penalty > 0) at one point (the pump's gaps on) so their gradients are checked
    too; the other meets them (the pump never stops: the concrete alone moves with every parameter)."""
    rng = np.random.default_rng(5)
    base = dict(speed=0.45, radius=0.3, frequency=4.0, z_start=0.5, dt=0.5, points_per_circle=8)
    points = []
    for k in range(2):
        d = dict(base, speed=(0.3 if k == 0 else 0.6) + 0.05 * rng.uniform(-1, 1),
                 radius=0.3 + 0.05 * rng.uniform(-1, 1), frequency=4.0 + rng.uniform(-1, 1))
        if k == 0:          # the thick point meets the rules: J is the concrete alone, which a path ending in a
            d["duty"] = 1.0  # pump gap does not change; a pump that never stops makes it move with every parameter
        points.append((Trajectory(path="straight-circles", **d), float(rng.uniform(0.35, 0.6))))
    spec_goal = ObjectiveSpec.of(BANE_NOR)
    with jax.enable_x64(True):
        batch, incs, where = fd_batch(points, NAMES, 1e-7)
        nv, ns = objective_sizes(sim.measure(batch), sim.ladder)
        ss = sim.spec(batch[0], n_vertices=nv, n_steps=ns)
        dev, pl = _f64(sim.dev), _f64(plan)
        value, value_and_grad = _value_and_grad(sim, pl, nv, ns, dev, batch[0], spec=spec_goal)
        J, aux = value(_arrays(batch, jnp.float64), jnp.asarray(incs, jnp.float64))
        J = np.asarray(J)
        assert J.dtype == np.float64 and np.isfinite(J).all()
        n_per = 1 + 4 * (len(NAMES) + 1)
        rows_g = [0, n_per]
        (Jg, aux_g), (gt, gd) = value_and_grad(_arrays([batch[i] for i in rows_g], jnp.float64),
                                               jnp.asarray([incs[i] for i in rows_g], jnp.float64))
        assert np.asarray(Jg) == pytest.approx(J[rows_g], rel=1e-12)
        conc = np.asarray(aux_g["concrete_m3_per_m"])
        assert (np.asarray(Jg) > conc + 1e-6).any()                 # a rule is missed at one point: a penalty
        from shotsim.objective import phases_and_volume
        for g, i in enumerate(rows_g):                               # concrete per metre = sum of the step volumes / d
            t, d = batch[i], incs[i]
            _, _, length, _, pumped = phases_and_volume(dev, _f64(t.arrays()), ss, smooth_end=True)
            assert conc[g] == pytest.approx(float(pumped[0]) / d, rel=1e-6)
            # and the float64 flow integral over the spray time L / v (the last step's fraction aside)
            T = float(length) / t.speed
            want = reference.flow_integral(T, t.period, t.duty, t.flow_high, t.phase)
            assert conc[g] == pytest.approx(float(want) / d, rel=2e-2)
        checked, rows = 0, []
        for n, (k, step) in enumerate(where):
            i0 = (n // (len(NAMES) + 1)) * n_per
            j = i0 + 1 + 4 * (n % (len(NAMES) + 1))
            fd1 = (J[j] - J[j + 1]) / (2 * step)
            fd2 = (J[j + 2] - J[j + 3]) / (4 * step)
            g0 = i0 // n_per
            ad = float(np.asarray(gd)[g0]) if k == "increment" else float(np.asarray(getattr(gt, k))[g0])
            well = abs(fd1 - fd2) <= 1e-4 * abs(fd1) and abs(fd1) > 1e-6
            rows.append((k, ad, fd1, fd2, well))
            if well:
                checked += 1
                assert abs(ad - fd1) <= 1e-3 * abs(fd1), (k, ad, fd1, fd2)
        assert checked >= 0.7 * len(where), rows
        assert {"increment", "speed"} <= {r[0] for r in rows if r[4]}, rows
