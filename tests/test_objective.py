"""The differentiable objective (shotsim.objective): gradients against central finite differences in
float64, no NaN on a dense grid of valid points, agreement with the exact kernel and metrics, phases."""
import dataclasses
import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from shotsim import Simulator, TrajArrays, Trajectory, stack_arrays
from shotsim.objective import (ObjectiveSpec, objective_sizes, phase_metrics, section_objective, section_window,
                               simulate_phases, soft_stats)

import tolerances as tol

SPEC = ObjectiveSpec(target_mean_m=0.03, mean_slack_m=0.002, min_coverage=0.95)


@pytest.fixture(scope="module")
def sim(coarse_scene):
    return Simulator(coarse_scene)


def _sizes(sim, trajs):
    return objective_sizes(sim.measure(trajs), sim.ladder)


def _objective(sim, path, nv, ns, spec=SPEC, n_phases=1):
    """(dev, t) -> section_objective: the scene is an argument of the programs built on it, not a constant
    captured by their trace (the suite fails on a program capturing a scene: shotsim_cli.runtime.apply_for_tests)."""
    ss = sim.spec(Trajectory(path=path), n_vertices=nv, n_steps=ns, n_phases=n_phases)
    return lambda dev, t: section_objective(dev, t, ss, spec)


def _batched_value(sim, path, nv, ns, dev=None):
    """(trajs (B,)) -> (J (B,), aux): jitted, vmapped over the sets, on dev (default sim.dev)."""
    f = jax.jit(jax.vmap(_objective(sim, path, nv, ns), in_axes=(None, 0)))
    return functools.partial(f, sim.dev if dev is None else dev)


def _batched_value_and_grad(sim, path, nv, ns, spec=SPEC, n_phases=1, dev=None):
    """(trajs (B,)) -> ((J, aux), gradient in the TrajArrays), jitted, vmapped over the sets, on dev."""
    vg = jax.value_and_grad(_objective(sim, path, nv, ns, spec, n_phases), argnums=1, has_aux=True)
    return functools.partial(jax.jit(jax.vmap(vg, in_axes=(None, 0))), sim.dev if dev is None else dev)


def _f64(tree):
    return jax.tree_util.tree_map(
        lambda x: jnp.asarray(x, jnp.float64) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x, tree)


CASES = {   # path -> (free parameters, base point, random spread)
    "straight-circles": (("speed", "radius", "frequency", "y0"),
                         dict(speed=0.45, radius=0.3, frequency=4.0, dt=0.5), dict(speed=0.1, radius=0.1, frequency=1.5, y0=0.06)),
    "zigzag-circles": (("speed", "radius", "h_dist", "v_dist"),
                       dict(speed=0.4, radius=0.1, frequency=3.0, h_dist=0.3, v_dist=0.3, dt=0.5),
                       dict(speed=0.1, radius=0.04, h_dist=0.1, v_dist=0.1)),
}


N_POINTS = int(os.environ.get("SHOTSIM_FD_POINTS", "2"))     # random points per path type (more: SHOTSIM_FD_POINTS)


def _f64_arrays(trajs):
    return TrajArrays(*(jnp.asarray(np.array([getattr(t, n) for t in trajs], np.float64)) for n in TrajArrays._fields))


