"""The lining (shotsim.lining, docs/design.md §12): the steady state predicted from one section against the middle
period of exact multi-section runs on the default tunnel, analytic and invariant cases, a float64 reference
of the periodisation, gradients in the increment and in h, the increment chooser.

The exact runs are the sum of independent sections at y0 = (K - k) Δy, k = 0..2K, on the same mesh, the
same sum as `results.runs.run_sections` without --on-post-mesh; the middle section (k = K, y0 = 0) is the
single section of the prediction and the middle of the run is y = 0, so both windows are [-Δy/2, Δy/2]. K
covers the layer: sections further away than the layer's half-width + Δy/2 add nothing to that window.
All sections of one path type share one compilation (common padded sizes)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from shotsim import reference
from shotsim.device import to_sorted_order

import tolerances as tol

# name: (trajectory overrides, increment Δy m). Δy is a good overlap for each (well inside the layer width).
SETS = {
    "straight-const": (dict(path="straight", speed=0.2, flow_high=4.0, duty=1.0), 0.30),
    "straight-pulsed": (dict(path="straight", speed=0.3), 0.35),
    "straight-circles-best": (dict(path="straight-circles", speed=0.4, radius=0.5, frequency=5.0), 0.40),
    "straight-circles": (dict(path="straight-circles", speed=0.5, radius=0.2, frequency=3.0), 0.50),
    "zigzag-circles-a": (dict(path="zigzag-circles", speed=0.3, radius=0.1, frequency=4.0, h_dist=0.3, v_dist=0.2), 0.45),
    "zigzag-circles-b": (dict(path="zigzag-circles", speed=0.4, radius=0.15, frequency=6.0, h_dist=0.4, v_dist=0.3), 0.60),
}
REACH_M = 1.2           # every layer above lies within |y| <= 0.73 m


def _half_width_bound(t) -> float:
    """A bound (m) on the layer's half-width in y: the deposit reaches < 0.29 m from the path."""
    return 0.29 + (t.radius if t.has_circles else 0.0) + (0.5 * t.h_dist if t.is_zigzag else 0.0)


@pytest.fixture(scope="module")
def runs(default_sim):
    """{name: (single (nf,) float64, exact run (nf,) float64, Δy, n_sections)}, sorted face order."""
    from shotsim import Trajectory

    sim = default_sim
    plans = {}
    for name, (kw, d) in SETS.items():
        t = Trajectory(**kw)
        K = int(math.ceil((_half_width_bound(t) + 0.5 * d) / d))
        plans[name] = (d, K, [dataclasses.replace(t, y0=(K - k) * d) for k in range(2 * K + 1)])
    out = {}
    for path in {kw["path"] for kw, _ in SETS.values()}:
        names = [n for n, (kw, _) in SETS.items() if kw["path"] == path]
        common = sim.common_shapes([t for n in names for t in plans[n][2]])
        for n in names:
            d, K, trajs = plans[n]
            hs = np.stack([np.asarray(sim.run(t, common).heightmap, np.float64) for t in trajs])
            out[n] = (hs[K], hs.sum(axis=0), d, 2 * K + 1)
    return out


