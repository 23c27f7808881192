"""Per-section schedules against the design line (`shotsim sweep sections`; docs/lining.md "Per-section schedules
and the design line").

A run of N sections of one set (y0 of the first, then every increment m back along the tunnel) sprays against the
design line's per-face target t_f = max(t_min, overbreak_f + D) (planner.design_line, shotsim.goal.Goal
.face_target_cm) over the run's judged window: the judged faces (shotsim.goal.judged_wall: above the floor band)
at least `radius + FOOTPRINT_M` inside the first and the last section centre (every judged face gets its full
share of the neighbouring sections).

1. Uniform plans: the run at constant speeds `uniform_speeds` (no knots), evaluated exactly (the exact kernel);
   the best uniform plan is the one with the least excess volume above target among those whose area share
   below target is at most `below_max` (the least share below target when none is).
2. The per-section schedule: from the best uniform plan, every section's own knots (N, K) (and, with
   pump_sync, its off-speed factor; with increment_slack_m > 0, every gap's increment) optimised together with
   optax adam on shotsim.section_objective.run_objective (least excess volume above target, with a smooth hinge
   on the share below target above the best uniform plan's smooth share: what step 3 judges), vmapped over the
   sections, in the sigmoid box
   reparametrisation of sweeps.grad. With the robot's limits (limits "robot") every section's knot box lies
   inside its own planned section's SpeedBounds at the run's speed (sweeps.schedule.knot_boxes: v_max, v_floor,
   the TCP acceleration between knots), so every point of the box is a schedule the robot executes.
3. The end point evaluated exactly, then scaled: its knots times a common factor c <= 1 (slower: within the
   limits while c k >= the boxes' floor) found by bisection until its share below target is at most the best
   uniform plan's, so the two are compared at the same or a lower share below target.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from shotsim import Trajectory
from shotsim.errors import InputError


def _f(default, help_text: str, **meta):
    """A dataclass field with its flag's help (shotsim_cli.spec_flags)."""
    return dataclasses.field(default=default, metadata={"help": help_text, **meta})


class SectionScheduleError(InputError):
    """A per-section schedule that cannot be set up (one line)."""