@pytest.mark.parametrize("path", sorted(CASES))
def test_gradient_matches_central_differences_float64(sim, path):
    """Central differences with steps h and 2h (relative 1e-8: the polygon path has a kink wherever a
    step passes a vertex, so larger steps average over kinks). shotsim.paths samples the cross-section
    with float32 arrays (jnp.full_like(theta, y0)), so y0 and its offsets are kept on a 2^-27 lattice
    (exact in float32 for |y0| < 1/16) and y0 steps are powers of two."""
    names, base, spread = CASES[path]
    rng = np.random.default_rng(7)
    lattice = 2.0 ** -27
    points = []
    for _ in range(N_POINTS):
        d = {**base, **{k: base.get(k, 0.0) + spread[k] * rng.uniform(-1, 1) for k in spread}}
        if "y0" in d:
            d["y0"] = round(d["y0"] / (2 * lattice)) * 2 * lattice
        points.append(Trajectory(path=path, **d))
    with jax.enable_x64(True):
        batch, where = [], []
        for p in points:
            batch.append(p)
            for k in names:
                step = lattice if k == "y0" else 1e-8 * abs(getattr(p, k))
                for m in (1, -1, 2, -2):
                    batch.append(dataclasses.replace(p, **{k: getattr(p, k) + m * step}))
                where.append((p, k, step))
        nv, ns = _sizes(sim, batch)
        # the differences need only values: the reverse pass runs at the points alone (its run time is ~10x
        # the value's per row), the values of the whole batch come from the value-only program
        f64_dev = _f64(sim.dev)
        J, aux = _batched_value(sim, path, nv, ns, dev=f64_dev)(_f64_arrays(batch))
        J = np.asarray(J)
        assert J.dtype == np.float64 and np.isfinite(J).all()
        stride = 1 + 4 * len(names)
        (Jg, _), g = _batched_value_and_grad(sim, path, nv, ns, dev=f64_dev)(_f64_arrays(batch[::stride]))
        assert np.asarray(Jg) == pytest.approx(J[::stride], rel=1e-12)     # the same objective, with its gradient
        checked, rows = 0, []
        for n, (p, k, step) in enumerate(where):
            i0 = (n // len(names)) * stride
            j = i0 + 1 + 4 * (n % len(names))
            fd1 = (J[j] - J[j + 1]) / (2 * step)
            fd2 = (J[j + 2] - J[j + 3]) / (4 * step)
            ad = float(np.asarray(getattr(g, k))[i0 // stride])
            well = abs(fd1 - fd2) <= 1e-4 * abs(fd1) and abs(fd1) > 1e-6
            rows.append((k, ad, fd1, fd2, well))
            if well:
                checked += 1
                assert abs(ad - fd1) <= 1e-3 * abs(fd1), (path, k, ad, fd1, fd2)
        # the test must not pass vacuously: most differences are well conditioned
        assert checked >= 0.75 * len(where), rows


@pytest.mark.slow          # ~1 min: two more compiles; the default run checks finiteness at the FD points
def test_no_nan_on_dense_grid(sim):
    grid = [(v, r, lam) for v in (0.2, 0.5) for r in (0.05, 0.3, 0.5) for lam in (1.0, 4.5, 10.0)]
    trajs = [Trajectory(path="straight-circles", speed=v, radius=r, frequency=lam, dt=1.5,
                        **(dict(y0=0.3, phase=1.7) if i % 2 else {})) for i, (v, r, lam) in enumerate(grid)]
    nv, ns = _sizes(sim, trajs)
    (J, aux), g = _batched_value_and_grad(sim, "straight-circles", nv, ns, n_phases=2)(stack_arrays(trajs))
    assert np.isfinite(np.asarray(J)).all()
    for name, v in g._asdict().items():
        assert np.isfinite(np.asarray(v)).all(), name
    assert np.abs(np.asarray(g.speed)).min() > 0         # every point gets a real gradient
    zz = [Trajectory(path=p, speed=v, radius=0.1, frequency=3.0, h_dist=hd, v_dist=vd, dt=1.0)
          for p in ("zigzag-circles",) for v in (0.2, 0.5) for hd in (0.1, 0.4) for vd in (0.1, 0.4)]
    for path in ("zigzag-circles",):       # (plain zigzag shares the underlying path; one compile less)
        sets = [t for t in zz if t.path == path]
        nv, ns = _sizes(sim, sets)
        (J, _), g = _batched_value_and_grad(sim, path, nv, ns)(stack_arrays(sets))
        assert np.isfinite(np.asarray(J)).all()
        assert all(np.isfinite(np.asarray(v)).all() for v in g)
        assert np.abs(np.asarray(g.h_dist)).max() > 0


@pytest.mark.slow          # ~45 s; phase 0 = the single-phase metrics is also asserted by test_offset's CLI test
def test_heightmap_equals_kernel_and_phase0_equals_metrics(sim):
    tr = Trajectory(path="straight-circles", speed=0.5, radius=0.3, frequency=4.0, dt=0.5, phase=0.4)
    sh = sim.shapes(tr)
    out = sim.run(tr, sh)
    ss = sim.spec(tr, n_vertices=sh.n_vertices, n_steps=sh.n_steps, n_phases=3)
    h, n_real, length, _ = simulate_phases(sim.dev, tr.arrays(), ss)
    h = np.asarray(h)
    ref = np.asarray(out.heightmap)
    # float32 rounding: increments are formed at V_R and scaled by V_i / V_R (one pass serves K phases)
    steps = int(out.n_steps)
    assert np.abs(h[0] - ref).max() <= tol.heightmap(steps) * ref.max()
    assert np.abs(h[0] - ref).sum() <= tol.layer_sum(steps) * ref.sum()
    assert int(n_real) == steps
    # another phase moves the layer (the pump is off at other places) but keeps the sprayed volume share
    assert np.abs(h[1] - h[0]).max() > 0.05 * ref.max()
    pm = phase_metrics(sim.dev, stack_arrays([tr]), ss)
    assert np.asarray(pm["nstd"]).shape == (1, 3)
    bounds = tol.section_tolerances(out.metrics, ref, steps, sim.dev.face_y, sim.dev.face_z, sim.scene.ground_z)
    for k in ("nstd", "mean_cm"):
        rtol, atol = bounds[k]
        np.testing.assert_allclose(float(pm[k][0, 0]), float(out.metrics[k]), rtol=rtol, atol=atol)
    # worst case over phases >= the single-phase value
    assert float(np.max(pm["nstd"][0])) >= float(out.metrics["nstd"]) - 1e-7


def test_soft_stats_against_hand_computed(sim):
    """Weighted statistics equal the plain ones on faces well inside the window, and the window is soft."""
    rng = np.random.default_rng(0)
    nf = sim.layout.n_faces
    h = jnp.asarray(rng.uniform(0.0, 0.08, nf).astype(np.float32))
    fy, fz = np.asarray(sim.dev.face_y), np.asarray(sim.dev.face_z)
    spec = ObjectiveSpec(window_eps_m=1e-4, coverage_eps_m=1e-6)
    st = jax.jit(soft_stats, static_argnums=6)(h, sim.dev.face_y, sim.dev.face_z, sim.scene.ground_z, -0.3, 0.3,
                                               spec)                  # one program, not op by op
    sel = (np.abs(fy) <= 0.3) & (fz > sim.scene.ground_z + 0.01)
    hh = np.asarray(h)[sel].astype(np.float64)
    # the window's ends are sigmoids of width 1e-4 m (faces within ~1 mm of +-0.3 m count in part: 1e-4),
    # and the float32 sums of the weights and the weighted values over the faces
    np.testing.assert_allclose(float(st["mean_m"]), hh.mean(), rtol=1e-4 + tol.weighted_mean_same_values(nf))
    np.testing.assert_allclose(float(st["nstd"]), hh.std() / hh.mean(), rtol=1e-3)
    np.testing.assert_allclose(float(st["coverage"]), 1.0, atol=1e-3)
    tr = Trajectory(path="zigzag-circles", radius=0.1, h_dist=0.4, v_dist=0.2, y0=0.2)
    lo, hi = jax.jit(section_window, static_argnames="path")(tr.arrays(), path=tr.path)
    np.testing.assert_allclose([float(lo), float(hi)], [0.2 - 0.534, 0.2 + 0.534], atol=1e-6)