def test_prediction_matches_exact_runs(default_sim, runs):
    """Must show (issue 12): the steady state from one section equals the middle period of the exact run
    within 0.03 nstd and 3 % mean, for straight, straight-circles and zigzag-circles sets."""
    from shotsim.lining import METRIC_NAMES, lining_metrics, lining_plan, run_lining_metrics

    dev = default_sim.dev
    names = list(runs)
    incs = np.array([runs[n][2] for n in names])
    plan = lining_plan(default_sim, incs, centre_m=0.0, reach_m=REACH_M)
    pred = lining_metrics(plan, np.stack([runs[n][0] for n in names]))
    exact = run_lining_metrics(np.stack([runs[n][1] for n in names]), dev.face_y, dev.face_z, default_sim.scene.ground_z, incs)
    rows = []
    for i, n in enumerate(names):
        p = {k: float(pred[k][i, i]) for k in METRIC_NAMES}
        e = {k: float(exact[k][i]) for k in METRIC_NAMES}
        rows.append(f"{n:22s} dy {incs[i]:.2f} N {runs[n][3]:2d}  pred mean {p['mean_cm']:7.3f} nstd {p['nstd']:.4f} "
                    f"cov {p['coverage']:.4f} | exact mean {e['mean_cm']:7.3f} nstd {e['nstd']:.4f} cov {e['coverage']:.4f}")
        assert bool(pred["in_reach"][i])
        assert abs(float(exact["centre_m"][i])) < 0.03             # the run's middle is its middle section
        assert abs(p["nstd"] - e["nstd"]) <= 0.03, rows[-1]
        assert abs(p["mean_cm"] / e["mean_cm"] - 1.0) <= 0.03, rows[-1]
        assert abs(p["coverage"] - e["coverage"]) <= 0.01, rows[-1]
        # measured: within 0.003 nstd and 1 % mean; keep a margin under the bound, not at it
        assert abs(p["nstd"] - e["nstd"]) <= 0.01 and abs(p["mean_cm"] / e["mean_cm"] - 1.0) <= 0.015, rows[-1]
    print("\n" + "\n".join(rows))
    # the numbers for the best Table 1 set at 0.4 m (middle of an exact 9-section run): 19.89 cm, 0.225
    k = names.index("straight-circles-best")
    assert abs(float(pred["nstd"][k, k]) - 0.225) < 0.01 and abs(float(pred["mean_cm"][k, k]) / 19.89 - 1) < 0.01


def _ring_spacing(scene) -> float:
    """y spacing (m) of the vertex rings of the structured default tunnel mesh."""
    vy = np.unique(np.round(scene.vertices[:, 1], 6))
    return float((vy[-1] - vy[0]) / (len(vy) - 1))


def test_uniform_in_y_layer(default_sim, default_scene):
    """A layer C on the faces above ground with |y| < W/2 (0 elsewhere): every window face whose shifted
    positions stay 2 raster cells from the layer's ends gets exactly C x (number of copies covering it), so
    W = n Δy gives n C; the period mean is C W / Δy (the mean scales like 1 / Δy) up to the raster's
    smoothing of the two sharp ends."""
    import jax.numpy as jnp

    from shotsim.lining import face_chart_sy, lining_metrics, lining_plan, lining_values

    _, y, above = face_chart_sy(default_sim)
    W, C = 21 * _ring_spacing(default_scene), 0.01                   # the layer ends between face rows
    h = np.where(above & (np.abs(y) < W / 2), C, 0.0)
    incs = np.array([W / 3, W / 5, W / 2, 0.2, 0.25, 0.33, 0.41])
    plan = lining_plan(default_sim, incs, centre_m=0.0, reach_m=0.6)
    H, _ = lining_values(plan, h)
    m = lining_metrics(plan, h)
    g = plan.cell_m
    for i, d in enumerate(incs):
        nf = int(plan.slot_nf[i])
        yf = np.asarray(plan.win_dy, np.float64)[:nf]
        pos = yf[:, None] + d * np.arange(-8, 9)[None, :]                # k = 0 included
        clear = np.all(np.abs(np.abs(pos) - W / 2) > 2 * g, axis=1)
        count = np.sum(np.abs(pos) < W / 2, axis=1)
        assert clear.sum() >= (500 if i < 3 else 0)         # W = n Δy: the ends meet in bands of 4 cells
        rtol, _ = tol.lining_value(int(count.max()), plan.reach_m, g)        # uniform raster: no position term
        np.testing.assert_allclose(np.asarray(H[i, :nf])[clear], C * count[clear], rtol=rtol)
        assert abs(float(m["mean_cm"][i]) / (100 * C * W / d) - 1) < 0.015
    for i in (0, 1):                                                  # W = 3 Δy, 5 Δy: n C but at the ends
        assert np.isclose(float(m["mean_cm"][i]), 100 * C * round(W / incs[i]), rtol=0.01)
        assert float(m["nstd"][i]) < 0.02


