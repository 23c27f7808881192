"""Concrete per metre that meets a requirement (docs/concrete.md), on a sweep dataset of the default tunnel:

  (a) the lining-nstd best row (the report's goal), scaled in speed until it meets the requirement;
  (b) the least-concrete row of the same sweep, each row scaled in speed likewise (rows that already pass are
      taken as they are);
  (c) a least-concrete end point (a `sweep grad|schedule --objective concrete` dataset), scaled in speed like (a).

The layer of a constant-speed set scales as 1 / speed (the deposit is linear in the volume sprayed per metre of
path), so a row meets the requirement at speed v / k with k = max over its rules of bound / value
(sweeps.grad.speed_scale, which also starts a least-concrete schedule), and pumps k times its concrete per
metre. Every scaled winner is re-simulated at v / k with the row's increment and checked
(its exact lining mean and minimum, shotsim.lining; k raised by 1 % until it passes). Prints one line per case
and the saving of (c) against (a).

    python bench/concrete.py --sweep DIR [--ends DIR] [--require bane-nor]
"""
from __future__ import annotations

import _common  # noqa: F401  (runtime settings before jax)

import argparse
import dataclasses
import json

import numpy as np


def check_scaled(sim, row: dict, k: float, goal, tries: int = 20) -> dict:
    """Re-simulate the row at speed / k, its lining at the row's increment: {k, speed, mean_cm, min_cm,
    concrete_m3_per_m}; k raised by 1 % until the exact lining meets goal (at most 20 times; then {run_id, k,
    mean_cm, min_cm, why} without concrete_m3_per_m)."""
    from results.analysis import trajectory_of
    from shotsim.lining import section_lining
    from shotsim.ledger import planned_ledger

    base = trajectory_of(row)
    inc = float(row["increment_m"])
    for _ in range(tries):
        t = dataclasses.replace(base, speed=base.speed / k)
        out = sim.run(t)
        lin = section_lining(sim, t, out.heightmap, float(out.metrics["projection_time_s"]), increment=inc)
        ok = all(r.holds([lin[{"mean_cm": "mean_cm", "min_cm": "min_cm"}[r.metric]]])[0] for r in goal.rules)
        if ok:
            led = planned_ledger(sim, t, out)
            return {"run_id": row["run_id"], "k": k, "speed": t.speed, "increment_m": inc, "mean_cm": lin["mean_cm"],
                    "min_cm": lin["min_cm"], "concrete_m3_per_m": led.pumped_m3 / inc,
                    "in_place_m3_per_m": led.in_place_m3 / inc}
        k *= 1.01
    return {"run_id": row["run_id"], "k": k, "increment_m": inc, "mean_cm": lin["mean_cm"], "min_cm": lin["min_cm"],
            "why": f"no scale up to {k:.3f} meets it (lining mean {lin['mean_cm']:.2f} cm, min {lin['min_cm']:.2f} cm)"}


def cases(sim, table, req) -> dict:
    """(a) and (b) for requirement req (rules judged on the rows' lining columns): each a check_scaled dict, or
    {run_id, k: inf, why} when no speed meets it (a rule on a face the path never reaches)."""
    import numpy as np

    from results import analysis
    from shotsim import Goal

    from sweeps.grad import speed_scale

    judged = dataclasses.replace(req, rules=tuple(dataclasses.replace(r, judged="part") for r in req.rules))
    rows = table.to_pylist()
    best = analysis.select(table, Goal())                       # (a): the report's goal, least lining nstd
    ks = speed_scale(table, judged)
    if ks is None:
        raise SystemExit(f"bench/concrete.py scales for mean and min >= rules only, not {req.describe()}")
    k_best = float(ks[[r["run_id"] for r in rows].index(best["run_id"])])
    conc = np.array([r["concrete_m3_per_m"] for r in rows], np.float64)
    scaled = np.where(np.isfinite(ks), np.maximum(ks, 1.0) * conc, np.inf)
    out = {"require": req.describe(), "rows": len(rows), "passing_as_they_are": int(np.sum(ks <= 1.0)),
           "meetable_by_speed": int(np.sum(np.isfinite(ks)))}
    for key, row, k in (("a", best, k_best),
                        ("b", rows[int(np.argmin(scaled))], float(np.min(ks[np.argmin(scaled)])))):
        if not np.isfinite(k):
            out[key] = {"run_id": row["run_id"], "k": float("inf"), "lining_min_cm": row.get("lining_min_cm"),
                        "why": "no speed meets it: the rows' lining minimum is 0 (a band the path never reaches)"}
        else:
            out[key] = check_scaled(sim, row, max(k, 1.0), judged)
    return out