@dataclasses.dataclass(frozen=True)
class SectionsOptions:
    """The settings of `shotsim sweep sections` (its flags): sections N and increment (m) of the run, centre_m
    (the run's middle y, m), knots K per section, the design line (design: a profile, polyline or mesh;
    design_thickness_cm D; min_cm t_min), below_max (the share below target a uniform plan may leave),
    uniform_speeds (the constant speeds tried, m/s, comma-separated), limits ("robot" or "box"), pump_sync
    (each section's off-speed factor optimised too), increment_slack_m (each gap's increment within
    increment -+ this; 0: fixed), steps and learning_rate of adam, the objective's w_deficit, w_below,
    w_share, share_eps_cm, share_tol and eps_cm (shotsim.section_objective.TargetSpec)."""

    sections: int = _f(6, "sections in the run (>= 3)")
    increment: float = _f(0.6, "distance between the sections, m")
    centre_m: float = _f(0.0, "y of the run's middle, m")
    knots: int = _f(8, "speed knots per section along its path, 2..64")
    design: str = _f("czech-single-160", "design line: a profile of `shotsim tunnel`, a polyline file or a mesh")
    design_thickness_cm: float = _f(5.0, "design thickness D inside the design line, cm")
    min_cm: float = _f(4.0, "t_min of the target max(t_min, overbreak + D), cm")
    below_max: float = _f(0.05, "the share of judged faces below target a uniform plan may leave")
    uniform_speeds: str = _f("0.12,0.14,0.16,0.18,0.2,0.22,0.25,0.3", "constant speeds of the uniform plans, m/s")
    limits: str = _f("robot", "robot: each section's knots inside its planned section's limits; box: 0.5..2",
                     choices=("robot", "box"))
    limits_quantile: float = _f(0.1, "with --limits robot: a knot's cap from this quantile of v_max over its "
                                "support (0: the least, strict; the robot slows on the rest of the targets)")
    uniform_off_factor: float = _f(1.0, "the uniform plans' off-speed factor f (< 1: pump sync, the robot slows in the "
                                 "pump's gaps; the schedule starts from it)")
    pump_sync: bool = False
    increment_slack_m: float = _f(0.0, "each gap's increment optimised within increment -+ this, m (0: fixed)")
    steps: int = _f(24, "adam iterations")
    learning_rate: float = _f(0.03, "adam learning rate in the box's logit space")
    w_deficit: float = _f(0.0, "weight of the volume missing below target against the excess (0: judged by "
                          "the share below target only)")
    w_below: float = _f(0.0, "weight of the smooth share below target")
    w_share: float = _f(5000.0, "weight of the hinge on the smooth share below target above the best uniform "
                        "plan's (what the schedule is judged by)")
    share_eps_cm: float = _f(0.2, "softness of the below-target step in the smooth share, cm")
    share_tol: float = _f(0.0005, "softness of the share's hinge (a share)")
    eps_cm: float = _f(1.0, "softness of the objective's volume hinges, cm")

    def speeds(self) -> np.ndarray:
        try:
            v = np.array([float(s) for s in str(self.uniform_speeds).split(",") if s.strip()])
        except ValueError:
            raise SectionScheduleError(f"--uniform-speeds must be comma-separated m/s, got {self.uniform_speeds!r}") from None
        if not (len(v) and np.all(v > 0)):
            raise SectionScheduleError(f"--uniform-speeds needs speeds > 0 m/s, got {self.uniform_speeds!r}")
        return np.sort(v)

    def check(self) -> "SectionsOptions":
        from sweeps.schedule import check_knot_count

        if self.sections < 3:
            raise SectionScheduleError(f"--sections must be >= 3 (a judged window between them), got {self.sections}")
        if not self.increment > 0:
            raise SectionScheduleError(f"--increment must be > 0 m, got {self.increment:g}")
        check_knot_count(self.knots)
        if self.limits not in ("robot", "box"):
            raise SectionScheduleError(f"--limits must be robot or box, got {self.limits!r}")
        if not 0.0 <= self.uniform_off_factor <= 1.0:
            raise SectionScheduleError(f"--uniform-off-factor must be in [0, 1], got {self.uniform_off_factor:g}")
        if not 0.0 <= self.limits_quantile <= 1.0:
            raise SectionScheduleError(f"--limits-quantile must be in [0, 1], got {self.limits_quantile:g}")
        if not 0.0 <= self.below_max <= 1.0:
            raise SectionScheduleError(f"--below-max must be a share in [0, 1], got {self.below_max:g}")
        if not 0.0 <= self.increment_slack_m < self.increment:
            raise SectionScheduleError(f"--increment-slack-m must be in [0, increment), got {self.increment_slack_m:g}")
        if self.steps < 0 or not self.learning_rate > 0:
            raise SectionScheduleError("--steps must be >= 0 and --learning-rate > 0")
        self.speeds()
        return self