def test_no_overlap_gives_the_section(default_sim, runs):
    """An increment wider than the layer + 2 cells: no copy reaches the window, so the lining metrics are
    the layer's own over the same window (run_lining_metrics on the single section, centred at c)."""
    from shotsim.lining import METRIC_NAMES, lining_metrics, lining_plan, run_lining_metrics

    dev = default_sim.dev
    h = runs["straight-circles"][0]                                    # width 0.86 m
    plan = lining_plan(default_sim, [1.0], centre_m=0.0, reach_m=REACH_M)
    p = lining_metrics(plan, h)
    e = run_lining_metrics(h, dev.face_y, dev.face_z, default_sim.scene.ground_z, 1.0, centre_m=0.0)
    n = int(np.count_nonzero(h[np.abs(np.asarray(dev.face_y)) <= 0.5 + plan.edge_m]))   # the window's terms
    rtol = {"mean_cm": tol.weighted_mean_same_values(n), "coverage": tol.weighted_mean_same_values(n),
            "std_cm": tol.weighted_nstd_same_values(n), "nstd": tol.weighted_nstd_same_values(n), "max_cm": 0.0}
    for k in METRIC_NAMES:           # the same values summed in another order (window faces / all faces)
        np.testing.assert_allclose(float(p[k][0]), float(e[k]), rtol=rtol[k], err_msg=k)
    assert float(p["section_width_m"]) < 0.9


def test_rules_judge_the_wall_above_the_floor_band(default_sim):
    """The requirement's faces (shotsim.goal.judged_wall): a layer bare on the floor band and 2 cm + 1 cm per m of
    height above it. The exact run's minimum is 2 cm + the lowest judged face's height (float64 numpy over the
    window faces above the band). The periodised lining's window is judged on the same faces
    (LiningPlan.win_judged), and its copies only add, so its minimum is at least that; §6's coverage still
    counts the bare band (< 1)."""
    from shotsim.goal import FLOOR_BAND_M, judged_wall
    from shotsim.lining import lining_metrics, lining_plan, run_lining_metrics

    dev, g = default_sim.dev, float(default_sim.scene.ground_z)
    z, y = np.asarray(dev.face_z, np.float64), np.asarray(dev.face_y, np.float64)
    wall = judged_wall(z, g)
    assert not judged_wall(np.array([g + FLOOR_BAND_M]), g)[0] and judged_wall(np.array([g + FLOOR_BAND_M + 1e-6]), g)[0]
    h = np.where(wall, 0.02 + 0.01 * (z - g), 0.0)
    plan = lining_plan(default_sim, [1.0], centre_m=0.0, reach_m=REACH_M)
    np.testing.assert_array_equal(np.asarray(plan.win_judged) > 0, wall[np.asarray(plan.win_face)])
    inside = np.abs(y) < 0.5 + 0.5 * plan.edge_m                      # window weight > 0
    want = 100 * h[inside & wall].min()
    assert want == pytest.approx(2.0 + FLOOR_BAND_M, abs=0.05)        # the band's top edge
    e = run_lining_metrics(h, dev.face_y, dev.face_z, g, 1.0, centre_m=0.0)
    assert float(e["min_cm"]) == pytest.approx(want, rel=1e-5)
    assert float(e["p5_cm"]) >= want - 0.1                            # within one bin (1 mm) of a judged value
    p = lining_metrics(plan, h)
    assert float(p["min_cm"][0]) >= want * (1 - 1e-5)
    assert float(p["coverage"][0]) < 0.99 and float(e["coverage"]) < 0.99


def _reference_values(scene, dev, lay, plan, h, d):
    """float64 numpy reference of the periodisation (independent code from the definition in
    docs/lining.md, on the plan's raster grid): (face indices (sorted order), H (m), window weights)."""
    cen = to_sorted_order(dev, scene.face_centroids, fill=-1e9)          # padded faces: below ground
    theta, y, _ = scene.to_chart(cen)
    row_arc = np.asarray(dev.row_arc, np.float64)
    s = np.interp(theta, scene.chart_theta0 + scene.chart_dtheta * np.arange(len(row_arc)), row_arc)
    above = cen[:, 2] > scene.ground_z + 0.01
    g, n_s, n_y = plan.cell_m, plan.n_s, plan.n_y
    u, v = (s - plan.s0) / g, (y - plan.y0) / g
    on = above & (v >= 0) & (v <= n_y - 1)
    num, den = np.zeros((n_s, n_y)), np.zeros((n_s, n_y))
    for f in np.nonzero(on)[0]:
        i, j = int(math.floor(u[f])), int(math.floor(v[f]))
        a, b = u[f] - i, v[f] - j
        for di, dj, w in ((0, 0, (1 - a) * (1 - b)), (0, 1, (1 - a) * b), (1, 0, a * (1 - b)), (1, 1, a * b)):
            num[i + di, j + dj] += w * h[f]
            den[i + di, j + dj] += w
    R = np.where(den > 0, num / np.where(den > 0, den, 1), 0.0)

    def sample(f, yq):
        vq = (yq - plan.y0) / g
        i, j = int(math.floor(u[f])), int(math.floor(vq))
        if j < 0 or j > n_y - 2:
            return 0.0
        a, b = u[f] - i, vq - j
        return ((1 - a) * ((1 - b) * R[i, j] + b * R[i, j + 1]) + a * ((1 - b) * R[i + 1, j] + b * R[i + 1, j + 1]))

    c, e = plan.centre_m, plan.edge_m
    w = np.clip(0.5 + (0.5 * d - np.abs(y - c)) / e, 0.0, 1.0) * above
    faces = np.nonzero(w > 0)[0]
    H = np.array([h[f] + sum(sample(f, y[f] + k * d) for k in range(-40, 41) if k) for f in faces])
    return faces, H, w[faces]


