"""The spray model split into a static SprayModel and traced SprayParams (shotsim.model): the defaults are today's
model (its record, the candidate window, the heightmaps: tests/test_schedule.py's recorded run holds bit for
bit); a new SprayParams value compiles nothing new and moves the heightmap as the float64 reference says; the
gradient in every field matches float64 central differences of the reference; the rebound on concrete follows
the layer already there; a model or scene that would clip the footprint is refused."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from shotsim import reference
from shotsim.device import device_params, prepare, to_mesh_order
from shotsim.kernel import deposit
from shotsim.model import (DEFAULT_MODEL, DEFAULT_PARAMS, GROUND_TOL_M, PARAM_DEFAULTS, ModelError, SprayModel,
                           SprayParams)
from shotsim.scene import SceneError

OTHER = SprayParams.of(thickness_coeffs=(-0.06, 0.25, -0.30, 17.0), efficiency=0.8, spread=0.95, rebound_base=0.12,
                       rebound_zone=0.2, rebound_beta=0.3, rebound_concrete=0.1)


class Compilations:
    """Counts XLA compilations (jax.monitoring's backend-compile events) while it is active."""

    def __enter__(self):
        self.n = 0
        self._on = True

        def listen(name, secs, **kw):
            if self._on and name == "/jax/core/compile/backend_compile_duration":
                self.n += 1
        jax.monitoring.register_event_duration_secs_listener(listen)
        return self

    def __exit__(self, *exc):
        self._on = False


def _steps(n: int = 9):
    """Steps on the flat wall x = 1.5 (its chart axis through (0, 2)): TCP along y at z 2.0, the attack axis
    tilted a little in z (incidence beta > 0), volumes of a 4 L/s pump over 0.2 s."""
    y = np.linspace(-0.4, 0.4, n)
    tcp = np.stack([np.full(n, 1.5), y, np.full(n, 2.0)], axis=1)
    axis = np.tile([np.cos(0.2), 0.0, np.sin(0.2)], (n, 1))
    return tcp.astype(np.float32), axis.astype(np.float32), np.full(n, 0.8e-3, np.float32)


@pytest.fixture(scope="module")
def flat(flat_scene):
    dev, lay = prepare(flat_scene)
    return flat_scene, dev, lay


def test_the_defaults_are_todays_model(flat_scene):
    """The default record is the model's JSON of the datasets written before the split (their run_ids hold); the
    candidate window derived from the nozzle distance and the cone is the 0.29 m it was, so the layout is the
    same; a longer nozzle distance widens it."""
    assert DEFAULT_MODEL.record(DEFAULT_PARAMS) == {
        "nozzle_distance": 1.5, "thickness_coeffs": [-0.05186, 0.264, -0.3262, 18.4], "reference_volume_m3": 0.02118,
        "rebound_beta": 0.25, "rebound_base": 0.1, "rebound_zone": 0.15, "cone_half_angle_deg": 9.45}
    assert OTHER.record()["efficiency"] == 0.8 and DEFAULT_MODEL.record(OTHER)["spread"] == 0.95
    assert DEFAULT_MODEL.candidate_radius_m == pytest.approx(0.29, abs=1e-12)
    assert prepare(flat_scene)[1] == prepare(flat_scene, candidate_radius=0.29)[1]
    far = SprayModel(nozzle_distance=2.0)
    assert far.candidate_radius_m == pytest.approx(0.29 * 2.0 / 1.5) and far.max_relief_m == pytest.approx(
        DEFAULT_MODEL.max_relief_m * 2.0 / 1.5)
    assert prepare(flat_scene, far)[1].row_reach > prepare(flat_scene)[1].row_reach
    assert {f.name for f in dataclasses.fields(SprayParams)} == set(PARAM_DEFAULTS)


def test_a_new_value_compiles_nothing_and_follows_the_reference(flat, coarse_scene):
    """The kernel with OTHER: no new compilation (the parameters are traced leaves of the scene; device float32
    or host float64 leaves alike), a heightmap that differs from the default one by tens of percent and equals
    the float64 reference with OTHER within the kernel's float32 tolerance (tests/test_kernel.py: 1e-4 of the
    maximum); a Simulator's run with other parameters (Simulator.with_params) compiles nothing either."""
    scene, dev, lay = flat
    tcp, axis, vol = _steps()
    run = jax.jit(lambda d: deposit(d, lay, tcp, axis, vol))
    h0 = np.asarray(to_mesh_order(dev, run(dev)))
    with Compilations() as c:
        h1 = np.asarray(to_mesh_order(dev, run(dev.with_params(device_params(OTHER)))))
        h1b = np.asarray(to_mesh_order(dev, run(dev.with_params(OTHER))))       # float64 host leaves too
    assert c.n == 0 and np.array_equal(h1, h1b)
    ref0 = reference.deposit(scene.vertices, scene.faces, tcp, axis, vol)
    ref1 = reference.deposit(scene.vertices, scene.faces, tcp, axis, vol, params=OTHER)
    assert np.abs(h0 - ref0).max() <= 1e-4 * ref0.max()
    assert np.abs(h1 - ref1).max() <= 1e-4 * ref1.max()
    assert np.abs(h1 - h0).max() > 0.1 * h0.max()
    from shotsim import Simulator, Trajectory
    sim = Simulator(coarse_scene)
    t = Trajectory(path="straight", speed=0.5)
    shapes = sim.shapes(t)
    a = np.asarray(sim.run(t, shapes).heightmap)
    with Compilations() as c:
        b = np.asarray(sim.with_params(OTHER).run(t, shapes).heightmap)
    assert c.n == 0 and not np.allclose(a, b)


FIELDS = [(k, i) for k in PARAM_DEFAULTS for i in range(4 if k == "thickness_coeffs" else 1)]


def test_gradients_in_every_field_match_float64_differences(flat):
    """d/dp of sum_f w_f h_f (fixed random weights) through the float32 kernel, in every SprayParams field
    (each thickness coefficient) at OTHER, on a wall half covered by a layer (the rebound on concrete), against
    float64 central differences of shotsim.reference with the same parameters and layer."""
    scene, dev, lay = flat
    tcp, axis, vol = _steps()
    w = np.random.default_rng(0).uniform(0.5, 1.5, scene.n_faces)
    layer = np.where(scene.face_centroids[:, 1] > 0.0, 0.004, 0.0)              # mesh order, m
    from shotsim.device import to_sorted_order
    layer_sorted = jnp.asarray(to_sorted_order(dev, layer), jnp.float32)

    def F(p):
        h = to_mesh_order(dev, deposit(dev.with_params(p), lay, tcp, axis, vol, layer0=layer_sorted))
        return jnp.sum(jnp.asarray(w, jnp.float32) * h)

    g = jax.grad(F)(jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), OTHER))

    def ref(p):
        return float(np.sum(w * reference.deposit(scene.vertices, scene.faces, tcp, axis, vol, params=p, layer=layer)))

    for name, i in FIELDS:
        x = np.array(getattr(OTHER, name), np.float64)
        step = 1e-6 * max(abs(float(x.flat[i])), 1e-2)        # the deposit edge makes F kinked at ~1e-3
        plus, minus = x.copy(), x.copy()
        plus.flat[i] += step
        minus.flat[i] -= step
        fd = (ref(dataclasses.replace(OTHER, **{name: plus})) - ref(dataclasses.replace(OTHER, **{name: minus})))
        fd /= 2 * step
        got = float(np.asarray(getattr(g, name)).flat[i])
        assert fd != 0.0, name
        assert got == pytest.approx(fd, rel=3e-3), (name, i, got, fd)


