"""Grid sweeps: rows equal single simulations, kill-and-resume, sharding over forced CPU devices."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from shotsim import Simulator
from shotsim.batching import plan_batches
from sweeps import dataset, engine, grid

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


def test_sweep_rows_equal_single_simulations(coarse_scene, tmp_path):
    sim = Simulator(coarse_scene)
    defn = grid.normalize(SMALL)
    s = engine.run_grid(sim, defn, str(tmp_path / "sw"), batch_size=4)
    assert (s.total, s.computed, s.skipped) == (8, 8, 0)
    rows = _rows(str(tmp_path / "sw"))
    assert len(rows) == 8
    model = sim.layout.model.as_dict()
    for t in grid.trajectories(defn)[::3]:
        out = sim.run(t)
        row = rows[dataset.run_id(t, coarse_scene.mesh_sha256, model)]
        assert row["steps"] == int(out.n_steps)
        for name in dataset.METRIC_COLUMNS + ("projection_time_s", "section_width_m"):
            assert row[name] == pytest.approx(float(out.metrics[name]), rel=1e-5, abs=1e-6), name
        assert row["section_y_lo_m"] == pytest.approx(float(out.metrics["section_y_lo_m"]), abs=1e-6)
    # the same sweep again: nothing to do
    s2 = engine.run_grid(sim, defn, str(tmp_path / "sw"))
    assert (s2.computed, s2.skipped) == (0, 8)
    # a different definition in the same directory is refused
    with pytest.raises(dataset.SweepDirError, match="different sweep"):
        engine.run_grid(sim, grid.normalize({**SMALL, "fixed": {"duty": 0.5}}), str(tmp_path / "sw"))


def test_kill_and_resume(tmp_path):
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
    again = _child(defn, out, 2)
    stdout, stderr = again.communicate(timeout=300)
    assert again.returncode == 0, stderr[-2000:]
    summary = [l for l in stdout.splitlines() if l.startswith("summary")][0].split()
    assert summary[1:] == [str(n_sets), str(done_before), str(n_sets - done_before)]
    ids = dataset.read_metrics(out).column("run_id").to_pylist()
    assert len(ids) == n_sets and len(set(ids)) == n_sets
    assert not [n for n in os.listdir(metrics_dir) if not n.endswith(".parquet")]   # no stray partial shards


def test_two_forced_cpu_devices_equal_one(tmp_path):
    results = {}
    for n_dev in (1, 2):
        out = str(tmp_path / f"d{n_dev}")
        p = _child(SMALL, out, 8, {"XLA_FLAGS": f"--xla_force_host_platform_device_count={n_dev}"})
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
        results[n_dev] = _rows(out)
        kinds = {r["device_kind"] for r in results[n_dev].values()}
        assert kinds == {f"cpu:cpu x{n_dev}"}
    assert results[1].keys() == results[2].keys()
    for rid, a in results[1].items():
        b = results[2][rid]
        assert a["steps"] == b["steps"]
        for name in ("mean_cm", "nstd", "coverage", "nstd_1_3", "max_cm_2_3"):
            assert b[name] == pytest.approx(a[name], rel=1e-5, abs=1e-7), name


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