def test_float64_reference(default_sim, default_scene, runs):
    from shotsim.lining import lining_metrics, lining_plan, lining_values

    dev, lay = default_sim.dev, default_sim.layout
    h = runs["zigzag-circles-a"][0]
    d = 0.27
    plan = lining_plan(default_sim, [d], centre_m=0.0, reach_m=REACH_M)
    faces, H_ref, w_ref = _reference_values(default_scene, dev, lay, plan, h, d)
    H, w = lining_values(plan, h)
    nf = int(plan.slot_nf[0])
    win = np.asarray(plan.win_face)[:nf]
    H, w = np.asarray(H[0, :nf], np.float64), np.asarray(w[0, :nf], np.float64)
    keep = w > 0
    order = np.argsort(win[keep])
    np.testing.assert_array_equal(win[keep][order], faces)
    # the window weights: |y - c| in float32 (coordinates up to COORD_M) over edge_m
    np.testing.assert_allclose(w[keep][order], w_ref, atol=tol.chain_rtol(4) * tol.COORD_M / plan.edge_m)
    copies = int(math.ceil(2 * plan.reach_m / d))
    rtol, atol = tol.lining_value(copies, plan.reach_m, plan.cell_m)
    np.testing.assert_allclose(H[keep][order], H_ref, rtol=rtol, atol=atol * float(np.max(h)))
    m = lining_metrics(plan, h)
    ref = reference.weighted_metrics(H_ref, w_ref)
    n = len(faces)               # values off by rtol, atol each, then summed over the window
    val = rtol + atol * float(np.max(h)) / ref["mean_cm"] * 100
    for k, r in (("mean_cm", val + tol.weighted_mean_same_values(n)), ("max_cm", rtol + atol * float(np.max(h)) / ref["max_cm"] * 100),
                 ("nstd", val * (2 + math.sqrt(1 + ref["nstd"] ** 2) / ref["nstd"]) + tol.weighted_nstd_same_values(n)),
                 ("coverage", tol.weighted_mean_same_values(n))):
        np.testing.assert_allclose(float(m[k][0]), ref[k], rtol=r, err_msg=k)


def test_gradients(default_sim, runs):
    """d lining nstd / d Δy and d mean / d Δy against central differences (a box plan: one traced
    increment anywhere in [0.3, 0.6] m); Euler identities in h: nstd is scale-free (grad . h = 0), the mean
    is linear (grad . h = mean); outside the box the metrics are NaN."""
    import jax
    import jax.numpy as jnp

    from shotsim.lining import lining_metrics, lining_plan

    h = jnp.asarray(runs["straight-circles-best"][0], jnp.float32)
    plan = lining_plan(default_sim, box=(0.3, 0.6), centre_m=0.0, reach_m=REACH_M)

    @jax.jit
    def f(plan, h, d):
        m = lining_metrics(plan, h, jnp.reshape(d, (1,)))
        return jnp.stack([m["nstd"][0], m["mean_cm"][0]])

    jac = jax.jit(jax.jacfwd(f, argnums=2))
    eps = 2e-3
    for d in (0.4, 0.55):
        g = np.asarray(jac(plan, h, jnp.float32(d)))
        fd = (np.asarray(f(plan, h, jnp.float32(d + eps))) - np.asarray(f(plan, h, jnp.float32(d - eps)))) / (2 * eps)
        np.testing.assert_allclose(g, fd, rtol=0.05, atol=0.005)
    gh = jax.jit(jax.grad(lambda h, plan, d: f(plan, h, d)[0]))(h, plan, jnp.float32(0.4))
    gm = jax.jit(jax.grad(lambda h, plan, d: f(plan, h, d)[1]))(h, plan, jnp.float32(0.4))
    v = np.asarray(f(plan, h, jnp.float32(0.4)))
    assert abs(float(jnp.vdot(gh, h))) < 1e-5
    np.testing.assert_allclose(float(jnp.vdot(gm, h)), v[1], rtol=1e-4)
    assert np.isnan(np.asarray(f(plan, h, jnp.float32(0.65)))).all()


