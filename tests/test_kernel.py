"""The JAX deposition kernel against the NumPy float64 reference and analytic cases."""
import numpy as np
import pytest

import jax
import jax.numpy as jnp

from shotsim import Simulator, Trajectory, deposit, prepare, reference, to_mesh_order
from shotsim.model import DEFAULT_MODEL, DEFAULT_PARAMS

import tolerances as tol


def _steps(out, every=1):
    v = np.asarray(out.valid)
    return (np.asarray(out.tcp)[v][::every], np.asarray(out.axis)[v][::every],
            np.asarray(out.volume)[v][::every])


_DEPOSIT = jax.jit(deposit, static_argnums=1)       # one program per scene and step count, not op by op


def _kernel(dev, lay, tcp, axis, vol, pad_to: int = 0):
    """The culled deposit (nf,) m in mesh order; pad_to: steps padded to that count with the last step at
    volume 0 (adds exact zeros), so that runs of one scene share a compilation."""
    pad = max(pad_to - len(tcp), 0)
    tcp, axis = (np.concatenate([x, np.repeat(x[-1:], pad, 0)]) for x in (tcp, axis))
    vol = np.concatenate([vol, np.zeros(pad)])
    h = _DEPOSIT(dev, lay, jnp.asarray(tcp, jnp.float32), jnp.asarray(axis, jnp.float32),
                 jnp.asarray(vol, jnp.float32))
    return np.asarray(to_mesh_order(dev, h))


def _assert_matches_reference(scene, tcp, axis, vol, pad_to: int = 0):
    dev, lay = prepare(scene)
    h = _kernel(dev, lay, tcp, axis, vol, pad_to)
    ref = reference.deposit(scene.vertices, scene.faces, tcp, axis, vol)
    assert ref.max() > 0
    bound = tol.heightmap_vs_float64(len(tcp)) * ref.max()
    assert np.abs(h - ref).max() <= bound, (np.abs(h - ref).max(), bound, ref.max())
    return h, ref


def test_culled_equals_reference_default_tunnel_straight(default_scene, default_sim):
    out = default_sim.run(Trajectory(path="straight", speed=0.5))
    _assert_matches_reference(default_scene, *_steps(out, every=2))


@pytest.mark.slow          # ~20 s; the coarse-tunnel cases cover zigzag-circles against the reference by default
def test_culled_equals_reference_default_tunnel_zigzag_circles(default_scene, default_sim):
    out = default_sim.run(Trajectory(path="zigzag-circles", speed=0.4, radius=0.2, frequency=2.0,
                                     h_dist=0.4, v_dist=0.1))
    _assert_matches_reference(default_scene, *_steps(out, every=50))


@pytest.mark.parametrize("traj", [
    Trajectory(path="straight-circles", speed=0.5, radius=0.35, frequency=5.0),
    Trajectory(path="zigzag", speed=0.3, h_dist=0.3, v_dist=0.2, y0=0.2),
])
def test_culled_equals_reference_coarse_tunnel(coarse_scene, traj):
    out = Simulator(coarse_scene).run(traj)
    steps = _steps(out, every=3)
    assert len(steps[0]) <= 1024
    _assert_matches_reference(coarse_scene, *steps, pad_to=1024)     # both cases: one deposit compilation


def test_culled_equals_reference_flat_wall(flat_scene):
    # a circle of radius 0.4 m on the wall, the axis tilted 20 degrees off the normal for half of it
    t = np.linspace(0, 2 * np.pi, 120)
    tcp = np.stack([np.full_like(t, 1.5), 0.4 * np.cos(t), 2.0 + 0.4 * np.sin(t)], axis=1)
    tilt = np.where(t < np.pi, np.radians(20.0), 0.0)
    axis = np.stack([np.cos(tilt), np.sin(tilt), np.zeros_like(t)], axis=1)
    vol = np.full(len(t), 5e-4)
    _assert_matches_reference(flat_scene, tcp, axis, vol)


def test_static_perpendicular_spray_flat_wall(flat_scene):
    """Wall at the cone base: A_S = A_C, so each face gets thickness(alpha) K (1 - rebound)."""
    dev, lay = prepare(flat_scene)
    tcp = np.array([[1.5, 0.1, 2.1]])
    axis = np.array([[1.0, 0.0, 0.0]])
    vol = np.array([0.8e-3])
    h = _kernel(dev, lay, tcp, axis, vol, pad_to=120)        # the flat-wall case's compilation (zeros added)
    c = flat_scene.face_centroids
    nozzle = tcp[0] - 1.5 * axis[0]
    d = c - nozzle
    alpha = np.degrees(np.arccos(d[:, 0] / np.linalg.norm(d, axis=1)))
    beta = np.radians(alpha)                       # the wall normal is the axis
    thick = np.maximum(np.polyval(DEFAULT_PARAMS.thickness_coeffs, alpha), 0) * 0.01
    rebound = 0.25 * (beta / (np.pi / 2)) ** 2 + 0.1 + 0.15 * 0.5 ** 2   # horizontal normal: zone term 0.5^2
    expected = thick * (vol[0] / 0.02118) * (1 - rebound)
    assert (expected > 0).sum() > 150               # the footprint covers ~190 faces of 9 cm^2
    np.testing.assert_allclose(h, expected, rtol=0, atol=tol.heightmap_vs_float64(1) * expected.max())