def run_targets(sim, base: Trajectory, o: SectionsOptions) -> dict:
    """The run's geometry and targets: {y0s (N,) m section positions, target_m (nf,) and weight_m2 (nf,) in
    sorted face order (the design line's target; face areas on the judged window, 0 elsewhere), window_m
    (lo, hi), goal}. SectionScheduleError when the window is empty or the run leaves the mesh."""
    from shotsim.device import to_sorted_order
    from shotsim.goal import DesignLine, Goal, judged_wall
    from shotsim.objective import FOOTPRINT_M
    from sweeps.lining import face_target_m

    goal = Goal.parse(f"min>={o.min_cm:g}cm", design=DesignLine(o.design, o.design_thickness_cm))
    scene = sim.scene
    span = 0.5 * (o.sections - 1) * o.increment
    y0s = o.centre_m + span - o.increment * np.arange(o.sections)
    half = (base.radius if base.path.endswith("-circles") else 0.0) + FOOTPRINT_M
    lo, hi = o.centre_m - span + half, o.centre_m + span - half
    if not lo < hi:
        raise SectionScheduleError(f"no judged window: {o.sections} sections every {o.increment:g} m span "
                                   f"{2 * span:.2f} m, less than the footprint 2 x {half:.2f} m (more sections)")
    cen = scene.face_centroids
    judged = judged_wall(cen[:, 2], scene.ground_z) & (cen[:, 1] >= lo) & (cen[:, 1] <= hi)
    target = face_target_m(sim, (o.design, o.design_thickness_cm, o.min_cm)).astype(np.float64)
    weight = np.asarray(to_sorted_order(sim.dev, np.where(judged, scene.face_areas, 0.0)), np.float64)
    return {"y0s": y0s, "target_m": target, "weight_m2": weight, "window_m": (float(lo), float(hi)), "goal": goal}


def section_trajectories(base: Trajectory, y0s, knots=None, off_factors=None) -> list:
    """The N sections' Trajectory objects: base at each y0 (m), with knots (N, K) and off factors (N,) if given."""
    out = []
    for k, y in enumerate(y0s):
        kw = {"y0": float(y)}
        if knots is not None:
            kw["speed_knots"] = tuple(float(v) for v in knots[k])
        if off_factors is not None:
            kw["off_speed_factor"] = float(off_factors[k])
        out.append(dataclasses.replace(base, **kw).validate())
    return out


def exact_run(sim, trajs, tg: dict, shapes=None) -> dict:
    """shotsim.section_objective.exact_target_metrics of the run trajs (exact kernel), with the layer h (nf,)
    sorted order under "h" and the run's projection time (s) under projection_time_s. shapes: one
    shotsim Shapes for every section (shared sizes: one compilation for runs of different speeds)."""
    from shotsim.section_objective import exact_target_metrics

    out = sim.run_many(trajs, shapes=None if shapes is None else [shapes] * len(trajs))
    h = np.asarray(out.heightmaps, np.float64).sum(axis=0)
    m = exact_target_metrics(h, tg["target_m"], tg["weight_m2"])
    m["projection_time_s"] = float(np.sum(out.metrics["projection_time_s"])) if "projection_time_s" in out.metrics else None
    m["h"] = h
    return m


def uniform_scan(sim, base: Trajectory, tg: dict, o: SectionsOptions, say) -> tuple:
    """(rows [{speed_mps, excess_m3, below_share, ...}], the best row) of the uniform plans (module docstring)."""
    rows = []
    runs = {float(v): section_trajectories(dataclasses.replace(base, speed=float(v)), tg["y0s"]) for v in o.speeds()}
    shapes = sim.common_shapes([t for r in runs.values() for t in r])
    for v, trajs in runs.items():
        m = exact_run(sim, trajs, tg, shapes)
        m.pop("h")
        rows.append({"speed_mps": float(v), **m})
        say(f"sections uniform {v:.3f} m/s: below target {100 * m['below_share']:.1f} %, excess "
            f"{m['excess_m3']:.4f} m3, mean {m['mean_cm']:.2f} cm against target {m['mean_target_cm']:.2f} cm")
    ok = [r for r in rows if r["below_share"] <= o.below_max]
    best = min(ok, key=lambda r: r["excess_m3"]) if ok else min(rows, key=lambda r: r["below_share"])
    return rows, best