def test_mean_scales_like_inverse_increment(default_sim, runs):
    """Over the default grid the period mean x Δy is the layer's volume per metre of tunnel: constant."""
    from shotsim.lining import default_increments, lining_metrics, lining_plan

    h = runs["straight-circles-best"][0]
    inc = default_increments(1.45)
    assert len(inc) == 28 and inc[0] == 0.1 and inc[-1] == 1.45
    m = lining_metrics(lining_plan(default_sim, inc, centre_m=0.0, reach_m=REACH_M), h)
    vol = np.asarray(m["mean_cm"]) * inc
    assert np.abs(vol / vol.mean() - 1).max() < 0.015
    assert np.isclose(float(m["section_width_m"]), 1.453, atol=0.01)


def test_choose_increment():
    import jax.numpy as jnp

    from shotsim.goal import Goal
    from shotsim.lining import advance_m_per_min, choose_increment

    inc = jnp.array([[0.1, 0.2, 0.3, 0.4]] * 2)
    lin = {"increment_m": inc, "section_width_m": jnp.array([0.35, 0.35]),
           "mean_cm": jnp.array([[10.0, 6.0, 5.2, 4.0], [8.0, 7.0, 6.5, 6.0]]),
           "nstd": jnp.array([[0.1, 0.2, 0.3, 0.05], [0.1, 0.2, 0.3, 0.05]]),
           "coverage": jnp.array([[1.0, 1.0, 0.95, 0.8], [1.0, 1.0, 0.85, 1.0]]),
           "std_cm": jnp.zeros((2, 4)), "max_cm": jnp.zeros((2, 4))}
    c = choose_increment(lin)
    # set 0: only 0.3 meets (0.2: mean 6.0 misses by 0.5 cm; 0.4 is wider than the layer)
    # set 1: none meets; 0.3 misses least (mean by 1.0 cm, coverage by 0.05), 0.4 is not allowed
    assert np.asarray(c["index"]).tolist() == [2, 2]
    assert np.asarray(c["meets_goal"]).tolist() == [True, False]
    np.testing.assert_allclose(np.asarray(c["mean_gap_cm"]), [0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(c["coverage_gap"]), [0.0, 0.05], atol=1e-6)
    np.testing.assert_allclose(np.asarray(c["increment_m"]), [0.3, 0.3])
    c2 = choose_increment(lin, Goal(rules=()))                                # least nstd within the width
    assert np.asarray(c2["index"]).tolist() == [0, 0]
    assert np.isclose(advance_m_per_min(0.4, 701.45), 0.4 / 701.45 * 60)


def test_one_sections_host_pieces_are_the_traced_ones_bit_for_bit(default_sim, runs):
    """section_lining (simulate's metrics.json `lining`) runs the chooser in numpy on the host (xp=np) and the
    section bounds as one jitted call: each gives the bits of the op-by-op jnp path it replaced, on a real
    layer's metrics for several goals and on a table with NaN metrics and a set that meets nothing."""
    import jax.numpy as jnp

    from shotsim.goal import Goal
    from shotsim.lining import _section_bounds, choose_increment, default_increments, lining_metrics, lining_plan
    from shotsim.metrics import section_bounds

    h = jnp.asarray(runs["straight-circles-best"][0], jnp.float32)
    face_y = default_sim.dev.face_y
    assert [np.asarray(v).tobytes() for v in _section_bounds(h, face_y)] == \
        [np.asarray(v).tobytes() for v in section_bounds(h, face_y)]
    lin = lining_metrics(lining_plan(default_sim, default_increments(1.45), centre_m=0.0, reach_m=REACH_M), h)
    table = {k: np.asarray(v) for k, v in lin.items()}
    table["nstd"] = np.where(np.arange(table["nstd"].shape[-1]) % 5 == 3, np.nan, table["nstd"]).astype(np.float32)
    goals = (Goal(), Goal(rules=()), Goal.parse("mean>=6cm"), Goal.parse("mean>=900cm"))
    for metrics in ({k: np.asarray(v) for k, v in lin.items()}, table):
        for goal in goals:
            on_host = choose_increment(metrics, goal, xp=np)
            traced = choose_increment({k: jnp.asarray(v) for k, v in metrics.items()}, goal)
            assert set(on_host) == set(traced)
            for k in traced:
                a, b = np.asarray(on_host[k]), np.asarray(traced[k])
                assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), (goal, k, a, b)
    assert not bool(choose_increment(table, goals[-1], xp=np)["meets_goal"])       # 9 m: nothing meets


