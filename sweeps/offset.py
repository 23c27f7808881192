"""Sections along the tunnel (docs/design.md §6 multi-section, report §5.2).

`offset_search`: the increment Δy of the next section (shifted along -y) minimising the normalised std of
the combined layer h(y0) + h(y0 - Δy), on a grid of Δy (one batch through the exact kernel), then refined by
gradient steps on the differentiable combined objective (`shotsim.objective`, soft window from the two
nominal footprints) and kept only if its exact evaluation is better.

A full run of N sections (each section's layer added to the previous ones) is results.runs.run_sections.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow as pa

from results import analysis
from results.runs import heightmaps, whole_section
from shotsim import ParamError, Simulator, Trajectory
from shotsim.goal import Goal

GRID_GOAL = Goal(rules=(), minimise="nstd", part="3/3")       # the least combined nstd, no rule


def offset_search(sim: Simulator, traj: Trajectory, increments, *, refine_steps: int = 8,
                  goal: Goal = GRID_GOAL):
    """Grid over increments (m, > 0) and a gradient refinement of the best (the best grid row for `goal`,
    a shotsim.goal.Goal on the combined metrics: by default the least nstd, no rule).

    Returns dict: single (metrics of one section), grid [(increment, nstd, mean_cm, coverage)], best
    {increment, nstd, mean_cm, coverage, source: "grid" | "gradient", lining}, refine_trace [(increment, J)],
    lining [{increment_m, lining_mean_cm, lining_std_cm, lining_nstd, lining_max_cm, lining_coverage,
    advance_m_per_min}] per grid increment (the steady state of a whole run at that increment, beside the
    two sections; `lining_at`)."""
    import jax
    import jax.numpy as jnp

    from shotsim.objective import ObjectiveSpec, section_window, simulate_phases, soft_stats

    inc = np.asarray(sorted(set(float(x) for x in increments)), np.float64)
    if len(inc) == 0 or not np.all(inc > 0):
        raise ParamError("offset increments must be > 0 m")
    traj = traj.validate()
    second = [dataclasses.replace(traj, y0=traj.y0 - d) for d in inc]
    shapes = sim.measure([traj] + second)                 # ParamError: a section off the mesh
    out = sim.run_many([traj] + second, shapes=shapes)
    h = np.asarray(out.heightmaps, np.float64)
    h1 = h[0]
    single = whole_section(sim, h1)
    t_proj = float(out.metrics["projection_time_s"][0])
    grid = []
    for d, h2 in zip(inc, h[1:]):
        m = whole_section(sim, h1 + h2)
        grid.append((float(d), m["nstd"], m["mean_cm"], m["coverage"]))
    names = ("increment", "nstd", "mean_cm", "coverage")
    rows = pa.table({"run_id": [f"{d:016.9f}" for d in inc], **dict(zip(names, map(list, zip(*grid))))})
    best = {k: v for k, v in analysis.select(rows, goal).items() if k != "run_id"}    # ties: the smaller Δy
    best["source"] = "grid"

    # gradient refinement on the smooth combined nstd (no mean or coverage penalty: w = 0)
    objective = ObjectiveSpec(w_mean=0.0, w_cov=0.0)
    nv, ns = max(s.n_vertices for s in shapes[1:]), max(s.n_steps for s in shapes[1:])
    lo_d, hi_d = float(inc.min()), float(inc.max())
    a0 = traj.arrays()
    h1j = jnp.asarray(h1, jnp.float32)
    ylo1, yhi1 = section_window(a0, path=traj.path, footprint_m=objective.footprint_m)

    spec = sim.spec(traj, n_vertices=nv, n_steps=ns)

    def J(d, dev, h1_sorted, a, y_hi):
        t = a._replace(y0=a.y0 - d)
        h2, _, _, _ = simulate_phases(dev, t, spec, smooth_cm=objective.thickness_smooth_cm)
        ylo2, _ = section_window(t, path=traj.path, footprint_m=objective.footprint_m)
        st = soft_stats(h1_sorted + h2[0], dev.face_y, dev.face_z, dev.ground_z, ylo2, y_hi, objective)
        return st["nstd"]

    # the scene, the first layer and the set are arguments, not constants captured by the trace: the program's
    # cache key is then the same for every scan of the same size class
    value_and_grad = jax.jit(jax.value_and_grad(J))
    vg = lambda d: value_and_grad(d, sim.dev, h1j, a0, yhi1)
    step = inc[1] - inc[0] if len(inc) > 1 else 0.05
    d, trace = _refine(lambda x: vg(jnp.float32(x)), best["increment"], step, lo_d, hi_d, refine_steps)
    if abs(d - best["increment"]) > 1e-6:
        h2 = heightmaps(sim, [dataclasses.replace(traj, y0=traj.y0 - d)])[0]
        m = whole_section(sim, h1 + h2)
        if m["nstd"] < best["nstd"]:
            best = {"increment": d, "nstd": m["nstd"], "mean_cm": m["mean_cm"], "coverage": m["coverage"],
                    "source": "gradient"}
    lin = lining_at(sim, traj, h1, [g[0] for g in grid] + [best["increment"]], t_proj)
    best["lining"] = lin.pop()
    return {"single": single, "grid": grid, "best": best, "refine_trace": trace, "lining": lin}


def _refine(value_and_grad, d: float, step: float, lo_d: float, hi_d: float, n_steps: int):
    """At most n_steps of a secant search (Newton on the derivative) for the minimum of J(d) from d (m), where the
    curvature is positive, else a bounded gradient step; every step within +-step (m) and [lo_d, hi_d].
    value_and_grad(d) -> (J, dJ/dd). Returns (the last d, [(d, J)] of every evaluation)."""
    trace = []
    m_prev = g_prev = None
    for _ in range(n_steps):
        v, g = value_and_grad(d)
        v, g = float(v), float(g)
        trace.append((d, v))
        if not np.isfinite(g) or g == 0:
            break
        if g_prev is not None and (g - g_prev) * (d - m_prev) > 0:
            nxt = d - g * (d - m_prev) / (g - g_prev)
        else:
            nxt = d - np.sign(g) * 0.25 * step
        nxt = float(np.clip(nxt, max(lo_d, d - step), min(hi_d, d + step)))
        m_prev, g_prev, d = d, g, nxt
        if abs(d - m_prev) < 1e-4:
            break
    return d, trace


def lining_at(sim: Simulator, traj: Trajectory, h, increments, projection_time_s: float) -> list[dict]:
    """The lining columns (sweeps.lining.LINING_COLUMNS) of one section's layer h (nf,) sorted order at
    each increment (m): a plan centred on traj.y0 reaching the layer's ends (shotsim.lining). Raises
    shotsim.lining.LiningError for an increment wider than the mesh allows around y0."""
    import jax.numpy as jnp

    from shotsim.lining import (RULE_METRICS, advance_m_per_min, check_increment, lining_metrics, lining_plan,
                                lining_reach)
    from shotsim.metrics import section_bounds

    for d in increments:
        check_increment(d, sim.scene.y_range, traj.y0, flag="the offset increment")
    hj = jnp.asarray(h, jnp.float32)
    y_lo, y_hi = (float(v) for v in section_bounds(hj, sim.dev.face_y))
    reach = lining_reach(y_lo, y_hi, traj.y0) if np.isfinite(y_lo + y_hi) else 0.1
    plan = lining_plan(sim, np.asarray(increments, np.float64), centre_m=traj.y0, reach_m=reach)
    m = {k: np.asarray(v, np.float64) for k, v in lining_metrics(plan, hj).items()}
    out = []
    for i, d in enumerate(increments):
        row = {"increment_m": float(d)}
        row.update({"lining_" + k: float(m[k][i]) for k in ("mean_cm", "std_cm", "nstd", "max_cm", "coverage")})
        row.update({"lining_" + k: float(m[k][i]) for k in RULE_METRICS})
        row["advance_m_per_min"] = float(advance_m_per_min(float(d), projection_time_s))
        out.append(row)
    return out