def section_limits(sim, base: Trajectory, o: SectionsOptions, say) -> list:
    """Per section, the robot's planner.speed_limits.SpeedBounds along its own planned section (the run planned
    as `shotsim plan --sections N --increment DY` plans it, the default cell). SectionScheduleError when the
    run cannot be planned."""
    from planner.search import NoSolution
    from planner.speed_limits import section_bounds
    from results.executable import controller_lookahead_m, plan_set_sections

    t = dataclasses.replace(base, speed_knots=(), off_speed_factor=1.0)
    try:
        rob, cell, secs = plan_set_sections(sim.scene, t, sections=o.sections, increment=o.increment)
    except NoSolution as e:
        raise SectionScheduleError(f"the robot's limits: the run cannot be planned ({e}); use --limits box") from None
    bounds = [section_bounds(rob, cell, s, lookahead_m=controller_lookahead_m()) for s in secs]
    for k, b in enumerate(bounds):
        say(f"sections limits section {k}: v_max {b.v_max.min():.3f}..{b.v_max.max():.3f} m/s, "
            f"a_tcp {b.a_tcp:.3f} m/s^2, v_floor {b.v_floor:g} m/s")
    return bounds


def knot_box_per_section(speed: float, o: SectionsOptions, bounds) -> tuple:
    """((N, K) lo, (N, K) hi) of the sections' knots at the run's speed (sweeps.schedule.knot_boxes; each
    section inside its own SpeedBounds, or KNOT_BOX without limits)."""
    from sweeps.schedule import FACTOR_BOX, KNOT_BOX, knot_boxes

    f_hi = FACTOR_BOX[1] if o.pump_sync else 1.0
    boxes = [knot_boxes(o.knots, KNOT_BOX, b, (speed, speed), f_hi, quantile=o.limits_quantile)
             for b in (bounds or [None] * o.sections)]
    return np.array([b[0] for b in boxes]), np.array([b[1] for b in boxes])


def box_vector(o: SectionsOptions, k_lo, k_hi) -> tuple:
    """(lo (d,), hi (d,)) of the optimised vector [knots (N K), off factors (N) with pump_sync, increments
    (N - 1) with increment_slack_m > 0]."""
    lo, hi = [k_lo.ravel()], [k_hi.ravel()]
    if o.pump_sync:
        lo.append(np.zeros(o.sections)), hi.append(np.ones(o.sections))
    if o.increment_slack_m > 0:
        lo.append(np.full(o.sections - 1, o.increment - o.increment_slack_m))
        hi.append(np.full(o.sections - 1, o.increment + o.increment_slack_m))
    return np.concatenate(lo), np.concatenate(hi)


def split_vector(p, o: SectionsOptions, xp=np):
    """(knots (N, K), off factors (N,), increments (N - 1,)) of a box vector p (box_vector's layout)."""
    n, k = o.sections, o.knots
    knots = xp.reshape(p[: n * k], (n, k))
    at = n * k
    f = p[at: at + n] if o.pump_sync else xp.full(n, o.uniform_off_factor, p.dtype)
    at += n if o.pump_sync else 0
    incs = p[at: at + n - 1] if o.increment_slack_m > 0 else xp.full(n - 1, o.increment, p.dtype)
    return knots, f, incs


