"""Per-section schedules against the design line (sweeps.section_schedule) on the default tunnel: the best
uniform-speed run of sections and the per-section schedule, with the share of judged faces below target and the
excess volume above it, and the schedule's robot limits. Writes OUT/sections.json and prints the summary.

    python bench/section_schedule.py [--out DIR] [--steps 16] [--limits robot] [--limits-quantile 0.1]
        [--pump-sync] [--uniform-off-factor 1] [--w-deficit 0] [--w-below 0] [--w-share 1000] [--sections 6] [--knots 8]
"""
from __future__ import annotations

import _common  # noqa: F401  (runtime settings before jax)

import argparse
import json
import os
import time


def main() -> None:
    from results.export import write_json
    from shotsim import Simulator, Trajectory
    from sweeps.section_schedule import SectionsOptions, run_section_schedule

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="bench_out/section_schedule")
    ap.add_argument("--steps", type=int, default=16)
    ap.add_argument("--limits", default="robot")
    ap.add_argument("--sections", type=int, default=6)
    ap.add_argument("--knots", type=int, default=8)
    ap.add_argument("--limits-quantile", type=float, default=SectionsOptions.limits_quantile)
    ap.add_argument("--pump-sync", action="store_true")
    ap.add_argument("--uniform-off-factor", type=float, default=1.0)
    ap.add_argument("--w-deficit", type=float, default=SectionsOptions.w_deficit)
    ap.add_argument("--w-below", type=float, default=SectionsOptions.w_below)
    ap.add_argument("--w-share", type=float, default=SectionsOptions.w_share)
    ap.add_argument("--learning-rate", type=float, default=SectionsOptions.learning_rate)
    ap.add_argument("--uniform-speeds", default="0.15,0.18,0.2,0.22,0.25,0.28,0.32,0.36")
    a = ap.parse_args()
    t0 = time.time()
    sim = Simulator(_common.load_bench_scene(None))
    o = SectionsOptions(sections=a.sections, knots=a.knots, steps=a.steps, limits=a.limits,
                        learning_rate=a.learning_rate, uniform_speeds=a.uniform_speeds,
                        limits_quantile=a.limits_quantile, pump_sync=a.pump_sync,
                        uniform_off_factor=a.uniform_off_factor, w_deficit=a.w_deficit, w_below=a.w_below,
                        w_share=a.w_share)
    r = run_section_schedule(sim, Trajectory(), o, say=lambda s: print(f"[{time.time() - t0:7.1f} s] {s}", flush=True))
    os.makedirs(a.out, exist_ok=True)
    doc = {k: v for k, v in r.items() if not k.startswith("_")}
    doc["wall_s"] = time.time() - t0
    write_json(os.path.join(a.out, "sections.json"), doc)
    u, s = r["best_uniform"], r["schedule"]
    print(json.dumps({"uniform": {k: u[k] for k in ("speed_mps", "below_share", "excess_m3", "mean_cm")},
                      "schedule": {k: s[k] for k in ("below_share", "excess_m3", "mean_cm", "scale")},
                      "excess_reduction": r["excess_reduction"], "wall_s": doc["wall_s"]}, indent=1))


if __name__ == "__main__":
    main()
