"""The lining objective (shotsim.objective.lining_objective, issue 12): gradients in the trajectory, its speed
schedule (issue 16) AND the increment against float64 central differences (as tests/test_objective.py), and
agreement of its lining statistics with shotsim.lining's exact metrics on the exact kernel's layer."""
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from shotsim import Simulator, TrajArrays, Trajectory
from shotsim.objective import ObjectiveSpec, lining_objective, objective_sizes

import tolerances as tol

SPEC = ObjectiveSpec(target_mean_m=0.05, mean_slack_m=0.002, min_coverage=0.95)
NAMES = ("speed", "radius", "frequency", "z_start", "knot0", "knot1", "off_speed_factor")
BOX = (0.25, 0.75)                                   # the increment's box (m)


@pytest.fixture(scope="module")
def sim(coarse_scene):
    return Simulator(coarse_scene)


@pytest.fixture(scope="module")
def plan(sim):
    from shotsim.lining import lining_plan
    return lining_plan(sim, box=BOX, centre_m=0.0, reach_m=0.7)


def _f64(tree):
    return jax.tree_util.tree_map(
        lambda x: jnp.asarray(x, jnp.float64) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x, tree)


def _arrays(trajs, dtype):
    return TrajArrays(*(jnp.asarray(np.array([getattr(t, n) for t in trajs]), dtype) for n in TrajArrays._fields))


def _value_and_grad(sim, plan, nv, ns, dev, traj, spec=SPEC):
    """The vmapped objective's (value, aux) and its (value, aux), gradient, jitted: the finite differences need
    only values, so only the points whose gradient is checked pay for the reverse pass. The scene and the plan
    are arguments of both programs, not constants captured by their traces (the suite fails on a program
    capturing a scene: shotsim_cli.runtime.apply_for_tests); the returned functions take (trajs, increments)."""
    ss = sim.spec(traj, n_vertices=nv, n_steps=ns)
    f = lambda dv, pl, t, d: lining_objective(dv, t, d, ss, spec, pl)
    vg = jax.value_and_grad(f, argnums=(2, 3), has_aux=True)
    batched = lambda g: functools.partial(jax.jit(jax.vmap(g, in_axes=(None, None, 0, 0))), dev, plan)
    return batched(f), batched(vg)


def _with(t: Trajectory, name: str, delta: float) -> Trajectory:
    if name.startswith("knot"):
        k = list(t.speed_knots)
        k[int(name[4:])] += delta
        return dataclasses.replace(t, speed_knots=tuple(k))
    return dataclasses.replace(t, **{name: getattr(t, name) + delta})


def _get(t: Trajectory, name: str) -> float:
    return t.speed_knots[int(name[4:])] if name.startswith("knot") else getattr(t, name)


def fd_batch(points, names, rel: float):
    """The batch of central differences at points [(Trajectory, increment m)]: each point, then for every name
    (trajectory fields, knotN, or "increment") the point moved by +-h and +-2h, h = rel x the value. Returns
    (trajectories, increments, [(name, h)] per point and name in that order)."""
    batch, incs, where = [], [], []
    for t, d in points:
        batch.append(t)
        incs.append(d)
        for k in tuple(names) + ("increment",):
            step = rel * (d if k == "increment" else abs(_get(t, k)))
            for m in (1, -1, 2, -2):
                batch.append(t if k == "increment" else _with(t, k, m * step))
                incs.append(d + m * step if k == "increment" else d)
            where.append((k, step))
    return batch, incs, where