def test_smooth_thickness_option_bounds_the_exact_deposit(flat_scene):
    """face_increments' one static option: the softplus of the thickness polynomial lies above the clip by
    at most w ln 2 (cm) and tends to it as w -> 0; w = 0 is the exact kernel."""
    from shotsim.kernel import face_increments, thickness_cm
    alpha = jnp.linspace(0.0, 12.0, 241)
    exact = np.asarray(thickness_cm(alpha, DEFAULT_PARAMS.thickness_coeffs))
    assert exact[0] == pytest.approx(18.40) and exact[-1] == 0.0
    for w in (0.3, 0.01):
        smooth = np.asarray(thickness_cm(alpha, DEFAULT_PARAMS.thickness_coeffs, w))
        assert np.all(smooth >= exact - 1e-5) and np.all(smooth - exact <= w * np.log(2) + 1e-5)
    dev, lay = prepare(flat_scene)
    nozzle, axis = jnp.array([0.0, 0.1, 2.1]), jnp.array([1.0, 0.0, 0.0])
    f = lambda w: np.asarray(face_increments(dev.faces, nozzle, axis, 0.8e-3, DEFAULT_MODEL, dev.params, w))
    h0, h1 = f(0.0), f(1e-4)
    assert (h0 > 0).sum() > 150 and np.abs(h1 - h0).max() <= 1e-4 * h0.max()
    assert (f(0.3) >= h0 - 1e-9).all() and (f(0.3) > 0).sum() > (h0 > 0).sum()


def test_deposited_volume_equals_sprayed_times_retained(default_scene, default_sim):
    out = default_sim.run(Trajectory(path="straight-circles", speed=0.5, radius=0.35, frequency=5.0))
    h = default_sim.to_mesh_order(out.heightmap).astype(np.float64)
    deposited = float(np.sum(h * default_scene.face_areas))
    tcp, axis, vol = _steps(out)
    # rebound at the aim point: beta ~ 0 there, zone term from the wall normal (= -axis)
    zone = 0.1 + 0.15 * (0.5 * axis[:, 2] + 0.5) ** 2
    retained = float(np.sum(vol * (1 - zone)))
    assert abs(deposited / retained - 1) < 0.01, deposited / retained


@pytest.mark.slow          # ~25 s: two more default-size scenes
def test_halving_face_area_changes_mean_by_less_than_2_percent():
    from planner.scene_build import build_scene
    from planner.tunnel import make_tunnel
    traj = Trajectory(path="straight-circles", speed=0.5, radius=0.3, frequency=3.0)
    means = []
    for area in (9.0, 4.5):
        sim = Simulator(build_scene(make_tunnel(length=2.0, face_area_cm2=area, seed=5)))
        means.append(float(sim.run(traj).metrics["mean_cm"]))
    assert abs(means[1] / means[0] - 1) < 0.02, means


def test_flow_integral_exact():
    from shotsim.flow import flow_integral, step_volumes
    for period, duty, phase, dt in [(3.0, 2 / 3, 0.0, 0.2), (2.7, 0.55, 1.1, 0.13), (3.0, 1.0, 0.0, 0.2)]:
        t_end = 50.0
        n = 2_000_000
        tt = (np.arange(n) + 0.5) * (t_end / n)
        q = np.where(np.mod(tt + phase, period) < duty * period, 4.0e-3, 0.0)
        numeric = np.cumsum(q) * (t_end / n)
        for t in (0.37, 7.0, 13.3, 49.9):
            exact = float(flow_integral(jnp.float32(t), period=period, duty=duty, flow_high=4.0, phase=phase))
            k = int(t / (t_end / n))
            assert exact == pytest.approx(numeric[k - 1] + q[k] * (t - k * t_end / n), abs=1e-7)
        v = np.asarray(step_volumes(250, dt=dt, period=period, duty=duty, flow_high=4.0, phase=phase))
        # float32 step times: a step that straddles an edge is off by at most flow_high * ulp(t)
        np.testing.assert_allclose(v, reference.step_volumes(250, dt, period, duty, 4.0, phase), atol=4e-8)
        assert v.sum() == pytest.approx(float(reference.flow_integral(250 * dt, period, duty, 4.0, phase)), rel=1e-5)
    # a long path (11,000 s): step volumes stay exact to float32 time rounding, and add up
    n = 56_000
    v = np.asarray(step_volumes(n, dt=0.2, period=3.0, duty=2 / 3, flow_high=4.0, phase=0.4))
    ref = reference.step_volumes(n, 0.2, 3.0, 2 / 3, 4.0, 0.4)
    assert np.abs(v - ref).max() <= 4.0e-3 * 2e-3        # at most 2 ms of flow on an edge step
    assert v.sum() == pytest.approx(ref.sum(), rel=1e-5)
    # constant flow: every step gets Q dt
    v = np.asarray(step_volumes(10, dt=0.2, period=3.0, duty=1.0, flow_high=4.0))
    np.testing.assert_allclose(v, 0.8e-3, rtol=1e-6)


