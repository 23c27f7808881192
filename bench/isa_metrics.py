"""The metrics of one fixed set under each x86-64 code generation: XLA_FLAGS=--xla_cpu_max_isa=SSE4_2, AVX, AVX2,
the native ISA, and the native ISA at LLVM optimisation level 0 (what the test suite compiles with), each in its
own process; and, for the other things that depend on the machine, the native ISA on one core (XLA's thread
pool) and on 2 XLA host devices (a batch sharded, the lining's chunks round-robin). Float32 results differ from one code generation to another in the last bits (vector width, FMA
contraction, reduction order); the section and lining metrics must follow the heightmap continuously, not jump.

    python bench/isa_metrics.py [--params FILE.json] [--scene FILE.npz] [--sample N] [--check 1e-4] [--json]

The set (default: the best Table 1 row by the lining goal, straight-circles v 0.45 m/s, r 0.1 m, λ 6 /m, on the
built-in default tunnel) is simulated in each child (`Simulator.run`), its lining taken as `shotsim simulate`
takes it (`shotsim.lining.section_lining`, the increment chosen for the default goal). Prints per code generation
the heightmap's largest difference from the native one (relative to its max), coverage_2_3, nstd, mean_cm,
section_width_m and the lining columns, and for contrast coverage_2_3 and section_width_m by the former
definition (section bounds and coverage from h > 0, hard part ends: `old_section_metrics`, float64 on the same
float32 heightmap). Ends with the largest spread of each metric over the code generations (absolute, relative
for values above 1: the *_cm metrics). --sample N: N Table 1 sets too (seed 0, one batch, `Simulator.run_many`):
how many of them have a section metric that spreads by more than 1e-4, by either definition. --check TOL:
exit 1 when a metric of the fixed set (every section metric, every lining column) or of the sample spreads by
more than TOL.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BEST_TABLE1 = {"path": "straight-circles", "speed": 0.45, "radius": 0.1, "frequency": 6.0}
BUILDS = (("SSE4_2", "--xla_cpu_max_isa=SSE4_2"), ("AVX", "--xla_cpu_max_isa=AVX"), ("AVX2", "--xla_cpu_max_isa=AVX2"),
          ("native", ""), ("native, LLVM level 0", "--xla_backend_optimization_level=0"),
          ("native, one core", "ONE_CORE"), ("native, 2 host devices", "--xla_force_host_platform_device_count=2"))
SECTION_KEYS = ("coverage_2_3", "coverage_1_3", "coverage", "nstd", "nstd_2_3", "mean_cm", "mean_cm_2_3", "max_cm",
                "section_width_m", "section_y_lo_m", "section_y_hi_m")
SAMPLE_KEYS = ("coverage_2_3", "coverage_1_3", "coverage", "nstd", "nstd_2_3", "mean_cm_1_3", "section_width_m")
LINING_KEYS = ("increment_m", "mean_cm", "std_cm", "nstd", "max_cm", "coverage", "advance_m_per_min")

CHILD = r"""
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from _common import load_bench_scene
from isa_metrics import SAMPLE_KEYS, old_section_metrics
from shotsim import Simulator, Trajectory
from shotsim.lining import section_lining
sim = Simulator(load_bench_scene(sys.argv[2] or None))
traj = Trajectory(**json.loads(sys.argv[3])).validate()
out = sim.run(traj)
h = np.asarray(out.heightmap)
m = {k: float(v) for k, v in out.metrics.items()}
lin = section_lining(sim, traj, h, m["projection_time_s"])
old = old_section_metrics(h.astype(np.float64), np.asarray(sim.dev.face_y, np.float64),
                          np.asarray(sim.dev.face_z, np.float64), float(sim.scene.ground_z))
np.save(sys.argv[4], h)
doc = {"section": m, "lining": {k: lin[k] for k in lin if k != "increments"}, "old": old}
if int(sys.argv[5]):
    from sweeps.grid import load, trajectories
    sets = trajectories(load("table1"))          # as bench/kernel.py's table1_sample (seed 0)
    batch = sim.run_many([sets[i] for i in np.random.default_rng(0).choice(len(sets), size=int(sys.argv[5]),
                                                                         replace=False)])
    y, z = np.asarray(sim.dev.face_y, np.float64), np.asarray(sim.dev.face_z, np.float64)
    doc["sample"] = {k: np.asarray(batch.metrics[k], np.float64).tolist() for k in SAMPLE_KEYS}
    olds = [old_section_metrics(np.asarray(hb, np.float64), y, z, float(sim.scene.ground_z)) for hb in batch.heightmaps]
    doc["sample_old"] = {k: [o[k] for o in olds] for k in olds[0]}
print(json.dumps(doc))
"""


def old_section_metrics(h, face_y, face_z, ground_z) -> dict:
    """coverage_2_3 and section_width_m by the definition before the floor (numpy float64): bounds = extreme y
    of the faces with h > 0, hard part ends (+1e-6 m), coverage = share of the part's faces with h > 0."""
    import numpy as np

    got = h > 0
    if not got.any():
        return {"coverage_2_3": float("nan"), "section_width_m": float("nan")}
    lo, hi = float(face_y[got].min()), float(face_y[got].max())
    mid, width = 0.5 * (lo + hi), hi - lo
    part = (face_z > ground_z + 0.01) & (np.abs(face_y - mid) <= width / 3 + 1e-6)
    return {"coverage_2_3": float(np.mean(h[part] > 0)), "section_width_m": width}