def end_points(sim, ends_dir: str, req) -> dict:
    """(c): every end point of a gradient or schedule sweep (DIR/grad: its optimised parameters, knots and
    increment) re-simulated at its OWN end increment, scaled in speed like (a) until it meets req (k from its
    row's lining columns, sweeps.grad.speed_scale; the knots are relative, so every speed scales alike); the
    least concrete of those that meet req, with `all` (each end point's result)."""
    import glob

    import pyarrow as pa
    import pyarrow.parquet as pq

    from results import analysis
    from sweeps.grad import speed_scale

    judged = dataclasses.replace(req, rules=tuple(dataclasses.replace(r, judged="part") for r in req.rules))
    rows = {r["run_id"]: r for r in analysis.load(ends_dir).to_pylist()}
    res = []
    for f in sorted(glob.glob(f"{ends_dir}/grad/*.parquet")):
        for g in pq.read_table(f).to_pylist():
            row = dict(rows[g["run_id"]], increment_m=g["end_increment"])
            k = float(speed_scale(pa.Table.from_pylist([row]), judged)[0])
            r = (check_scaled(sim, row, max(k, 1.0), judged) if np.isfinite(k) else
                 {"run_id": row["run_id"], "k": k, "why": "no speed meets it (a bare judged face)"})
            r.update(z_start=row["z_start"], radius=row["radius"], frequency=row["frequency"],
                     speed_knots=row.get("speed_knots"), objective_final=g["objective_final"])
            res.append(r)
    ok = [r for r in res if r.get("concrete_m3_per_m")]
    best = min(ok, key=lambda r: r["concrete_m3_per_m"]) if ok else {"run_id": "-", "why": "no end point meets it"}
    return dict(best, all=res)


def _line(key: str, r: dict) -> str:
    if not r.get("concrete_m3_per_m"):
        return f"({key}) {r['run_id']}: {r.get('why', 'n/a')}"
    return (f"({key}) {r['run_id']}: speed {r['speed']:.4g} m/s, increment {r['increment_m']:g} m, lining mean "
            f"{r['mean_cm']:.2f} cm, min {r['min_cm']:.2f} cm -> {r['concrete_m3_per_m']:.3f} m3/m pumped "
            f"({r['in_place_m3_per_m']:.3f} in place)" + (f", k {r['k']:.3f}" if "k" in r else ""))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sweep", required=True, help="a grid dataset (Table 1 on the default tunnel)")
    ap.add_argument("--ends", default=None, help="a `sweep grad|schedule --objective concrete` dataset")
    ap.add_argument("--require", action="append", default=None, help="repeatable (default: bane-nor, mean>=60mm)")
    ap.add_argument("--skip-rows", action="store_true", help="only (c): skip (a) and (b)")
    a = ap.parse_args()
    from results import analysis
    from shotsim import Goal, Simulator
    from shotsim.goal import CONCRETE, PRESETS

    from planner.scene_build import default_scene

    table = analysis.load(a.sweep)
    sim = Simulator(default_scene())
    report = []
    for text in a.require or ["bane-nor", "mean>=60mm"]:
        req = Goal.preset(text) if text in PRESETS else Goal.parse(text)
        out = {"require": req.describe(), "rows": 0, "passing_as_they_are": 0, "meetable_by_speed": 0,
               "a": {"run_id": "-", "why": "skipped"}} if a.skip_rows else cases(sim, table, req)
        if a.ends:
            out["c"] = end_points(sim, a.ends, req)
        for key in ("b", "c"):
            if (out.get(key) or {}).get("concrete_m3_per_m") and out["a"].get("concrete_m3_per_m"):
                out[f"{key}_below_a"] = 1.0 - out[key]["concrete_m3_per_m"] / out["a"]["concrete_m3_per_m"]
        print(out["require"] + f": {out['passing_as_they_are']} of {out['rows']} rows pass as they are, "
              f"{out['meetable_by_speed']} by scaling the speed")
        for key in ("a", "b", "c"):
            if key in out:
                print("  " + _line(key, out[key]))
        report.append(out)
    print(json.dumps(report, default=float))


if __name__ == "__main__":
    main()