def test_gradient_in_trajectory_and_increment_float64(sim, plan):
    """Central differences with steps h and 2h, relative 1e-8 (the polygon path and the raster's bilinear
    reads have kinks; the increment's is piecewise linear), at two random points of a SCHEDULED set (speed
    knots and off_speed_factor, shotsim.schedule: one float64 compilation checks the trajectory, the schedule
    and the increment; the unscheduled code's gradients are tests/test_objective.py's); most differences must
    be well conditioned and those agree with the gradient within 1e-3. In the same batch, a grid of
    (knot, f) including f = 0, f = 1 and equal knots: no NaN in its values, nor in the gradients at its edge
    cases (f = 0, f = 1, equal knots; the reverse pass runs only there)."""
    rng = np.random.default_rng(11)
    base = dict(speed=0.45, radius=0.3, frequency=4.0, z_start=0.5, dt=0.5, points_per_circle=8)
    points = []
    for _ in range(2):
        d = dict(base, speed=0.45 + 0.08 * rng.uniform(-1, 1), radius=0.3 + 0.08 * rng.uniform(-1, 1),
                 frequency=4.0 + rng.uniform(-1, 1), z_start=0.5 + 0.2 * rng.uniform(-1, 1))
        d.update(speed_knots=tuple(1.0 + 0.3 * rng.uniform(-1, 1, 3)), off_speed_factor=float(rng.uniform(0.2, 1.4)))
        points.append((Trajectory(path="straight-circles", **d), float(rng.uniform(0.35, 0.65))))
    with jax.enable_x64(True):
        batch, incs, where = fd_batch(points, NAMES, 1e-8)
        # and a grid of (knot, f) with f = 0, f = 1 and equal knots, at the end of the same batch
        n_fd, (t0, d0) = len(batch), points[0]
        batch += [dataclasses.replace(t0, speed_knots=(k0, 1.0, 1.0), off_speed_factor=f)
                  for k0 in (0.5, 1.0, 2.0) for f in (0.0, 0.5, 1.0, 1.5)]
        batch.append(dataclasses.replace(t0, speed_knots=(1.0,) * 3))
        incs += [d0] * (len(batch) - n_fd)
        nv, ns = objective_sizes(sim.measure(batch), sim.ladder)
        value, value_and_grad = _value_and_grad(sim, _f64(plan), nv, ns, _f64(sim.dev), batch[0])
        J, aux = value(_arrays(batch, jnp.float64), jnp.asarray(incs, jnp.float64))
        J = np.asarray(J)
        assert J.dtype == np.float64 and np.isfinite(J).all() and int(np.max(aux["steps"])) < ns
        # gradients at the random points (rows 0 and n_per) and at the grid's edge cases (the reverse pass costs
        # ~10 value rows each): f = 0 below and f = 1 above the set's knots, and equal knots with f = 0 and
        # f = 1.5 (the grid's rows n_fd + 4 i + j: k0 = (0.5, 1.0, 2.0)[i], f = (0.0, 0.5, 1.0, 1.5)[j])
        n_per = 1 + 4 * (len(NAMES) + 1)
        edges = [n_fd + 4 * 0 + 0, n_fd + 4 * 2 + 2, n_fd + 4 * 1 + 0, n_fd + 4 * 1 + 3]
        assert [batch[i].off_speed_factor for i in edges] == [0.0, 1.0, 0.0, 1.5]
        assert [batch[i].speed_knots[0] for i in edges] == [0.5, 2.0, 1.0, 1.0]
        rows_g = [0, n_per] + edges
        (Jg, _), (gt, gd) = value_and_grad(_arrays([batch[i] for i in rows_g], jnp.float64),
                                           jnp.asarray([incs[i] for i in rows_g], jnp.float64))
        assert np.asarray(Jg) == pytest.approx(J[rows_g], rel=1e-12)    # the same objective, with its gradient
        for leaf in jax.tree_util.tree_leaves((gt, gd)):                 # the grid too: no NaN
            assert np.isfinite(np.asarray(leaf)).all()
        gk, gf = np.asarray(gt.speed_knots)[2:], np.asarray(gt.off_speed_factor)[2:]
        assert np.abs(gk).max() > 0 and np.abs(gf).max() > 0
        checked, rows = 0, []
        for n, (k, step) in enumerate(where):
            i0 = (n // (len(NAMES) + 1)) * n_per
            j = i0 + 1 + 4 * (n % (len(NAMES) + 1))
            fd1 = (J[j] - J[j + 1]) / (2 * step)
            fd2 = (J[j + 2] - J[j + 3]) / (4 * step)
            g0 = i0 // n_per                                        # its point's row in the gradient batch
            if k == "increment":
                ad = float(np.asarray(gd)[g0])
            elif k.startswith("knot"):
                ad = float(np.asarray(gt.speed_knots)[g0, int(k[4:])])
            else:
                ad = float(np.asarray(getattr(gt, k))[g0])
            well = abs(fd1 - fd2) <= 1e-4 * abs(fd1) and abs(fd1) > 1e-6
            rows.append((k, ad, fd1, fd2, well))
            if well:
                checked += 1
                assert abs(ad - fd1) <= 1e-3 * abs(fd1), (k, ad, fd1, fd2)
        assert checked >= 0.75 * len(where), rows
        # every kind is checked, not skipped: the increment, the knots, the off-speed factor
        assert {"increment", "knot0", "knot1", "off_speed_factor"} <= {r[0] for r in rows if r[4]}, rows


def test_lining_stats_match_the_exact_lining(sim, plan):
    """With the exact kernel (no smoothing) the objective's lining mean and nstd are shotsim.lining's
    metrics of the same layer (the coverage is the smooth indicator: close to, not equal to, the share)."""
    from shotsim.lining import lining_metrics

    t = Trajectory(path="straight-circles", speed=0.45, radius=0.3, frequency=4.0, dt=0.5, points_per_circle=8)
    sh = sim.shapes(t)
    ss = sim.spec(t, n_vertices=sh.n_vertices + 1, n_steps=sh.n_steps + 32)
    exact = dataclasses.replace(SPEC, thickness_smooth_cm=0.0)
    from shotsim.objective import simulate_phases

    f = functools.partial(jax.jit(lambda dv, pl, a, d: (lining_objective(dv, a, d, ss, exact, pl),
                                                        simulate_phases(dv, a, ss, smooth_end=True)[0][0])),
                          sim.dev, plan)                                  # + the objective's layer
    (J, aux), h_end = f(t.arrays(), jnp.float32(0.5))
    m = lining_metrics(plan, h_end, jnp.array([0.5]))
    n = int(np.max(plan.slot_nf))           # the same layer's window sums, in another program
    assert float(aux["mean_m"]) * 100 == pytest.approx(float(m["mean_cm"][0]), rel=tol.weighted_mean_same_values(n))
    assert float(aux["nstd"]) == pytest.approx(float(m["nstd"][0]), rel=tol.weighted_nstd_same_values(n))
    assert float(aux["std_m"]) * 100 == pytest.approx(float(m["std_cm"][0]), rel=tol.weighted_nstd_same_values(n))
    assert abs(float(aux["coverage"]) - float(m["coverage"][0])) < 0.02
    # against the exact kernel's layer: the smooth end adds the fractional last step and circle point
    e = lining_metrics(plan, sim.run(t, sh).heightmap, jnp.array([0.5]))
    assert float(aux["mean_m"]) * 100 == pytest.approx(float(e["mean_cm"][0]), rel=1e-2)
    assert float(aux["nstd"]) == pytest.approx(float(e["nstd"][0]), rel=2e-2)
    assert np.isnan(np.asarray(f(t.arrays(), jnp.float32(0.8))[0][0]))           # outside the box (same compilation)