def test_rebound_on_concrete_follows_the_layer(flat):
    """With no layer, or a layer of 0 m, the heightmap is the bare wall's bit for bit (the default coefficient is
    0, and the term is 0 without a layer); with rebound_concrete 0.2 a layer of 2 cm takes 0.2 (1 - e^-10) more
    rebound on the faces it covers, as the reference says."""
    scene, dev, lay = flat
    tcp, axis, vol = _steps()
    bare = np.asarray(deposit(dev, lay, tcp, axis, vol))
    zero = np.asarray(deposit(dev, lay, tcp, axis, vol, layer0=jnp.zeros(lay.n_faces)))
    assert np.array_equal(bare, zero)
    p = SprayParams.of(rebound_concrete=0.2)
    from shotsim.device import to_sorted_order
    layer = np.where(scene.face_centroids[:, 1] > 0.0, 0.02, 0.0)
    h = np.asarray(to_mesh_order(dev, deposit(dev.with_params(p), lay, tcp, axis, vol,
                                             layer0=jnp.asarray(to_sorted_order(dev, layer), jnp.float32))))
    ref = reference.deposit(scene.vertices, scene.faces, tcp, axis, vol, params=p, layer=layer)
    assert np.abs(h - ref).max() <= 1e-4 * ref.max()
    h_bare = np.asarray(to_mesh_order(dev, bare))
    covered = (layer > 0) & (h_bare > 0.1 * h_bare.max())
    assert np.all(h[covered] < h_bare[covered]) and np.array_equal(h[layer == 0], h_bare[layer == 0])