def test_plan_errors_and_reach(default_sim, runs):
    from shotsim.lining import lining_metrics, lining_plan, lining_reach

    assert lining_reach(np.array([-0.7266, -0.2]), np.array([0.7266, 0.31]), 0.0) == pytest.approx(0.8)
    assert lining_reach(-0.5, 0.3, 0.0) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="> 0"):
        lining_plan(default_sim, [0.0, 0.3])
    with pytest.raises(ValueError, match="leaves the mesh"):
        lining_plan(default_sim, [1.0], centre_m=3.8)
    h = runs["straight-circles-best"][0]                               # half-width 0.73 m
    short = lining_metrics(lining_plan(default_sim, [0.4], centre_m=0.0, reach_m=0.5), h)
    assert not bool(short["in_reach"])


def test_sample_groups_are_optimal():
    """The increments' grouping (shotsim.lining._sample_groups) is the least padded cost over every split of
    the increments, in ascending order, into at most max_groups runs (brute force), and covers each once."""
    import itertools

    from shotsim.lining import FACE_COST, _sample_groups

    rng = np.random.default_rng(5)
    for _ in range(20):
        n = int(rng.integers(1, 8))
        inc = rng.permutation(np.round(0.1 + 0.05 * np.arange(n), 3))
        reads = [int(x) for x in rng.integers(100, 5000, n)]
        faces = [int(x) for x in rng.integers(100, 3000, n)]
        order = list(np.argsort(inc))
        cost = lambda runs: sum(len(r) * (max(reads[i] for i in r) + FACE_COST * max(faces[i] for i in r)) for r in runs)
        for G in (1, 2, 3):
            got = _sample_groups(inc, reads, faces, G)
            assert sorted(i for g in got for i in g) == list(range(n)) and len(got) <= G
            best = min(cost([order[a:b] for a, b in zip((0,) + cut, cut + (n,))])
                       for m in range(min(G, n)) for cut in itertools.combinations(range(1, n), m))
            assert cost(got) == pytest.approx(best)


