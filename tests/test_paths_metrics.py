"""Path families in the chart, resampling, parameters, metrics and the post-shotcrete mesh."""
import math

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from shotsim import ParamError, Simulator, Trajectory, reference, resample
from shotsim.metrics import post_shotcrete_vertices, section_metrics, thickness_profile

import tolerances as tol


@pytest.fixture(scope="module")
def circle_sim():
    """Relief-free default profile: a circle R 4.35 m about (0, 2.55) above a floor at z = 0."""
    from planner.scene_build import build_scene
    from planner.tunnel import make_tunnel
    return Simulator(build_scene(make_tunnel(length=2.0, face_area_cm2=40.0, relief_on=False),
                                 axis_xz=(0.0, 2.55)))


def _arc_between(z_start, R=4.35, zc=2.55):
    a = math.asin((z_start - zc) / R)           # below the centre: negative
    return R * (math.pi - 2 * a)


def test_straight_path_is_the_cross_section(circle_sim):
    tr = Trajectory(path="straight", speed=0.5, z_start=0.5)
    pv = circle_sim.path(tr)
    n = int(pv.n_valid)
    p = np.asarray(pv.points)[:n]
    r = np.hypot(p[:, 0], p[:, 2] - 2.55)
    assert np.abs(r - 4.35).max() < 2e-3
    assert np.abs(p[:, 1]).max() < 1e-6
    assert p[0, 0] > 0 and p[-1, 0] < 0
    assert p[0, 2] == pytest.approx(0.5, abs=2e-3) and p[-1, 2] == pytest.approx(0.5, abs=2e-3)
    assert float(pv.length) == pytest.approx(_arc_between(0.5), rel=2e-3)
    # attack axes point into the wall (radially outward here)
    radial = np.stack([p[:, 0], np.zeros(n), p[:, 2] - 2.55], 1) / r[:, None]
    assert np.min(np.sum(np.asarray(pv.axes)[:n] * radial, 1)) > 0.999


def test_zigzag_extent_and_runs(circle_sim):
    H, V = 0.3, 0.2
    tr = Trajectory(path="zigzag", speed=0.3, h_dist=H, v_dist=V)
    pv = circle_sim.path(tr)
    U = _arc_between(0.5)
    assert float(pv.extent) == pytest.approx(math.ceil(U / V) * H + U, rel=2e-3)
    p = np.asarray(pv.points)[: int(pv.n_valid)]
    assert p[:, 1].min() == pytest.approx(-H / 2, abs=1e-4) and p[:, 1].max() == pytest.approx(H / 2, abs=1e-4)


def test_circles_follow_the_report(circle_sim):
    r, lam, N = 0.2, 4.0, 16
    tr = Trajectory(path="straight-circles", speed=0.5, radius=r, frequency=lam, points_per_circle=N)
    pv = circle_sim.path(tr)
    U = _arc_between(0.5)
    assert int(pv.n_valid) == math.floor(float(pv.extent) * lam * N) + 1
    assert float(pv.extent) == pytest.approx(U, rel=2e-3)
    p = np.asarray(pv.points)[: int(pv.n_valid)]
    # the first point is offset r along the tunnel (x axis carried from +y), then the circle turns
    assert p[0, 1] == pytest.approx(r, abs=3e-3)
    # every point is on the wall and within r of the underlying cross-section line (y = 0)
    assert np.abs(np.hypot(p[:, 0], p[:, 2] - 2.55) - 4.35).max() < 2e-3
    assert np.abs(p[:, 1]).max() <= r + 1e-3
    # N points per circle: the y offset repeats with period N
    np.testing.assert_allclose(p[N:5 * N, 1], p[:4 * N, 1], atol=2e-3)