def test_reference_volume_from_polynomial():
    assert reference.reference_volume_from_radial() == pytest.approx(0.02118, abs=5e-6)


def test_no_recompile_for_new_values(default_sim):
    from shotsim.simulate import simulate_one
    a = Trajectory(path="straight-circles", speed=0.5, radius=0.35, frequency=5.0)
    b = Trajectory(path="straight-circles", speed=0.48, radius=0.33, frequency=5.0, y0=0.1, duty=0.6, phase=0.5)
    sa, sb = default_sim.shapes(a), default_sim.shapes(b)
    assert sa.n_vertices == sb.n_vertices and sb.n_steps_real <= sa.n_steps
    default_sim.run(a, sa)
    n0 = simulate_one._cache_size()
    out = default_sim.run(b, sa)
    assert simulate_one._cache_size() == n0
    assert float(out.metrics["mean_cm"]) > 0


def test_sizing_a_few_more_sets_compiles_nothing(default_scene):
    """Simulator.measure pads its batch on the size ladder (ratio 4: 2, 3 and 4 sets are sized as 4): the
    second and third calls run the first call's two programs, and each set gets the sizes it gets alone."""
    from shotsim.simulate import Simulator, _extents, _path_summary
    sim = Simulator(default_scene, ladder=4.0)
    trajs = [Trajectory(path="straight-circles", speed=v, radius=0.3, frequency=3.0) for v in (0.5, 0.4, 0.45, 0.6)]
    first = sim.measure(trajs[:2])
    n0 = (_extents._cache_size(), _path_summary._cache_size())
    third, fourth = sim.measure(trajs[:3]), sim.measure(trajs)
    assert (_extents._cache_size(), _path_summary._cache_size()) == n0
    assert first == third[:2] and third == fourth[:3]
    assert [s.n_steps_real for s in fourth] == [sim.shapes(t).n_steps_real for t in trajs]
    assert len({s.n_steps_real for s in fourth}) == 4            # four different sets, not four copies of one


def test_batch_rows_equal_single_runs(default_sim):
    trajs = [Trajectory(path="straight-circles", speed=v, radius=r, frequency=f)
             for v, r, f in [(0.5, 0.35, 5.0), (0.3, 0.1, 2.0), (0.45, 0.5, 1.0)]]
    res = default_sim.run_many(trajs)
    assert res.heightmaps.shape == (3, default_sim.layout.n_faces) and (res.on_wall > 0.999).all()
    shapes = default_sim.common_shapes(trajs)                          # one compilation for the 3 single runs
    for k, t in enumerate(trajs):
        out = default_sim.run(t, shapes)
        steps, h = int(out.n_steps), np.asarray(out.heightmap)
        assert int(res.steps[k]) == steps
        assert tol.full_face_bounds(h, default_sim.dev.face_y)
        bounds = tol.section_tolerances(out.metrics, h, steps)
        for name in ("mean_cm", "nstd", "coverage_1_3", "max_cm_2_3", "section_y_lo_m", "section_y_hi_m"):
            rtol, atol = bounds[name]
            assert float(res.metrics[name][k]) == pytest.approx(float(out.metrics[name]), rel=rtol, abs=atol), name
        assert float(np.abs(res.heightmaps[k] - h).max()) <= tol.heightmap(steps) * h.max()


def test_column_increments_equal_row_increments_per_step(flat_scene):
    """The kernel's column form (several steps at once, one per row, faces as 16 columns) gives each step's
    face_increments on the same faces: the structure-of-arrays gather changes no value."""
    from shotsim.kernel import column_increments, face_increments
    dev, lay = prepare(flat_scene)
    rows = np.asarray(dev.faces)
    near = np.argsort(np.linalg.norm(rows[:, 9:12] - [1.5, 0.0, 2.1], axis=1))[:400]   # centroids near the aims
    faces = jnp.asarray(rows[near])
    nozzle = jnp.array([[0.0, 0.1, 2.1], [0.2, -0.3, 1.9], [0.5, 0.0, 2.4]])
    axis = jnp.array([[1.0, 0.0, 0.0], [0.94, 0.34, 0.0], [0.98, 0.0, -0.2]])
    axis = axis / jnp.linalg.norm(axis, axis=1, keepdims=True)
    cols = [jnp.broadcast_to(faces[:, i], (3, faces.shape[0])) for i in range(faces.shape[1])]
    got = np.asarray(column_increments(cols, nozzle, axis, 0.8e-3, DEFAULT_MODEL, DEFAULT_PARAMS))
    want = np.stack([np.asarray(face_increments(faces, n, a, 0.8e-3, DEFAULT_MODEL, DEFAULT_PARAMS)) for n, a in zip(nozzle, axis)])
    assert (want > 0).sum() > 300
    np.testing.assert_allclose(got, want, rtol=0, atol=tol.increment() * want.max())
