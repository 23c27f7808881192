"""The Ray backend (sweeps.ray_backend): the same dataset as the local engine, on a local Ray instance."""
import os

import numpy as np
import pytest

from shotsim import Simulator
from shotsim.batching import padded
from sweeps import dataset, engine, grid

ray = pytest.importorskip("ray")
from sweeps import ray_backend  # noqa: E402

SMALL = {"path": "straight-circles", "vary": {"speed": [0.4, 0.5], "radius": [0.2, 0.3], "frequency": [2, 4]}}
KW = dict(batch_size=4, step_budget=2048)        # small static shapes: a fast compile
COMPARED = ("nstd", "mean_cm", "coverage_1_3", "steps")


@pytest.fixture(scope="module")
def ray_local():
    """A local Ray instance with 2 CPUs for this module, shut down afterwards whatever happens."""
    if ray.is_initialized():
        ray.shutdown()
    # address="local": our own instance, never another Ray running on this host
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="warning")
    try:
        yield ray
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def sim(coarse_scene):
    return Simulator(coarse_scene)


def _table(out_dir):
    rows = dataset.read_metrics(out_dir).to_pylist()
    ids = [r["run_id"] for r in rows]
    assert len(ids) == len(set(ids)), f"{out_dir}: duplicated run_ids"
    return {r["run_id"]: r for r in rows}


def _assert_same(a, b):
    assert set(a) == set(b)
    for rid in a:
        for name in COMPARED:
            np.testing.assert_allclose(b[rid][name], a[rid][name], rtol=1e-5, atol=1e-9, err_msg=f"{rid} {name}")


def test_ray_backend_matches_local(ray_local, sim, tmp_path):
    defn = grid.normalize(SMALL)
    local_dir, ray_dir = str(tmp_path / "local"), str(tmp_path / "ray")
    s_local = engine.run_grid(sim, defn, local_dir, **KW)
    assert s_local.computed == 8

    calls = []
    with ray_backend.make_runner(None, sim=sim) as runner:
        s_ray = engine.run_grid(sim, defn, ray_dir, runner=runner, on_batch=lambda *a: calls.append(a), **KW)
        assert (s_ray.total, s_ray.computed, s_ray.skipped) == (8, 8, 0)
        assert s_ray.steps == s_local.steps
        # one progress call per chunk, chunks of the 2 workers, every set once
        assert len(runner.last_plan) == len(calls) > 2
        assert sorted(i for c in runner.last_plan for i in c) == list(range(8))
        assert sum(c[0] for c in calls) == 8 and sum(c[1] for c in calls) == s_local.steps
        assert os.path.exists(os.path.join(ray_dir, ray_backend.SCENE_FILE))
        a, b = _table(local_dir), _table(ray_dir)
        _assert_same(a, b)
        assert {r["device_kind"].split(":")[0] for r in b.values()} == {"cpu"}

        # the same sweep again: nothing to compute, the runner is not even called
        s2 = engine.run_grid(sim, defn, ray_dir, runner=runner, **KW)
        assert (s2.computed, s2.skipped) == (0, 8)

        # lose some shards (a killed sweep): the rerun computes only those, on the same (warm) workers
        shards = sorted(os.listdir(os.path.join(ray_dir, "metrics")))
        lost = set()
        for n in shards[:2]:
            lost |= {r["run_id"] for r in dataset.read_metrics(ray_dir).to_pylist() if r["batch_id"] == n[5:-8]}
            os.unlink(os.path.join(ray_dir, "metrics", n))
        s3 = engine.run_grid(sim, defn, ray_dir, runner=runner, **KW)
        assert (s3.computed, s3.skipped) == (len(lost), 8 - len(lost))
        _assert_same(a, _table(ray_dir))
    assert ray.is_initialized()          # the test's instance: the runner did not start it, so left it up


def test_failed_chunk_names_the_chunk(ray_local, sim, tmp_path):
    defn = grid.normalize(SMALL)
    with ray_backend.make_runner(str(tmp_path / "nowhere" / "scene.npz")) as runner:
        with pytest.raises(ray_backend.ChunkError, match=r"chunk \d+/\d+ .*not found.*rerun the same sweep"):
            engine.run_grid(sim, defn, str(tmp_path / "sw"), runner=runner, **KW)
    assert dataset.read_metrics(str(tmp_path / "sw")).num_rows == 0


def test_worker_refuses_another_scene(sim, coarse_scene, tmp_path):
    """run_chunk (the worker body, in-process) checks the run_ids against its own scene and model."""
    out = str(tmp_path / "sw")
    os.makedirs(os.path.join(out, "metrics"))
    path = ray_backend.stage_scene(coarse_scene, out)
    assert path == os.path.join(os.path.abspath(out), "scene.npz")
    mtime = os.stat(path).st_mtime_ns
    assert ray_backend.stage_scene(coarse_scene, out) == path and os.stat(path).st_mtime_ns == mtime
    t = grid.trajectories(grid.normalize(SMALL))[0]
    with pytest.raises(ray_backend.ChunkError, match="run_ids differ"):
        ray_backend.run_chunk(path, None, [t.to_dict()], ["0123456789abcdef"], out,
                              prov={"mesh_sha256": "x"}, batch_size=4, step_budget=2048, keep_heightmaps=False)


def test_plan_chunks_balances_steps():
    trajs = grid.trajectories(grid.normalize({**SMALL, "vary": {**SMALL["vary"], "speed": [0.1, 0.2, 0.4]}}))
    est = [ray_backend.estimate_steps(t) for t in trajs]
    assert np.corrcoef(est, [1 / t.speed * (1 + 6.283 * t.radius * t.frequency) for t in trajs])[0, 1] > 0.99
    steps = [int(e * 3) for e in est]
    # a small grid: the chunks asked for, balanced within one set; the budget of the whole grid
    chunks, budget = ray_backend.plan_chunks(trajs, steps, n_chunks=6, step_budget=1 << 18, batch_size=128)
    assert sorted(i for c in chunks for i in c) == list(range(len(trajs))) and len(chunks) == 6
    loads = [sum(steps[i] for i in c) for c in chunks]
    assert budget == 1 << 18 and max(loads) - min(loads) <= max(steps)
    # a big grid for the budget: whole batches per chunk, the budget kept
    chunks, budget = ray_backend.plan_chunks(trajs, steps, n_chunks=2, step_budget=4096, batch_size=4)
    assert budget == max(4096, padded(max(steps)))        # as run_sets takes it for the whole grid
    assert sorted(i for c in chunks for i in c) == list(range(len(trajs)))
    loads = [sum(steps[i] for i in c) for c in chunks]
    k = -(-max(loads) // budget)                  # batches per chunk
    assert len(chunks) >= 2 and max(loads) - min(loads) <= max(steps) and max(map(len, chunks)) <= 4 * k
    # sets per chunk given: at most that many
    chunks, _ = ray_backend.plan_chunks(trajs, steps, n_chunks=6, step_budget=4096, batch_size=4, max_sets=5)
    assert len(chunks) == -(-len(trajs) // 5) and max(map(len, chunks)) <= 5
    # points_per_circle groups stay apart
    mixed = trajs[:4] + [t.__class__(**{**t.to_dict(), "points_per_circle": 8}) for t in trajs[4:8]]
    chunks, _ = ray_backend.plan_chunks(mixed, steps[:8], n_chunks=2, step_budget=1 << 18, batch_size=128)
    assert all(len({mixed[i].points_per_circle for i in c}) == 1 for c in chunks)