def test_resampling_spacing_is_ds():
    pts = jnp.asarray([[0, 0, 0], [1, 0, 0], [1, 2, 0], [1, 2, 0], [1, 2, 0]], jnp.float32)  # padded end
    axes = jnp.asarray([[0, 0, 1]] * 5, jnp.float32)
    st = resample(pts, axes, 0.25, 20)
    n = int(np.sum(st.valid))
    assert n == 12                                   # floor(3 / 0.25)
    tcp = np.asarray(st.tcp)[:n]
    np.testing.assert_allclose(tcp[3], [1.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(tcp[7], [1.0, 1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(tcp[-1], [1.0, 2.0, 0.0], atol=1e-6)


def test_paths_lie_on_the_default_mesh(default_scene, default_sim):
    import trimesh
    mesh = trimesh.Trimesh(default_scene.vertices, default_scene.faces, process=False)
    for tr in (Trajectory(path="zigzag-circles", speed=0.4, radius=0.2, frequency=2, h_dist=0.1, v_dist=0.1),
               Trajectory(path="straight-circles", speed=0.5, radius=0.35, frequency=5, y0=-1.0)):
        pv = default_sim.path(tr)
        p = np.asarray(pv.points)[: int(pv.n_valid)][::7]
        _, dist, _ = trimesh.proximity.closest_point(mesh, p)
        assert dist.max() < 3e-3, dist.max()


@pytest.mark.parametrize("kw, words", [
    (dict(speed=-0.1), "speed must be > 0"),
    (dict(radius=0.0), "radius must be > 0"),
    (dict(points_per_circle=2), "points_per_circle"),
    (dict(duty=1.5), "duty"),
    (dict(path="spiral"), "path must be one of"),
])
def test_bad_parameters(kw, words):
    with pytest.raises(ParamError, match=words):
        Trajectory(**{**dict(path="straight-circles"), **kw}).validate()


def test_path_leaving_the_wall(default_sim):
    with pytest.raises(ParamError, match="leaves the wall"):
        default_sim.shapes(Trajectory(path="straight-circles", y0=3.8, radius=0.4))
    with pytest.raises(ParamError, match="leaves the wall"):
        default_sim.shapes(Trajectory(path="zigzag", h_dist=9.0, v_dist=0.5))


def test_from_dict_names_the_bad_value():
    assert Trajectory.from_dict({"speed": 0.3, "points_per_circle": 12.0}).points_per_circle == 12
    with pytest.raises(ParamError, match="points_per_circle must be an integer"):
        Trajectory.from_dict({"points_per_circle": 16.5})
    with pytest.raises(ParamError, match="speed must be a number"):
        Trajectory.from_dict({"speed": "fast"})
    with pytest.raises(ParamError, match="unknown trajectory parameter"):
        Trajectory.from_dict({"sped": 0.3})
    t = Trajectory(path="zigzag", h_dist=0.2, v_dist=0.3)
    assert Trajectory.from_dict(t.to_dict()) == t


def _random_layer(n=5000, seed=1):
    """Face centroid y, z (m) and a layer h (m) on |y| < 0.8 m (10 % of its faces empty), all float32 values."""
    rng = np.random.default_rng(seed)
    y = rng.uniform(-2, 2, n).astype(np.float32)
    z = rng.uniform(-0.5, 5, n).astype(np.float32)
    h = (np.where(np.abs(y) < 0.8, rng.gamma(2.0, 0.02, n), 0.0) * (rng.uniform(size=n) > 0.1)).astype(np.float32)
    return y, z, h


def _section_metrics32(h, y, z):
    m = section_metrics(jnp.asarray(h, jnp.float32), jnp.asarray(y, jnp.float32), jnp.asarray(z, jnp.float32), 0.0)
    return {k: float(v) for k, v in m.items()}


def test_section_metrics_match_float64():
    """The float32 metrics against shotsim.reference.section_metrics (float64, written from the definitions) on
    the same float32 values: within the float32 bounds of sums over the n faces with concrete
    (tests/tolerances.py); the bounds are the extreme faces' y (every face with concrete has >= 0.1 mm)."""
    y, z, h = _random_layer()
    m = _section_metrics32(h, y, z)
    ref = reference.section_metrics(h, y, z, 0.0)
    n = int(np.count_nonzero(h))
    for suffix in ("_1_3", "_2_3", ""):
        for k, rtol in (("mean_cm", tol.weighted_mean_same_values(n)), ("coverage", tol.weighted_mean_same_values(n)),
                        ("std_cm", tol.weighted_nstd_same_values(n)), ("nstd", tol.weighted_nstd_same_values(n)),
                        ("max_cm", tol.chain_rtol(2))):
            assert m[k + suffix] == pytest.approx(ref[k + suffix], rel=rtol), k + suffix
    got = h > 0
    assert (m["section_y_lo_m"], m["section_y_hi_m"]) == (y[got].min(), y[got].max())
    assert ref["section_width_m"] == y[got].max() - y[got].min()


def test_section_metrics_are_continuous_in_the_layer():
    """A face below the 0.1 mm floor counts in proportion: one more face far out with 1e-12 m (the cone's
    edge grazing it, or not, by a float32 rounding) moves no metric beyond float32 rounding, where the
    definition from h > 0 moved the bound to that face (width +25 %) and every part with it; a face of half
    the floor pulls the bound halfway out from the layer's centroid; a rounding-size change of every face
    (1e-6 relative) moves the metrics by about as much. Against the float64 reference and the layer's own
    metrics (the rounding of sums over its n faces: tests/tolerances.py)."""
    y, z, h = _random_layer()
    base = _section_metrics32(h, y, z)
    rtol = tol.weighted_nstd_same_values(int(np.count_nonzero(h)))
    far = int(np.argmax(np.where((np.abs(y) > 1.2) & (z > 0.5), y, -np.inf)))     # a face ~1.2..2 m out, above ground
    for h_far in (1e-12, 0.5e-4):
        h2 = h.copy()
        h2[far] = h_far
        m, ref = _section_metrics32(h2, y, z), reference.section_metrics(h2, y, z, 0.0)
        assert m["section_y_hi_m"] == pytest.approx(ref["section_y_hi_m"], abs=1e-6)
        y_c = float(np.sum(h2.astype(np.float64) * y) / np.sum(h2.astype(np.float64)))
        assert ref["section_y_hi_m"] == pytest.approx(max(y[h > 0].max(), y_c + h_far / 1e-4 * (y[far] - y_c)))
        if h_far == 1e-12:
            assert y[far] - y[h > 0].min() > 1.25 * base["section_width_m"]      # the h > 0 bound would be there
            for k, v in base.items():
                assert m[k] == pytest.approx(v, rel=rtol, abs=1e-9), k
    rng = np.random.default_rng(2)
    h3 = (h * (1 + 1e-6 * rng.uniform(-1, 1, h.size))).astype(np.float32)
    m3 = _section_metrics32(h3, y, z)
    for k, v in base.items():
        assert m3[k] == pytest.approx(v, rel=2e-6 + rtol, abs=1e-9), k


def test_profile_and_post_shotcrete_mesh(coarse_scene):
    sc = coarse_scene
    c = sc.face_centroids
    h = np.where(np.abs(c[:, 1]) < 0.5, 0.05, 0.0) * (c[:, 2] > 0.01)
    arc, t = thickness_profile(sc, h, 0.0)
    assert arc.size > 50 and np.allclose(t[(t > 0)], 0.05)
    v2, vt = post_shotcrete_vertices(sc.vertices, sc.faces, sc.vertex_normals_in, h)
    assert v2.shape == sc.vertices.shape
    moved = np.linalg.norm(v2 - sc.vertices, axis=1)
    np.testing.assert_allclose(moved, vt, atol=1e-12)
    inner = np.abs(sc.vertices[:, 1]) < 0.4
    inner &= sc.vertices[:, 2] > 0.2
    assert np.allclose(vt[inner], 0.05)
    # the layer grows into the tunnel: towards the axis
    d0 = np.hypot(sc.vertices[inner, 0] - sc.axis_xz[0], sc.vertices[inner, 2] - sc.axis_xz[1])
    d1 = np.hypot(v2[inner, 0] - sc.axis_xz[0], v2[inner, 2] - sc.axis_xz[1])
    assert np.all(d1 < d0)


def test_gradients_are_finite(coarse_scene):
    """Reverse mode through simulate_one (the exact kernel and metrics) gives finite gradients, and a faster
    pass a thinner layer. The 2 m coarse tunnel: the tunnel's size is not the point (the differentiable
    objective's gradients are checked against float64 finite differences in tests/test_objective.py)."""
    from shotsim import Simulator
    from shotsim.simulate import simulate_one
    sim = Simulator(coarse_scene)
    tr = Trajectory(path="straight-circles", speed=0.5, radius=0.35, frequency=5.0)
    sh = sim.shapes(tr)

    def f(speed, radius, dev):
        a = tr.arrays()._replace(speed=speed, radius=radius)
        out = simulate_one(dev, a, sim.spec(tr, n_vertices=sh.n_vertices, n_steps=sh.n_steps))
        return out.metrics["mean_cm_2_3"]

    # one program, not op by op; the scene an argument, not a constant of the trace
    g = jax.jit(jax.grad(f, argnums=(0, 1)))(jnp.float32(0.5), jnp.float32(0.35), sim.dev)
    assert all(np.isfinite(float(x)) for x in g)
    assert float(g[0]) < 0                          # faster -> thinner


def test_atan2_sq_matches_arctan2_with_finite_gradients():
    """shotsim.geometry.atan2_sq(y2, x) = atan2(sqrt(y2), x) (the kernel's angles) within 3e-7 rad over all
    four octant cases and the axes, against numpy's float64 arctan2; its gradient is finite at y2 = 0 and x = 0
    and matches the analytic one elsewhere."""
    from shotsim.geometry import atan2_sq

    rng = np.random.default_rng(7)
    y = np.concatenate([rng.uniform(0, 3, 4000), [0.0, 0.0, 1.0, 2.0, 0.0]])
    x = np.concatenate([rng.uniform(-3, 3, 4000), [1.0, -1.0, 0.0, 2.0, 0.0]])
    got = np.asarray(atan2_sq(jnp.asarray(y * y, jnp.float32), jnp.asarray(x, jnp.float32)), np.float64)
    ref = np.arctan2(np.float32(y * y).astype(np.float64) ** 0.5, np.float32(x).astype(np.float64))
    np.testing.assert_allclose(got, ref, atol=3e-7)
    g = jax.vmap(jax.grad(atan2_sq, argnums=(0, 1)))
    f32 = lambda v: jnp.asarray(v, jnp.float32)
    gy2, gx = (np.asarray(v) for v in g(f32([0.0, 0.0, 0.25]), f32([1.0, 0.0, -0.5])))
    assert np.all(np.isfinite(gy2)) and np.all(np.isfinite(gx))
    # d/dx atan2(r, x) = -r / (r^2 + x^2); d/dy2 = x / (2 r (r^2 + x^2)) at r = 0.5, x = -0.5
    assert gx[2] == pytest.approx(-0.5 / 0.5, rel=1e-5) and gy2[2] == pytest.approx(-0.5 / (2 * 0.5 * 0.5), rel=1e-5)


def test_running_max_is_cummax_with_a_gather_gradient():
    """shotsim.paths.running_max (the sections' monotone heights): the same bits as jax.lax.cummax, ties and
    the -1e3 padding included; its gradient is each output's cotangent sent to the input it took its value
    from (the latest running maximum at or before it), which is also jax's own cummax gradient where there are
    no ties. shotsim.geometry.rows_at: a plain a[idx]."""
    from shotsim.geometry import rows_at
    from shotsim.paths import running_max

    rng = np.random.default_rng(4)
    x = rng.normal(size=64).astype(np.float32)
    x[5:9] = x[4]                                                       # a plateau: ties with the running max
    x[40:] = -1e3                                                       # the padding
    got = np.asarray(jax.jit(running_max)(jnp.asarray(x)))
    assert got.tobytes() == np.asarray(jax.lax.cummax(jnp.asarray(x))).tobytes()
    w = rng.normal(size=64)
    with jax.enable_x64(True):
        g = np.asarray(jax.grad(lambda v: jnp.sum(jnp.asarray(w) * running_max(v)))(jnp.asarray(x, jnp.float64)))
        want = np.zeros(64)
        for i in range(64):
            j = max(k for k in range(i + 1) if x[k] == x[:i + 1].max())
            want[j] += w[i]
        np.testing.assert_allclose(g, want, rtol=1e-12, atol=1e-12)
        y = rng.normal(size=64)                                        # no ties: jax's cummax gradient
        ref = jax.grad(lambda v: jnp.sum(jnp.asarray(w) * jax.lax.cummax(v)))(jnp.asarray(y))
        got = jax.grad(lambda v: jnp.sum(jnp.asarray(w) * running_max(v)))(jnp.asarray(y))
        np.testing.assert_allclose(np.asarray(got), np.asarray(ref), rtol=1e-12, atol=1e-12)
    a = rng.normal(size=(50, 3)).astype(np.float32)
    idx = rng.integers(0, 50, size=(4, 7)).astype(np.int32)
    assert np.array_equal(np.asarray(rows_at(jnp.asarray(a), jnp.asarray(idx))), a[idx])
