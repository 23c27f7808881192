"""Grid sweeps: rows equal single simulations, kill-and-resume, sharding over forced CPU devices."""
import os
import re
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from shotsim import Simulator
from shotsim.batching import plan_batches
from sweeps import dataset, engine, grid

import tolerances as tol

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = {"path": "straight-circles", "vary": {"speed": [0.4, 0.5], "radius": [0.1, 0.3], "frequency": [2, 5]}}

# A child sweep on the coarse tunnel (same construction as the coarse_scene fixture), 2 sets per shard.
CHILD = """
import os, sys
from planner.scene_build import build_scene
from planner.tunnel import make_tunnel
from shotsim import Simulator
from sweeps import engine, grid
sim = Simulator(build_scene(make_tunnel(length=2.0, face_area_cm2=40.0, seed=3), name="coarse"))
defn = grid.normalize({defn!r})
s = engine.run_grid(sim, defn, sys.argv[1], batch_size=int(sys.argv[2]),
                    on_batch=lambda *a: print("batch", *a, flush=True))
print("summary", s.total, s.skipped, s.computed, flush=True)
"""


def _child(defn, out_dir, batch, env_extra=None):
    env = {**os.environ, **(env_extra or {})}
    return subprocess.Popen([sys.executable, "-c", CHILD.format(defn=defn), out_dir, str(batch)], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _rows(out_dir):
    t = dataset.read_metrics(out_dir)
    return {r["run_id"]: r for r in t.to_pylist()}


@pytest.fixture(scope="module")
def small_sweep(coarse_scene, tmp_path_factory):
    """SMALL swept in this process (one device, 4 sets per batch): {"sim", "defn", "dir", "summary"}; the
    rows of test_sweep_rows_equal_single_simulations and the one-device side of
    test_two_forced_cpu_devices_equal_one."""
    sim = Simulator(coarse_scene)
    defn = grid.normalize(SMALL)
    out = str(tmp_path_factory.mktemp("small-sweep") / "sw")
    return {"sim": sim, "defn": defn, "dir": out, "summary": engine.run_grid(sim, defn, out, batch_size=4)}


def test_sweep_rows_equal_single_simulations(coarse_scene, small_sweep):
    sim, defn, sw, s = (small_sweep[k] for k in ("sim", "defn", "dir", "summary"))
    assert (s.total, s.computed, s.skipped) == (8, 8, 0)
    rows = _rows(sw)
    assert len(rows) == 8
    model = sim.model_record
    shapes = sim.common_shapes(grid.trajectories(defn))          # one compilation for every single run
    for t in grid.trajectories(defn)[::3]:
        out = sim.run(t, shapes)
        row = rows[dataset.run_id(t, coarse_scene.mesh_sha256, model)]
        h, steps = np.asarray(out.heightmap), int(out.n_steps)
        assert row["steps"] == steps
        bounds = tol.section_tolerances(out.metrics, h, steps, sim.dev.face_y, sim.dev.face_z, sim.scene.ground_z)
        for name in dataset.METRIC_COLUMNS + ("section_width_m", "section_y_lo_m", "section_y_hi_m"):
            rtol, atol = bounds[name]
            assert row[name] == pytest.approx(float(out.metrics[name]), rel=rtol, abs=atol), name
        t_proj = float(out.metrics["projection_time_s"])
        assert row["projection_time_s"] == pytest.approx(t_proj, rel=tol.projection_time(t_proj, t.speed, shapes.n_vertices))
    _assert_lining_columns(sim, defn, rows, sw)
    # the same sweep again: nothing to do
    s2 = engine.run_grid(sim, defn, sw)
    assert (s2.computed, s2.skipped) == (0, 8)
    # a different definition in the same directory is refused
    with pytest.raises(dataset.SweepDirError, match="different sweep"):
        engine.run_grid(sim, grid.normalize({**SMALL, "fixed": {"duty": 0.5}}), sw)


def _assert_lining_columns(sim, defn, rows, out_dir):
    """Every row's lining columns equal shotsim.lining on the set's own heightmap (single-set kernel), with
    the sweep's one plan (sweep.json's lining setup) and the default goal's chooser."""
    import json

    import jax.numpy as jnp

    from shotsim.lining import advance_m_per_min, choose_increment, lining_metrics, lining_plan
    from sweeps.lining import LINING_COLUMNS, LiningSetup

    with open(os.path.join(out_dir, "sweep.json")) as fh:
        setup = LiningSetup.from_dict(json.load(fh)["identity"]["lining"])
    assert setup.increments[0] == 0.1 and setup.increments[-1] == 1.05 and len(setup.increments) == 20
    assert (setup.centre_m, setup.reach_m, setup.target_mean_cm, setup.min_coverage) == (0.0, 0.6, 5.0, 0.9)
    plan = lining_plan(sim, np.array(setup.increments), centre_m=0.0, reach_m=setup.reach_m)
    model = sim.model_record
    trajs = grid.trajectories(defn)
    shapes = sim.common_shapes(trajs)
    outs = [sim.run(t, shapes) for t in trajs]
    per_row, n_max = [], 0
    h = jnp.stack([o.heightmap for o in outs])
    lin = lining_metrics(plan, h)
    best = choose_increment(lin)
    assert bool(np.all(lin["in_reach"]))
    for i, t in enumerate(trajs):
        row = rows[dataset.run_id(t, sim.scene.mesh_sha256, model)]
        assert set(LINING_COLUMNS) <= set(row)
        d = float(best["increment_m"][i])
        assert row["increment_m"] == pytest.approx(d, abs=1e-6)          # the grid's value (rounded to 1e-6 m)
        assert row["increment_m"] <= float(lin["section_width_m"][i]) + 1e-6
        n_window = int(np.count_nonzero(np.asarray(h[i])[np.abs(np.asarray(sim.dev.face_y)) <= d / 2 + plan.edge_m]))
        bounds = tol.lining_tolerances({k: best[k][i] for k in ("mean_cm", "nstd", "max_cm")}, h[i],
                                       int(outs[i].n_steps), increment_m=d, reach_m=plan.reach_m, cell_m=plan.cell_m,
                                       n_window=n_window)
        for k in ("mean_cm", "std_cm", "nstd", "max_cm", "coverage"):
            rtol, atol = bounds[k]
            assert row["lining_" + k] == pytest.approx(float(best[k][i]), rel=rtol, abs=atol), k
        per_row.append({"lining_" + k: v for k, v in bounds.items()})
        n_max = max(n_max, n_window)
        assert row["advance_m_per_min"] == pytest.approx(float(advance_m_per_min(d, row["projection_time_s"])),
                                                         rel=tol.chain_rtol(2))     # one division, one product
    assert sum(bool(x) for x in best["meets_goal"]) >= 4                  # the goal is met with real overlap
    assert min(r["increment_m"] for r in rows.values()) < 0.5
    t_proj = np.array([rows[dataset.run_id(t, sim.scene.mesh_sha256, model)]["projection_time_s"] for t in trajs])
    _assert_device_columns(sim, setup, trajs, np.asarray(h), t_proj, tol.weighted_nstd_same_values(n_max), per_row)


def _assert_device_columns(sim, setup, trajs, h, t_proj, same_rtol, per_row):
    """sweeps.lining.LiningColumns on layers left on the device equals the same on the host: h (B, nf) m
    the sets' layers (sorted order), t_proj (B,) s; same_rtol: the float32 bound of the same layers on
    another code path (the window's sums in another order), per_row: each set's {column: (rtol, atol)}
    for its layer from another simulation (tests/tolerances.py)."""
    from shotsim.simulate import DeviceHeightmaps, Heightmaps
    from sweeps.lining import LINING_COLUMNS, LiningColumns

    def close(got, want, rows=None):
        for k in LINING_COLUMNS:
            if k == "increment_m":          # the chosen grid value
                np.testing.assert_array_equal(got[k], want[k], err_msg=k)
                continue
            for j, (a, b) in enumerate(zip(got[k], want[k])):
                rtol, atol = (same_rtol, 0.0) if rows is None or k not in per_row[rows[j]] else per_row[rows[j]][k]
                assert a == pytest.approx(b, rel=rtol + same_rtol, abs=atol, nan_ok=True), (k, j)   # target: NaN

    # the sweep's columns from layers left on the device (rows in another order, two empty places, as
    # Simulator.run_many(heightmaps=Heightmaps.DEVICE) returns them) equal those of the same layers on the host

    cols = LiningColumns(sim, setup)
    rng = np.random.default_rng(0)
    pos = rng.permutation(len(trajs) + 2)[:len(trajs)]
    h_rows = np.zeros((len(trajs) + 2, h.shape[1]), np.float32)
    h_rows[pos] = np.asarray(h)
    on_host, on_device = cols(np.asarray(h), t_proj), cols(DeviceHeightmaps(jax.device_put(h_rows), pos), t_proj)
    close(on_device, on_host)
    # chunks of 3 over a shard of 10 rows whose last real row is 8: chunks at 0, 3, 6 (rows 9 skipped,
    # 2 empty places read); the device path compiles once for the shard (warm_up), whatever the batch.
    # The rows are sharded as simulate_many's output is (a jit output on a mesh over the devices, axis "d")
    from jax.sharding import Mesh, PartitionSpec

    from sweeps.lining import _columns_of_rows

    mesh = Mesh(np.array(jax.devices()[:1]), ("d",))
    as_output = jax.jit(jax.shard_map(lambda x: x, mesh=mesh, in_specs=PartitionSpec("d"), out_specs=PartitionSpec("d")))

    cols3 = LiningColumns(sim, setup, chunk=3, n_devices=1)     # the shards below are on the first device
    pos = np.array([8, 0, 2, 3, 4, 5, 6, 7])
    h_rows = np.zeros((10, h.shape[1]), np.float32)
    h_rows[pos] = np.asarray(h)
    cols3.warm_up(10)
    cols3._warming.join()
    compiled = _columns_of_rows._cache_size()
    dh = DeviceHeightmaps(as_output(h_rows), pos)
    for sub in (slice(None), slice(0, 5)):        # the whole batch, then a short one: rows up to 8 only
        got = cols3(DeviceHeightmaps(dh.h, pos[sub]), t_proj[sub])
        close(got, {k: v[sub] for k, v in on_host.items()})
    real = sim.run_many(trajs, heightmaps=Heightmaps.DEVICE, per_device=10, n_devices=1).heightmaps   # the sweep's own path
    close(cols3(real, t_proj), on_host, rows=range(len(trajs)))
    assert _columns_of_rows._cache_size() == compiled
    # a shard longer than a chunk but not a multiple of it: the last chunk holds the rest, then empty layers
    pos = np.array([9, 0, 1, 2, 3, 4, 5, 6])
    h_rows = np.zeros((10, h.shape[1]), np.float32)
    h_rows[pos] = np.asarray(h)
    close(cols3(DeviceHeightmaps(as_output(h_rows), pos), t_proj), on_host)
    _assert_packed_chunks(cols3, as_output, h, t_proj, compiled)


def _assert_packed_chunks(cols, as_output, h, t_proj, compiled):
    """Two shards' short tails packed into one chunk (sweeps.lining.pack_chunks: 2 + 1 rows in one chunk of 3,
    beside the second shard's full chunk; on two devices the tail moves to the other's device) give each set's
    columns bit for bit as the shards' own chunks do, with no compilation beyond the warm-up's. cols: a
    LiningColumns of chunk 3 warmed up for shards of 10 rows; as_output: shards them as a kernel's output."""
    from sweeps.lining import _columns_of_rows, pack_chunks

    rows = [np.zeros((10, h.shape[1]), np.float32) for _ in range(2)]
    rows[0][:2], rows[1][:4] = np.asarray(h)[:2], np.asarray(h)[2:6]     # 2 real rows; 4 (a chunk and 1)
    shards = [as_output(r).addressable_shards[0] for r in rows]
    pieces = [(sh.device, sh.data, r0, n) for sh, r0, n in zip(shards, (0, 10), (2, 4))]
    chunks = pack_chunks(pieces, 3)
    assert sorted((c.n, c.n_more, c.out, c.out_more) for c in chunks) == [(2, 1, 0, 13), (3, 0, 10, 0)], chunks
    t_rows = np.ones(20, np.float32)
    t_rows[[0, 1, 10, 11, 12, 13]] = t_proj[:6]
    got = cols._dispatch(cols.plan, pieces, t_rows)()
    for d, data, r0, n in pieces:                     # each shard alone, its own chunks (nothing packed)
        for a in range(0, n, 3):
            m = min(3, n - a)
            tp = jax.device_put(t_rows[r0 + a:r0 + a + 3] if m == 3 else np.pad(t_rows[r0 + a:r0 + a + m], (0, 3 - m),
                                                                                 constant_values=1.0), d)
            want = _columns_of_rows(cols._plan_on(cols.plan, d), data, np.int32(a), np.int32(m), data, np.int32(0),
                                    tp, None, goal=cols.goal, chunk=3)
            for k in got:
                assert np.asarray(got[k])[r0 + a:r0 + a + m].tobytes() == np.asarray(want[k])[:m].tobytes(), (k, r0 + a)
    assert _columns_of_rows._cache_size() == compiled


def test_old_format_dataset_is_refused(coarse_scene, tmp_path):
    """A DIR written before the lining columns (dataset_format 1) is never resumed into: one line saying
    so and what to do; a different lining setup (goal, --increment) is a different sweep."""
    import json

    sim = Simulator(coarse_scene)
    defn = grid.normalize({"path": "straight", "vary": {"speed": [0.5]}})
    out = tmp_path / "old"
    out.mkdir()
    ident = engine.identity(defn, coarse_scene.mesh_sha256, sim.model_record)
    ident["dataset_format"] = 1
    del ident["lining"]
    (out / "sweep.json").write_text(json.dumps({"identity": ident, "n_sets": 1}))
    with pytest.raises(dataset.SweepDirError) as e:
        engine.run_grid(sim, defn, str(out))
    msg = str(e.value)
    assert "format 1 (written before the lining columns" in msg and "rerun the sweep into a new --out" in msg
    assert "\n" not in msg and not (out / "metrics").exists()
    from shotsim.goal import Goal
    from shotsim.lining import LiningError
    from sweeps import lining

    s1 = lining.setup_for(coarse_scene, grid.trajectories(defn))
    assert s1 == lining.setup_for(coarse_scene, grid.trajectories(defn), goal=Goal())
    assert s1 != lining.setup_for(coarse_scene, grid.trajectories(defn), goal=Goal.of(target_mean_cm=6.0))
    fixed = lining.setup_for(coarse_scene, grid.trajectories(defn), increment=0.3)
    assert fixed.increments == (0.3,) and fixed.fixed
    for bad, needle in ((0.0, "must be > 0"), (-0.2, "must be > 0"), (1.99, "wider than the mesh allows")):
        with pytest.raises(LiningError, match=needle):
            lining.setup_for(coarse_scene, grid.trajectories(defn), increment=bad)


def test_kill_and_resume(coarse_scene, tmp_path):
    defn = {"path": "straight-circles", "vary": {"speed": [0.3, 0.4, 0.5], "radius": [0.1, 0.2, 0.3, 0.4],
                                                 "frequency": [2, 4]}}
    n_sets = 24
    out = str(tmp_path / "sw")
    child = _child(defn, out, 2)
    metrics_dir = os.path.join(out, "metrics")
    deadline = time.time() + 240
    try:
        while time.time() < deadline:
            shards = [n for n in os.listdir(metrics_dir) if n.endswith(".parquet")] if os.path.isdir(metrics_dir) else []
            if len(shards) >= 2 or child.poll() is not None:
                break
            time.sleep(0.05)
        assert child.poll() is None, "the sweep finished before it could be killed: " + child.stderr.read()[-500:]
        os.kill(child.pid, signal.SIGKILL)
        child.wait(30)
    finally:
        if child.poll() is None:
            child.kill()
    done_before = len(dataset.done_run_ids(out))
    assert 0 < done_before < n_sets
    # the resume reads only what the killed process left on disk: in this process (the coarse scene, the
    # child's), which reuses the suite's compiled kernels instead of starting a third interpreter
    s = engine.run_grid(Simulator(coarse_scene), grid.normalize(defn), out, batch_size=2)
    assert (s.total, s.skipped, s.computed) == (n_sets, done_before, n_sets - done_before)
    ids = dataset.read_metrics(out).column("run_id").to_pylist()
    assert len(ids) == n_sets and len(set(ids)) == n_sets
    assert not [n for n in os.listdir(metrics_dir) if not n.endswith(".parquet")]   # no stray partial shards


def test_two_forced_cpu_devices_equal_one(small_sweep, tmp_path):
    """SMALL in a child on 2 forced host devices (8 sets per batch: 4 per device) against the same sweep on
    one device: this process's (small_sweep, 4 sets per batch) when it has one CPU device, else a child's."""
    from shotsim.lining import face_chart_sy, raster_cell

    results = {}
    if jax.local_device_count() == 1 and jax.devices()[0].platform == "cpu":
        results[1] = _rows(small_sweep["dir"])
    for n_dev in (1, 2):
        if n_dev in results:
            continue
        out = str(tmp_path / f"d{n_dev}")
        kept = re.sub(r"--xla_force_host_platform_device_count=\S*", "", os.environ.get("XLA_FLAGS", ""))
        flags = f"{kept} --xla_force_host_platform_device_count={n_dev}".strip()
        p = _child(SMALL, out, 8, {"XLA_FLAGS": flags})       # the suite's and the user's flags kept (the ISA)
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
        results[n_dev] = _rows(out)
    for n_dev in (1, 2):
        assert {r["device_kind"] for r in results[n_dev].values()} == {f"cpu:cpu x{n_dev}"}
    assert results[1].keys() == results[2].keys()
    sim = small_sweep["sim"]
    n_faces, cell_m = sim.layout.n_faces, raster_cell(*face_chart_sy(sim))   # n: a bound
    for rid, a in results[1].items():
        b = results[2][rid]
        assert a["steps"] == b["steps"] and a["increment_m"] == b["increment_m"]
        # (the layers are not at hand: no bound shift; test_sweep_rows_equal_single_simulations has them)
        bounds = tol.section_tolerances_sized(a, n_faces, a["max_cm"] / 100, a["steps"])
        bounds.update(tol.lining_tolerances_sized({k: a["lining_" + k] for k in ("mean_cm", "nstd", "max_cm")},
                                                  n_faces, a["max_cm"] / 100, a["steps"], increment_m=a["increment_m"],
                                                  reach_m=0.6, cell_m=cell_m, prefix="lining_"))
        for name in ("mean_cm", "nstd", "coverage", "nstd_1_3", "max_cm_2_3", "lining_nstd", "lining_mean_cm"):
            rtol, atol = bounds[name]     # the lining: on 2 devices, each computes its own shard's rows
            assert b[name] == pytest.approx(a[name], rel=rtol, abs=atol), name


def test_plan_batches_caps_sets_and_steps():
    steps = [100, 5, 70, 30, 30, 200, 1]
    batches = plan_batches(steps, max_sets=3, max_steps=210)
    assert sorted(i for b in batches for i in b) == list(range(len(steps)))
    for b in batches:
        assert len(b) <= 3
        assert len(b) == 1 or sum(steps[i] for i in b) <= 210
    assert batches[0] == [5]                      # longest first; 200 + 100 would exceed the cap


def test_grid_definitions():
    assert len(grid.trajectories(grid.load("table1"))) == 1000
    t2 = grid.trajectories(grid.load("table2"))
    assert len(t2) == 1024 and {t.path for t in t2} == {"zigzag-circles"}
    d = grid.load("table1")
    assert d["vary"]["speed"] == [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5]
    assert d["vary"]["frequency"] == list(range(1, 11))
    lin = grid.trajectories(grid.load("lining"))                 # faster and thinner passes for the lining
    assert len(lin) == 200 and max(t.speed for t in lin) == 1.5 and {t.flow_high for t in lin} == {2.0, 4.0}
    for bad, words in [({"path": "straight", "vary": {"speed": {"min": 0.5, "max": 0.1, "step": 0.1}}}, "min"),
                       ({"path": "straight", "vary": {"speed": {"min": 0.1, "max": 0.5, "step": 0}}}, "step"),
                       ({"path": "straight", "vary": {"sped": [0.1]}}, "unknown"),
                       ({"path": "straight", "vary": {"speed": [-0.1]}}, "speed must be > 0")]:
        with pytest.raises(grid.GridError, match=words):
            grid.normalize(bad)
    with pytest.raises(grid.GridError, match="unknown preset"):
        grid.load("table3")


def test_balance_and_positions_round_trip():
    from shotsim.batching import balance, positions
    steps = [50, 10, 40, 5, 30]
    order, load = balance(steps, 2, 3, filler=len(steps), filler_steps=0)
    assert sorted(order.tolist()) == [0, 1, 2, 3, 4, 5]            # one filler place
    loads = [sum(steps[i] for i in order[k * 3:(k + 1) * 3] if i < len(steps)) for k in range(2)]
    assert max(loads) == load and load == 70                      # 50+10+5+filler | 40+30
    pos = positions(order, len(steps))
    assert [order[p] for p in pos] == list(range(len(steps)))
    assert positions(np.array([2, 0, 0, 1, 3]), 3).tolist() == [1, 3, 0]