def optimise(sim, base: Trajectory, tg: dict, lo, hi, o: SectionsOptions, say, on_iter=None) -> dict:
    """Adam on run_objective over the box [lo, hi] (sigmoid reparametrisation), from the base's constant
    speed (knots 1, the base's f, the increment) clipped into the box. {p (d,) the point of least J seen, trace [J],
    traces (compilations of the step), share_cap (the start's smooth share below target: the objective's cap)}."""
    import jax
    import jax.numpy as jnp
    import optax

    from shotsim.objective import objective_sizes
    from shotsim.section_objective import TargetSpec, run_objective

    tspec = TargetSpec(eps_cm=o.eps_cm, w_deficit=o.w_deficit, w_below=o.w_below, w_share=o.w_share,
                       share_eps_cm=o.share_eps_cm, share_tol=o.share_tol).check()
    slow = split_vector(lo, o)
    corner = section_trajectories(base, tg["y0s"], slow[0], slow[1] if o.pump_sync else None)
    nv, ns = objective_sizes(sim.measure(corner), sim.ladder)
    kb = dataclasses.replace(base, speed_knots=(1.0,) * o.knots)
    spec = sim.spec(kb, n_vertices=nv, n_steps=ns, n_phases=1)
    arrays = kb.arrays()
    lo_j, hi_j = jnp.asarray(lo, jnp.float32), jnp.asarray(hi, jnp.float32)
    target, weight = jnp.asarray(tg["target_m"], jnp.float32), jnp.asarray(tg["weight_m2"], jnp.float32)
    y0 = jnp.float32(tg["y0s"][0])
    opt = optax.adam(o.learning_rate)
    traces = []

    # the scene, the per-face target and weights, the set and the box are arguments of the step, not constants
    # captured by its trace: the program's cache key is then the same for every scan of the same size class
    data = (arrays, target, weight, y0, lo_j, hi_j)

    def loss(u, dev, cap, data):
        a, tgt, w, y0_first, lo_b, hi_b = data
        p = lo_b + (hi_b - lo_b) * jax.nn.sigmoid(u)
        knots, f, incs = split_vector(p, o, jnp)
        return run_objective(dev, a, y0_first, knots, f, incs, tgt, w, spec, tspec, share_max=cap)

    @jax.jit
    def step(u, state, dev, cap, data):
        traces.append(1)
        (J, aux), g = jax.value_and_grad(loss, has_aux=True)(u, dev, cap, data)
        upd, state = opt.update(g, state, u)
        return optax.apply_updates(u, upd), state, J, aux

    f0 = float(base.off_speed_factor)
    start = np.concatenate([np.ones(o.sections * o.knots), np.full(o.sections, f0) if o.pump_sync else [],
                            np.full(o.sections - 1, o.increment) if o.increment_slack_m > 0 else []])
    width = np.maximum(hi - lo, 1e-9)
    z = np.clip((start - lo) / width, 0.02, 0.98)
    u = jnp.asarray(np.log(z / (1 - z)), jnp.float32)
    state = opt.init(u)
    # the share cap: the start's (the best uniform plan's) smooth share below target, from one step at no cap
    cap = jnp.float32(float(step(u, state, sim.dev, jnp.float32(1.0), data)[3]["below"]) if o.w_share > 0 else 1.0)
    say(f"sections adam: smooth share below target at most the uniform plan's {100 * float(cap):.2f} %")
    best_J, best_u, trace = np.inf, u, []
    for it in range(o.steps + 1):
        u_next, state_next, J, aux = step(u, state, sim.dev, cap, data)
        J = float(J)
        trace.append(J)
        if np.isfinite(J) and J < best_J:
            best_J, best_u = J, u
        if on_iter:
            on_iter(it, J, {k: float(v) for k, v in aux.items()})
        say(f"sections adam {it:3d}: J {J:.4f} (smooth excess {float(aux['excess_m3']):.4f} m3, below "
            f"{100 * float(aux['below']):.1f} %)")
        u, state = u_next, state_next
    p = np.asarray(lo + width * (1.0 / (1.0 + np.exp(-np.asarray(best_u, np.float64)))))
    return {"p": p, "trace": trace, "traces": len(traces), "best_J": best_J, "share_cap": float(cap)}


def scaled_to_share(sim, base, tg, knots, f, y0s, share: float, floor, *, iters: int = 8) -> tuple:
    """(c, exact metrics) of the knots times the largest common factor c in [c_min, 1] (c_min: the knots' floor,
    max(floor / knots)) whose run has a share below target at most `share` (bisection; c = c_min when none)."""
    c_min = float(np.max(np.asarray(floor) / np.asarray(knots)))
    shapes = sim.common_shapes(section_trajectories(base, y0s, knots * min(c_min, 1.0), f))
    run = lambda c: exact_run(sim, section_trajectories(base, y0s, knots * c, f), tg, shapes)
    m1 = run(1.0)
    if m1["below_share"] <= share:
        return 1.0, m1
    lo, hi, m_lo = c_min, 1.0, run(c_min)
    if m_lo["below_share"] > share:
        return c_min, m_lo
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        m = run(mid)
        if m["below_share"] <= share:
            lo, m_lo = mid, m
        else:
            hi = mid
    return lo, m_lo


