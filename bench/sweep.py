"""Grid sweep benchmark: the report's Table 1 (1000 straight-circles sets) on the default tunnel, end to
end (sizing, compilation, simulation, Parquet shards), against the same sets one at a time through the
single-set kernel (timed on a sample with its compilation excluded, extrapolated by real steps).

    python bench/sweep.py [--scene scene.npz] [--preset table1] [--sample 12] [--no-lining] [--compare]

Ends with `sets=<n> wall_s=<s> steps_per_s=<n> ratio_vs_one_at_a_time=<x>`. --no-lining: the same sweep
without the lining columns (NaN there; the baseline of their cost). --compare: both, each in a fresh process
(each pays its own compilation), one after the other, ending with `lining_wall_s=.. no_lining_wall_s=..
ratio=..`. Runs unchanged on a GPU node (needs jax, numpy, pyarrow and a scene file).
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time

from _common import describe_devices, force_host_devices, load_bench_scene

force_host_devices()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from shotsim import Simulator  # noqa: E402
from sweeps import dataset, engine, grid  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", help="scene .npz (default: the built-in default tunnel)")
    ap.add_argument("--preset", default="table1", choices=sorted(grid.PRESETS))
    ap.add_argument("--grid", help="a grid TOML file instead of the preset (bench/gpu.sh's quick check)")
    ap.add_argument("--sample", type=int, default=12, help="sets timed one at a time")
    ap.add_argument("--batch", type=int, default=engine.BATCH_SIZE)
    ap.add_argument("--keep", help="keep the dataset in this directory (default: a temporary one)")
    ap.add_argument("--no-lining", action="store_true", help="the baseline: no lining columns (NaN)")
    ap.add_argument("--compare", action="store_true", help="run with and without the lining, fresh processes")
    ap.add_argument("--repeats", type=int, default=1, help="--compare: alternate this many times (best of)")
    args = ap.parse_args(argv)
    if args.compare:
        return compare(args)

    scene = load_bench_scene(args.scene)
    print(f"device: {describe_devices()}")
    print(f"scene: {scene.name}  faces {scene.n_faces}")
    sim = Simulator(scene)
    defn = grid.load(grid_file=args.grid) if args.grid else grid.load(args.preset)
    out = args.keep or tempfile.mkdtemp(prefix="shotsim-bench-")
    batches = []
    t0 = time.perf_counter()
    summary = engine.run_grid(sim, defn, out, batch_size=args.batch, lining=not args.no_lining,
                              on_batch=lambda n, s, w: batches.append((n, s, w)))
    wall = time.perf_counter() - t0
    rows = dataset.read_metrics(out)
    assert rows.num_rows == summary.total, (rows.num_rows, summary.total)
    steps = int(np.sum(rows.column("steps").to_numpy()))

    print(f"lining={'off' if args.no_lining else 'on'} wall_s={wall:.1f}")
    if args.sample <= 0:
        if not args.keep:
            shutil.rmtree(out, ignore_errors=True)
        return 0
    # one at a time: a sample, each compiled first (same shapes) and then timed
    trajs = grid.trajectories(defn)
    pick = np.random.default_rng(0).choice(len(trajs), size=min(args.sample, len(trajs)), replace=False)
    one_steps, one_s = 0, 0.0
    for i in pick:
        sh = sim.shapes(trajs[i])
        jax.block_until_ready(sim.run(trajs[i], sh).heightmap)
        t1 = time.perf_counter()
        out1 = jax.block_until_ready(sim.run(trajs[i], sh))
        one_s += time.perf_counter() - t1
        one_steps += int(out1.n_steps)
    one_rate = one_steps / one_s
    one_wall = steps / one_rate

    print(f"\n{'batch':>6}{'sets':>7}{'steps':>10}{'wall s':>9}{'steps/s':>11}")
    for k, (n, s, w) in enumerate(batches):
        print(f"{k:>6}{n:>7}{s:>10}{w:>9.2f}{s / w:>11.0f}")
    print(f"\n{args.preset}: {summary.total} sets, {steps} real steps, {wall:.1f} s end to end "
          f"({summary.total / wall:.1f} sets/s, {steps / wall:.0f} steps/s, first compilation included)")
    print(f"one at a time (single-set kernel, compiled, sample of {len(pick)}): {one_rate:.0f} steps/s "
          f"-> {one_wall:.1f} s for the grid")
    print(f"sets={summary.total} wall_s={wall:.1f} steps_per_s={steps / wall:.0f} "
          f"ratio_vs_one_at_a_time={one_wall / wall:.2f}")
    if not args.keep:
        shutil.rmtree(out, ignore_errors=True)
    return 0


def compare(args) -> int:
    """The lining's cost: the sweep without and with the lining columns, each in a fresh process (its own
    compilation included), alternating `--repeats` times (baseline first). Wall time and the processes'
    CPU time (user + sys: less sensitive to other jobs on a shared machine), the best of the repeats each."""
    import os
    import re
    import resource
    import subprocess
    import sys

    walls, cpus = {"lining": [], "--no-lining": []}, {"lining": [], "--no-lining": []}
    for _ in range(args.repeats):
        for mode in ("--no-lining", None):
            cmd = [sys.executable, os.path.abspath(__file__), "--preset", args.preset, "--batch", str(args.batch),
                   "--sample", "0"] + (["--scene", args.scene] if args.scene else []) + ([mode] if mode else [])
            if args.keep and mode is None and not walls["lining"]:
                cmd += ["--keep", args.keep]
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            r = subprocess.run(cmd, capture_output=True, text=True, check=True)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            key = mode or "lining"
            walls[key].append(float(re.search(r"wall_s=([\d.]+)", r.stdout.splitlines()[-1]).group(1)))
            cpus[key].append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
            print(f"{key:12} sweep wall {walls[key][-1]:.1f} s, process CPU {cpus[key][-1]:.1f} s", flush=True)
    a, b = min(walls["lining"]), min(walls["--no-lining"])
    ca, cb = min(cpus["lining"]), min(cpus["--no-lining"])
    print(f"lining_wall_s={a:.1f} no_lining_wall_s={b:.1f} ratio={a / b:.3f} lining_cpu_s={ca:.1f} "
          f"no_lining_cpu_s={cb:.1f} cpu_ratio={ca / cb:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