def spread_of(values) -> float:
    """max - min of a metric over the builds, relative to its size where that is above 1 (NaN if one is None)."""
    if any(v is None for v in values):
        return float("nan")
    return (max(values) - min(values)) / max(1.0, max(abs(v) for v in values))


def run_build(flags: str, scene: str | None, params: dict, sample: int, tmp: str) -> tuple[dict, str]:
    """One child process under XLA_FLAGS=flags (one host device): its JSON result and its heightmap file."""
    h_file = os.path.join(tmp, f"h{abs(hash(flags))}.npy")
    one_core = flags == "ONE_CORE"           # XLA sizes its thread pool from the CPUs the process may use
    env = {**os.environ, "XLA_FLAGS": "" if one_core else flags}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)          # every child compiles its own code: no shared cache
    pin = (lambda: os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})) if one_core else None
    p = subprocess.run([sys.executable, "-c", CHILD, os.path.join(ROOT, "bench"), scene or "", json.dumps(params),
                        h_file, str(sample)], env=env, cwd=ROOT, capture_output=True, text=True, preexec_fn=pin)
    if p.returncode:
        raise SystemExit(f"XLA_FLAGS={flags!r}: the child failed ({p.returncode}):\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1]), h_file


def main() -> int:
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", help="a JSON file of Trajectory fields (default: the best Table 1 row)")
    ap.add_argument("--scene", help="scene .npz (default: the built-in default tunnel)")
    ap.add_argument("--sample", type=int, default=0, help="also this many Table 1 sets (seed 0), one batch")
    ap.add_argument("--check", type=float, help="exit 1 when a metric spreads by more than this over the builds")
    ap.add_argument("--json", action="store_true", help="print the results as one JSON object instead")
    a = ap.parse_args()
    params = BEST_TABLE1
    if a.params:
        with open(a.params) as fh:
            doc = json.load(fh)
        params = doc.get("params", doc)
    results, maps = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, flags in BUILDS:
            results[name], f = run_build(flags, a.scene, params, a.sample, tmp)
            maps[name] = np.load(f).astype(np.float64)
    ref = maps["native"]
    for name in results:
        results[name]["heightmap_max_diff_rel"] = float(np.abs(maps[name] - ref).max() / ref.max())
    spread = {}
    for group, keys in (("section", SECTION_KEYS), ("lining", LINING_KEYS), ("old", ("coverage_2_3", "section_width_m"))):
        for k in keys:
            spread[f"{group}.{k}"] = spread_of([results[n][group][k] for n in results])
    jumps = {}
    if a.sample:
        for group in ("sample", "sample_old"):
            per_set = [max(spread_of([results[n][group][k][i] for n in results]) for k in results["native"][group])
                       for i in range(a.sample)]
            jumps[group] = {"sets_above_1e-4": int(sum(v > 1e-4 for v in per_set)), "largest": max(per_set)}
    if a.json:
        print(json.dumps({"params": params, "builds": results, "spread": spread, "sample": jumps}))
    else:
        print(f"set {params}")
        head = (f"{'build':22s} {'dh/max':>8s} {'cov_2_3':>8s} {'nstd':>8s} {'mean_cm':>8s} {'width_m':>8s} | lining "
                f"{'dy_m':>5s} {'mean_cm':>8s} {'nstd':>8s} {'cov':>8s} {'max_cm':>8s} | h>0: {'cov_2_3':>8s} {'width_m':>8s}")
        print(head)
        for n, r in results.items():
            s, ln, o = r["section"], r["lining"], r["old"]
            print(f"{n:22s} {r['heightmap_max_diff_rel']:8.1e} {s['coverage_2_3']:8.5f} {s['nstd']:8.5f} {s['mean_cm']:8.5f} "
                  f"{s['section_width_m']:8.5f} |        {ln['increment_m']:5.2f} {ln['mean_cm']:8.5f} {ln['nstd']:8.5f} "
                  f"{ln['coverage']:8.5f} {ln['max_cm']:8.5f} |       {o['coverage_2_3']:8.5f} {o['section_width_m']:8.5f}")
        print("largest spread over the builds: " + ", ".join(f"{k} {v:.2e}" for k, v in spread.items()))
        for group, name in (("sample", "continuous metrics"), ("sample_old", "h > 0 metrics")):
            if group in jumps:
                print(f"{a.sample} Table 1 sets, {name}: {jumps[group]['sets_above_1e-4']} spread by more than 1e-4 "
                      f"(largest {jumps[group]['largest']:.2e})")
    if a.check is not None:
        bad = {k: v for k, v in spread.items() if not k.startswith("old.") and not v <= a.check}
        if "sample" in jumps and not jumps["sample"]["largest"] <= a.check:
            bad["sample"] = jumps["sample"]["largest"]
        if bad:
            print(f"isa_metrics: spread above {a.check:g}: " + ", ".join(f"{k} {v:.2e}" for k, v in bad.items()),
                  file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