def test_grouped_reads_equal_one_loop(default_sim, runs):
    """The plan's shifted reads are pruned to those that can land on the raster and grouped into up to
    MAX_SAMPLE_GROUPS loops, each on its own widest window: the lining values and metrics equal those of
    one loop over every increment (max_groups=1), for a grid and for a box: the values bit for bit (the
    dropped reads and padded faces add exact zeros to sums in a fixed order), the metrics within the
    float32 bound of their sums over the window (another window length: another reduction); the pruned
    reads are fewer than the K x window prefix of each increment."""
    from shotsim.lining import lining_metrics, lining_plan, lining_values

    h = np.stack([runs[n][0] for n in ("straight-circles-best", "zigzag-circles-b")]).astype(np.float32)
    incs = np.round(0.1 + 0.05 * np.arange(20), 3)
    for kw in (dict(increments=incs), dict(box=(0.2, 0.9))):
        grouped = lining_plan(default_sim, centre_m=0.0, reach_m=REACH_M, **kw)
        one = lining_plan(default_sim, centre_m=0.0, reach_m=REACH_M, max_groups=1, **kw)
        assert len(one.groups) == 1 and len(grouped.groups) == (3 if "increments" in kw else 1)
        K = [np.abs(np.asarray(k)).max(axis=1) for k in grouped.samp_k]              # shifts each side
        nf = [np.asarray(grouped.slot_nf)[np.array(g)] for g in grouped.groups]
        full = int(max(np.max(n * 2 * k) for n, k in zip(nf, K)))                    # every (face, k) read
        assert grouped.n_samples == one.n_samples < full
        n = int(np.max(grouped.slot_nf))
        for key, v in lining_metrics(grouped, h).items():
            if np.asarray(v).dtype == bool or key in ("increment_m", "section_width_m", "max_cm"):
                np.testing.assert_array_equal(np.asarray(v), np.asarray(lining_metrics(one, h)[key]), err_msg=key)
            else:
                np.testing.assert_allclose(np.asarray(v), np.asarray(lining_metrics(one, h)[key]), err_msg=key,
                                           rtol=tol.weighted_nstd_same_values(n))
        for a, b in zip(lining_values(grouped, h), lining_values(one, h)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_rule_metrics_against_a_float64_reference(default_sim, runs):
    """The lining's min_cm and p5_cm (shotsim.lining.rule_metrics, the rules' columns lining_min_cm,
    lining_p5_cm) equal the minimum and the weighted 5th percentile of the lining values and window weights
    on the judged faces (plan.win_judged: shotsim.goal.judged_wall; float64, planner.layer_cells
    .weighted_percentile) within one histogram bin; the chooser carries them; the target metrics read the same
    faces."""
    import jax.numpy as jnp

    from planner.layer_cells import weighted_percentile
    from shotsim.lining import PCT_BIN_M, binned_percentile, choose_increment, lining_metrics, lining_plan, lining_values

    h = runs["straight-circles"][0]
    incs = np.array([0.3, 0.4, 0.5])
    plan = lining_plan(default_sim, incs, centre_m=0.0, reach_m=REACH_M)
    H, w = (np.asarray(x, np.float64) for x in lining_values(plan, h))
    w = w * np.asarray(plan.win_judged, np.float64)                  # the requirement's faces
    m = lining_metrics(plan, h)
    for i in range(len(incs)):
        on = w[i] > 0
        assert float(m["min_cm"][i]) == pytest.approx(100 * H[i][on].min(), abs=1e-4)
        ref = weighted_percentile(H[i][on], w[i][on], 5.0)
        assert abs(float(m["p5_cm"][i]) - 100 * ref) <= 100 * PCT_BIN_M, (i, float(m["p5_cm"][i]), 100 * ref)
        assert float(m["min_cm"][i]) <= float(m["p5_cm"][i]) <= 100 * np.average(H[i][on], weights=w[i][on])
    rng = np.random.default_rng(2)                           # the histogram against numpy on uniform weights
    x = rng.uniform(0.0, 0.2, (3, 4000)).astype(np.float32)
    np.testing.assert_allclose(np.asarray(binned_percentile(jnp.asarray(x), jnp.ones(4000), 5.0)),
                               np.percentile(x, 5, axis=1), atol=PCT_BIN_M)
    best = choose_increment({k: v[None] for k, v in m.items() if k != "in_reach"} | {"section_width_m": m["section_width_m"][None]})
    k = int(best["index"][0])
    assert float(best["p5_cm"][0]) == float(m["p5_cm"][k]) and float(best["min_cm"][0]) == float(m["min_cm"][k])
    # against a per-face target (a design line's): the shares and means of the window faces, float64
    from shotsim.device import to_mesh_order
    rng = np.random.default_rng(5)
    target = rng.uniform(0.0, 2.0, len(h)) * float(np.mean(H[0][w[0] > 0]))
    mt = lining_metrics(plan, h, target_m=target)
    tw = target[np.asarray(plan.win_face)]
    for i in range(len(incs)):
        on, d = w[i] > 0, H[i] - tw
        assert float(mt["below_target"][i]) == pytest.approx(w[i][on & (d < 0)].sum() / w[i][on].sum(), abs=1e-5)
        assert float(mt["missing_cm"][i]) == pytest.approx(100 * np.average(np.maximum(-d, 0)[on], weights=w[i][on]),
                                                           rel=1e-4)
        assert float(mt["excess_cm"][i]) - float(mt["missing_cm"][i]) == pytest.approx(
            100 * np.average(d[on], weights=w[i][on]), rel=1e-4, abs=1e-4)
        assert float(mt["p5_cm"][i]) == float(m["p5_cm"][i])            # the other metrics unchanged
    assert "below_target" not in m and to_mesh_order is not None
