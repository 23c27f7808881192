"""How much excess above the design line any speed schedule could remove (issue 29 item 2; docs/lining.md "Per-section
schedules and the design line"): an upper bound from the best uniform run's own layer.

    python bench/design_line_bound.py [--speed 0.46] [--off-factor 0] [--share 0.035] [--json OUT.json]

The run of sections as `shotsim sweep sections` evaluates it (sweeps.section_schedule: 6 sections every 0.6 m,
the default tunnel and trajectory, the design line czech-single-160 with D = 5 cm, t_min 4 cm, the judged
window), at one uniform speed (default: the best uniform plan with pump sync, 0.46 m/s at f = 0, BENCHMARKS.md).
The residual r_f = h_f - t_f (layer minus target) over the judged faces is binned on the unrolled wall (arc s
by y, planner.layer_cells' chart); an oracle schedule that follows the target exactly at a bin's resolution
removes every bin's area-weighted mean residual and keeps the rest (the scatter inside a bin). Each row: the
share of the residual's variance the bin means explain, and the excess volume above target of the residual
with and without the bin means, each shifted to the same share of faces below target (`--share`): the excess a
layer with that scatter must carry to leave no more than that share below. A speed schedule acts along each
section's path (knots in sigma, at most 64) and per section (0.6 m apart), so no schedule reaches below the
row of its resolution.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import _common  # noqa: F401  (runtime settings before jax)
import numpy as np

BINS_M = ((1.0, 1.8), (0.5, 0.6), (0.3, 0.6), (0.2, 0.6), (0.2, 0.3), (0.1, 0.1))   # (arc, y) m


def excess_at_share(r, w, share: float) -> float:
    """m^3: the excess above target of residuals r (n,) m over areas w (n,) m^2, all shifted by one constant so
    that the area share below target is `share`."""
    order = np.argsort(r)
    cum = np.cumsum(w[order]) / w.sum()
    shift = -r[order][min(np.searchsorted(cum, share), len(r) - 1)]
    return float(np.sum(w * np.maximum(r + shift, 0.0)))


def bin_means(r, w, s, y, ds: float, dy: float) -> np.ndarray:
    """(n,) the area-weighted mean of r over each face's (ds x dy) bin of the chart coordinates s, y (m)."""
    i = np.floor((s - s.min()) / ds).astype(np.int64)
    j = np.floor((y - y.min()) / dy).astype(np.int64)
    _, inv = np.unique(i * (j.max() + 1) + j, return_inverse=True)
    return (np.bincount(inv, w * r) / np.bincount(inv, w))[inv]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=0.46)
    ap.add_argument("--off-factor", type=float, default=0.0)
    ap.add_argument("--share", type=float, default=0.035)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)

    from planner.layer_cells import face_chart
    from shotsim import Simulator, Trajectory
    from shotsim.device import to_sorted_order
    from sweeps.section_schedule import SectionsOptions, exact_run, run_targets, section_trajectories

    t0 = time.perf_counter()
    sim = Simulator(_common.load_bench_scene(None))
    o = SectionsOptions(uniform_off_factor=a.off_factor)
    base = dataclasses.replace(Trajectory(), speed_knots=(), off_speed_factor=a.off_factor, speed=a.speed)
    tg = run_targets(sim, base, o)
    m = exact_run(sim, section_trajectories(base, tg["y0s"]), tg)
    ch = face_chart(sim.scene.face_centroids, sim.scene.axis_xz)
    sel = tg["weight_m2"] > 0
    r, w = (m["h"] - tg["target_m"])[sel], tg["weight_m2"][sel]
    s = np.asarray(to_sorted_order(sim.dev, ch.s), np.float64)[sel]
    y = np.asarray(to_sorted_order(sim.dev, ch.y), np.float64)[sel]
    var = np.average((r - np.average(r, weights=w)) ** 2, weights=w)
    rows = []
    for ds, dy in BINS_M:
        b = bin_means(r, w, s, y, ds, dy)
        rows.append({"bin_arc_m": ds, "bin_y_m": dy,
                     "explained_variance": float(1.0 - np.average((r - b) ** 2, weights=w) / var),
                     "excess_m3": excess_at_share(r, w, a.share), "excess_bin_means_removed_m3": excess_at_share(r - b, w, a.share)})
        x = rows[-1]
        print(f"bins {ds:.1f} x {dy:.1f} m: explained variance {100 * x['explained_variance']:.1f} %, excess at "
              f"{100 * a.share:.1f} % below: {x['excess_m3']:.3f} m3 as is, {x['excess_bin_means_removed_m3']:.3f} m3 "
              f"with the bin means removed ({100 * (1 - x['excess_bin_means_removed_m3'] / x['excess_m3']):.1f} % less)",
              flush=True)
    out = {"device": _common.describe_devices(), "speed_mps": a.speed, "off_speed_factor": a.off_factor,
           "share": a.share, "run": {k: m[k] for k in ("excess_m3", "below_share", "mean_cm", "mean_target_cm")},
           "window_m2": float(w.sum()), "rows": rows, "wall_s": time.perf_counter() - t0}
    _common.emit_json(out, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
