"""Latency benchmark: `shotsim simulate` as a user runs it (a new process each time), cold and warm, against
`python -c "import jax"` timed in the same run, so that the ratio stays meaningful on a loaded machine.

    python bench/latency.py [--repeat 3] [--cold 1] [--keep DIR] [--source-each-run] [-- extra simulate flags]

Each run is `python -m shotsim_cli.main simulate -q --out DIR ...` (the console script's path: the persistent
compilation and executable caches on) with SHOTSIM_CACHE a fresh folder that holds only the default scene
(copied from the user's cache, built there first if needed), so "cold" compiles everything and "warm" is the
second, third, ... run on the same shapes (shotsim's bytecode written by the first and reused after, as an
installed copy has it; --source-each-run keeps PYTHONDONTWRITEBYTECODE). Prints one table (median, min, max
of wall and of the child's user + system CPU seconds, each over its runs) and ends with
`warm_wall_s=<median> cold_wall_s=<median> import_jax_s=<median> warm_over_import=<ratio>`.
"""
from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def timed(cmd: list[str], env: dict) -> tuple[float, float]:
    """(wall s, child user + system CPU s) of one subprocess; raises on a non-zero exit."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def fresh_cache(folder: str) -> None:
    """folder: an empty SHOTSIM_CACHE with only the default scene's files (no compiled code)."""
    from planner.scene_build import default_mesh_path, default_scene_path

    if os.path.isdir(folder):
        shutil.rmtree(folder)
    os.makedirs(folder)
    for path in (default_scene_path(), default_mesh_path()):
        shutil.copy2(path, os.path.join(folder, os.path.basename(path)))


def row(name: str, runs: list[tuple[float, float]]) -> str:
    walls, cpus = [r[0] for r in runs], [r[1] for r in runs]
    return (f"| {name} | {len(runs)} | {statistics.median(walls):.2f} | {min(walls):.2f} | {max(walls):.2f} "
            f"| {statistics.median(cpus):.2f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="warm runs and `import jax` runs (median of these)")
    ap.add_argument("--cold", type=int, default=1, help="cold runs (each on a fresh cache folder)")
    ap.add_argument("--keep", help="the cache folder to use (default: a temporary one, removed)")
    ap.add_argument("--source-each-run", action="store_true",
                    help="keep PYTHONDONTWRITEBYTECODE if set (shotsim's modules compiled from source in every run)")
    ap.add_argument("extra", nargs="*", help="more `shotsim simulate` flags (after --)")
    a = ap.parse_args(argv)
    sys.path.insert(0, ROOT)
    tmp = tempfile.mkdtemp(prefix="shotsim-latency-")
    cache, out = a.keep or os.path.join(tmp, "cache"), os.path.join(tmp, "out")
    # PYTHONDONTWRITEBYTECODE dropped: every run after the first imports shotsim's compiled bytecode, as an
    # installed copy does (jax's own, imported by the baseline, is compiled at install); --source-each-run keeps it
    drop = {"SHOTSIM_NO_COMPILE_CACHE"} | (set() if a.source_each_run else {"PYTHONDONTWRITEBYTECODE"})
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_") and k not in drop}
    env.update(SHOTSIM_CACHE=cache, PYTHONPATH=ROOT + os.pathsep + env.get("PYTHONPATH", ""))
    sim = [sys.executable, "-m", "shotsim_cli.main", "simulate", "-q", "--out", out] + a.extra
    try:
        base = [timed([sys.executable, "-c", "import jax"], env) for _ in range(a.repeat)]
        cold = []
        for _ in range(max(a.cold, 1)):
            fresh_cache(cache)
            cold.append(timed(sim, env))
        warm = [timed(sim, env) for _ in range(a.repeat)]
        base += [timed([sys.executable, "-c", "import jax"], env) for _ in range(a.repeat)]   # before and after
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; simulate flags: {a.extra or 'defaults'}; "
          f"bytecode {'never written' if 'PYTHONDONTWRITEBYTECODE' in env else 'written and reused'}")
    print("| run | n | wall median s | min | max | CPU median s |\n|---|---:|---:|---:|---:|---:|")
    print(row("`python -c \"import jax\"` (baseline)", base))
    print(row("`shotsim simulate`, cold (empty caches)", cold))
    print(row("`shotsim simulate`, warm (same shapes again)", warm))
    w, c, j = (statistics.median(r[0] for r in runs) for runs in (warm, cold, base))
    print(f"warm_wall_s={w:.2f} cold_wall_s={c:.2f} import_jax_s={j:.2f} warm_over_import={w / j:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