def test_models_and_scenes_that_would_clip_the_footprint_are_refused(flat_scene):
    """A spread wider than the model's max_spread, a bad value, and a wall whose relief the window would clip
    are refused with one line; a model sized for the wider spread takes it."""
    from shotsim import Simulator

    sim = Simulator(flat_scene)
    with pytest.raises(ModelError, match="wider than the model's max_spread 1"):
        sim.with_params(SprayParams.of(spread=1.1))
    wide = Simulator(flat_scene, SprayModel(max_spread=1.2))
    assert wide.layout.row_reach > sim.layout.row_reach and wide.with_params(SprayParams.of(spread=1.1)).params.spread == 1.1
    for bad, needle in ((dict(efficiency=0.0), "efficiency must be > 0"), (dict(rebound_base=np.nan), "must be finite")):
        with pytest.raises(ModelError, match=needle):
            sim.with_params(SprayParams.of(**bad))
    with pytest.raises(ModelError, match="unknown spray parameter"):
        SprayParams.of(thickness=1.0)
    with pytest.raises(ModelError, match="nozzle_distance must be a finite number > 0"):
        Simulator(flat_scene, SprayModel(nozzle_distance=0.0))
    import trimesh

    from planner.scene_build import build_scene, flat_wall
    mesh = flat_wall(width=3.0, height=3.0, x=1.5, face_area_cm2=9.0, z0=0.5)
    v = np.array(mesh.vertices)
    pit = (np.abs(v[:, 1]) < 0.25) & (np.abs(v[:, 2] - 2.0) < 0.25)
    v[pit, 0] += 0.4                                                        # a 40 cm deep recess
    pitted = build_scene(trimesh.Trimesh(v, mesh.faces, process=False), axis_xz=(0.0, 2.0), ground_z=0.0, name="pit")
    with pytest.raises(SceneError, match="pit: the wall lies up to 0.4.. m deeper than an aim point"):
        Simulator(pitted)


def _relief_over_the_whole_chart(scene, radius: float, stride_m: float) -> float:
    """shotsim.device's relief with every chart point built first and the samples taken from them (the plain
    reading of its docstring), for the check that sampling the chart first changes no bit."""
    from shotsim.device import deepest_within

    r = scene.chart_r.astype(np.float64)
    theta = scene.chart_theta0 + scene.chart_dtheta * np.arange(r.shape[0])
    y = scene.chart_y0 + scene.chart_dy * np.arange(r.shape[1])
    P = scene.chart_point(theta[:, None], y[None, :], r)
    ok = np.isfinite(r) & (np.nan_to_num(P[..., 2], nan=-np.inf) > scene.ground_z + GROUND_TOL_M)
    r_mean = float(np.median(r[ok]))
    st, sy = max(int(round(stride_m / (r_mean * scene.chart_dtheta))), 1), max(int(round(stride_m / scene.chart_dy)), 1)
    return deepest_within(P[::st, ::sy], scene.chart_normal_in[::st, ::sy], ok[::st, ::sy],
                          st * r_mean * scene.chart_dtheta, sy * scene.chart_dy, radius)


def test_relief_samples_the_chart_first_with_the_same_bits(coarse_scene):
    """The footprint check's relief (shotsim.device._relief) builds only the sampled chart points: the same
    float64 value, bit for bit, as building every point first, on the relief-seeded tunnel at three radii."""
    from shotsim.device import _relief

    for radius in (0.1, 0.25, 0.4):
        got, want = _relief(coarse_scene, radius, 0.05), _relief_over_the_whole_chart(coarse_scene, radius, 0.05)
        assert got == want and got > 0, (radius, got, want)