def run_section_schedule(sim, base: Trajectory, o: SectionsOptions, say=None, on_iter=None) -> dict:
    """The whole study (module docstring): {options, window_m, y0s, uniform (rows), best_uniform, limits (per
    section), schedule {speed_mps, knots (N, K), off_speed_factor (N,), increments (N-1,), scale, exact
    metrics, violations per section}, excess_reduction (1 - schedule / uniform excess)}. Layers are under
    "_h" (uniform, schedule; sorted order)."""
    from sweeps.schedule import violations as schedule_violations

    say = say or (lambda s: None)
    o.check()
    base = dataclasses.replace(base, speed_knots=(), off_speed_factor=float(o.uniform_off_factor))
    tg = run_targets(sim, base, o)
    say(f"sections {o.sections} every {o.increment:g} m at y0 {tg['y0s'][0]:.2f}..{tg['y0s'][-1]:.2f} m; judged "
        f"window y {tg['window_m'][0]:.2f}..{tg['window_m'][1]:.2f} m, {tg['weight_m2'].sum():.2f} m2; "
        f"{tg['goal'].design.describe()}")
    rows, best = uniform_scan(sim, base, tg, o, say)
    v = best["speed_mps"]
    say(f"sections best uniform plan: {v:.3f} m/s (below target {100 * best['below_share']:.1f} %, excess "
        f"{best['excess_m3']:.4f} m3)")
    base_v = dataclasses.replace(base, speed=v)
    bounds = section_limits(sim, base_v, o, say) if o.limits == "robot" else None
    if bounds is not None:
        base_v = dataclasses.replace(base_v, tcp_accel=float(min(b.a_tcp for b in bounds)))
    k_lo, k_hi = knot_box_per_section(v, o, bounds)
    lo, hi = box_vector(o, k_lo, k_hi)
    res = optimise(sim, base_v, tg, lo, hi, o, say, on_iter)
    knots, f, incs = split_vector(res["p"], o)
    y0s = tg["y0s"][0] - np.concatenate([[0.0], np.cumsum(incs)])
    c, m = scaled_to_share(sim, base_v, tg, knots, f if o.pump_sync else None, y0s, best["below_share"], k_lo)
    knots = knots * c
    h_s = m.pop("h")
    h_u = exact_run(sim, section_trajectories(base_v, tg["y0s"]), tg)["h"]
    trajs = section_trajectories(base_v, y0s, knots, f if o.pump_sync else None)
    vio = [schedule_violations(b, t) for b, t in zip(bounds, trajs)] if bounds is not None else None
    uni_vio = [b.violations(v) for b in bounds] if bounds is not None else None
    red = 1.0 - m["excess_m3"] / best["excess_m3"] if best["excess_m3"] > 0 else float("nan")
    say(f"sections schedule: below target {100 * m['below_share']:.1f} % (uniform {100 * best['below_share']:.1f} %), "
        f"excess {m['excess_m3']:.4f} m3 (uniform {best['excess_m3']:.4f}): {100 * red:.1f} % less; knots x{c:.3f}")
    sched = {"speed_mps": v, "knots": knots.tolist(), "off_speed_factor": np.asarray(f).tolist(),
             "increments_m": np.asarray(incs).tolist(), "y0_m": y0s.tolist(), "scale": c, "tcp_accel": base_v.tcp_accel,
             **m, "violations": vio, "adam": {k: res[k] for k in ("trace", "traces", "best_J", "share_cap")},
             "knot_box": {"lo": k_lo.tolist(), "hi": k_hi.tolist()}}
    return {"options": dataclasses.asdict(o), "params": base_v.to_dict(), "window_m": list(tg["window_m"]),
            "y0s": tg["y0s"].tolist(), "uniform": rows, "best_uniform": {**best, "violations": uni_vio},
            "schedule": sched, "excess_reduction": red, "_h": {"uniform": h_u, "schedule": h_s}, "_targets": tg}
