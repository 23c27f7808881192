"""The differentiable objective of gradient sweeps (docs/design.md §7), for one parameter set (vmap at the edge).

    J = nstd_w + w_mean ((|mean_w - target| - slack)_+ / target)^2 + w_cov (min_coverage - coverage_w)_+^2

over a fixed, soft section window: the faces above ground whose centroid y lies in the path's nominal
footprint y0 -+ (zigzag half run + radius + footprint_m), each weighted by
sigmoid((y - y_lo)/eps) sigmoid((y_hi - y)/eps), so the window moves smoothly with y0, radius and h_dist
instead of following the faces that happen to receive concrete (the exact metrics of `shotsim.metrics` take
the bounds from the layer itself: continuous in it, with kinks wherever a face crosses the 0.1 mm floor).
`coverage_w` is the weighted share of faces with the smooth indicator 1 - exp(-h / coverage_eps_m) of
"received concrete".
`lining_objective` takes the same J over one period of the steady-state lining of a run of the set's
sections at a traced increment (shotsim.lining), differentiable in the trajectory and the increment.

Everything is differentiable in the continuous trajectory parameters (speed, radius, frequency, h_dist,
v_dist, y0, z_start, and the pump's phase); the discrete ones (path type, points per circle) and the padded
sizes are static. The only non-smooth places are the appearance of one more step or circle point at the end
of the path (a jump of one step's deposit) and the kinks of clipped model terms.

Pump phases: the deposit is linear in the step volume, so K pump phases share one pass over the path (the
geometry of each step is computed once and scattered with K volumes, `kernel.deposit_steps`).
`SimSpec.n_phases = K` evaluates phases phase + k period / K, k = 0..K-1 (k = 0 is the trajectory's own).
Under a speed schedule the phases are locked (the speed's g moves with the pump, `simulate._scheduled_steps`):
each phase has its own step positions, so K passes (the K paths' steps in one flat list, one "set" each).
The smooth and the exact objective differ only in `face_increments`' smooth_cm and `path_vertices`'
smooth_end (with the fractional last step).
"""
from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from shotsim.batching import padded
from shotsim.geometry import safe_sqrt
from shotsim.kernel import deposit_steps
from shotsim.metrics import section_metrics
from shotsim.model import GROUND_TOL_M
from shotsim.params import SimSpec
from shotsim.simulate import trajectory_steps

# Half-width (m) of the deposit beyond the aim point on a perpendicular wall: 1.5 m tan(8.88 deg).
FOOTPRINT_M = 0.234


@dataclasses.dataclass(frozen=True)
class ObjectiveSpec:
    """Static (hashable) settings of the objective.

    target_mean_m: required mean thickness (m, > 0). mean_slack_m: deviation of the mean free of penalty
    (m). w_mean: weight of the mean penalty. min_coverage: required coverage share. w_cov: weight of its
    penalty. coverage_eps_m: thickness scale of the smooth coverage indicator (m). window_eps_m: softness
    of the section window edges (m). footprint_m: half-width of the deposit beyond the path (m).
    thickness_smooth_cm: width (cm) of the softplus that replaces the clip of the reference deposit at
    its root (8.88 deg), 0 for the exact kernel. The clip has a slope of -7.5 cm/deg there, so every face
    entering a footprint puts a kink into J; with thousands of them the exact J is only piecewise smooth
    at the 1e-6 scale. The smoothed deposit differs by at most width ln 2 near the cone edge; the final
    evaluation of a sweep is always the exact kernel.
    minimise: "nstd" (J above) or "concrete" (the least-concrete objective, `concrete_value`: the lining
    objective only): rules ((metric, op, value, tol), ..., thicknesses in m: shotsim.goal.concrete_terms), each
    with the penalty w_rule (gap / scale)^2; softmin_m: the temperature (m) of the smooth minimum, maximum and
    share below a percentile's bound; concrete_scale_m3_per_m: what concrete per metre is divided by.
    """

    minimise: str = "nstd"
    rules: tuple = ()
    w_rule: float = 1000.0
    softmin_m: float = 0.002
    concrete_scale_m3_per_m: float = 1.0
    target_mean_m: float = 0.05
    mean_slack_m: float = 0.0
    w_mean: float = 10.0
    min_coverage: float = 0.9
    w_cov: float = 10.0
    coverage_eps_m: float = 1e-3
    window_eps_m: float = 0.01
    footprint_m: float = FOOTPRINT_M
    thickness_smooth_cm: float = 0.3

    @classmethod
    def of(cls, goal, **settings) -> "ObjectiveSpec":
        """The settings of a shotsim.goal.Goal (cm; Goal.objective_terms: the mean's target, half its tolerance as
        the penalty-free slack, the minimum coverage, in m) with the other fields as keywords (weights,
        smoothing). GoalError for a goal the objective cannot take."""
        return cls(**goal.objective_terms(), **settings).check()

    def check(self) -> "ObjectiveSpec":
        from shotsim.params import ParamError

        if self.minimise == "concrete":
            if not (self.softmin_m > 0 and self.w_rule >= 0 and self.concrete_scale_m3_per_m > 0):
                raise ParamError("softmin_m and concrete_scale_m3_per_m must be > 0, w_rule >= 0")
            for metric, op, _, _ in self.rules:
                if not (metric in RULE_METRICS or _percentile(metric) is not None) or op not in (">=", "<=", "within"):
                    raise ParamError(f"the least-concrete objective cannot take the rule {metric} {op}")
            return self
        if self.minimise != "nstd":
            raise ParamError(f"the objective minimises nstd or concrete, not {self.minimise!r}")
        if not self.target_mean_m > 0:
            raise ParamError(f"target mean must be > 0, got {self.target_mean_m * 100:g} cm")
        if not self.mean_slack_m >= 0:
            raise ParamError(f"mean tolerance must be >= 0, got {self.mean_slack_m * 100:g} cm")
        if not 0.0 <= self.min_coverage <= 1.0:
            raise ParamError(f"min coverage must be in [0, 1], got {self.min_coverage}")
        if not (self.coverage_eps_m > 0 and self.window_eps_m > 0):
            raise ParamError("coverage_eps_m and window_eps_m must be > 0")
        return self


END_MARGIN_STEPS = 16     # room for the steps of the fractional end (path_vertices smooth_end)


def objective_sizes(shapes, ladder: float | None = None) -> tuple[int, int]:
    """(n_vertices, n_steps) for the objectives from `Simulator.measure` shapes of the sets they will see: the
    exact sizes plus room for the continuous end (one more vertex, a few more steps, padded on the size ladder
    of ratio `ladder`, default the process default: pass the Simulator's)."""
    nv = max(s.n_vertices for s in shapes)
    ns = max(max(s.n_steps for s in shapes),
             padded(max(s.n_steps_real for s in shapes) + END_MARGIN_STEPS, ratio=ladder))
    return nv, ns


def section_window(traj, *, path: str, footprint_m: float = FOOTPRINT_M):
    """(y_lo, y_hi) m of the nominal footprint of a path at y0 (traced scalars)."""
    half = footprint_m + 0.0 * traj.y0
    if path.endswith("-circles"):
        half = half + traj.radius
    if path.startswith("zigzag"):
        half = half + 0.5 * traj.h_dist
    return traj.y0 - half, traj.y0 + half


def soft_stats(h, face_y, face_z, ground_z, y_lo, y_hi, objective: ObjectiveSpec):
    """Weighted section statistics of a heightmap h (..., nf) m (sorted face order, like face_y, face_z):
    dict of mean_m, std_m, nstd, coverage, each (...,)."""
    e = objective.window_eps_m
    w = jax.nn.sigmoid((face_y - y_lo) / e) * jax.nn.sigmoid((y_hi - face_y) / e)
    w = jnp.where(face_z > ground_z + GROUND_TOL_M, w, 0.0)
    wsum = jnp.maximum(jnp.sum(w), 1e-12)
    mean = jnp.sum(w * h, axis=-1) / wsum
    var = jnp.sum(w * (h - mean[..., None]) ** 2, axis=-1) / wsum
    std = safe_sqrt(var)
    got = 1.0 - jnp.exp(-jnp.maximum(h, 0.0) / objective.coverage_eps_m)
    cov = jnp.sum(w * got, axis=-1) / wsum
    return {"mean_m": mean, "std_m": std, "nstd": std / jnp.maximum(mean, 1e-9), "coverage": cov}


def objective_value(stats: dict, objective: ObjectiveSpec):
    """J from soft_stats (same leading shape)."""
    t = objective.target_mean_m
    dev_mean = jnp.maximum(jnp.abs(stats["mean_m"] - t) - objective.mean_slack_m, 0.0) / t
    short = jnp.maximum(objective.min_coverage - stats["coverage"], 0.0)
    return stats["nstd"] + objective.w_mean * dev_mean ** 2 + objective.w_cov * short ** 2


def simulate_phases(dev, traj, spec: SimSpec, *, chunk: int | None = None, smooth_cm: float = 0.0,
                    smooth_end: bool = False):
    """`phases_and_volume` without the pumped volume: (heightmaps, n_real, length, on_wall)."""
    return phases_and_volume(dev, traj, spec, chunk=chunk, smooth_cm=smooth_cm, smooth_end=smooth_end)[:4]


def phases_and_volume(dev, traj, spec: SimSpec, *, chunk: int | None = None, smooth_cm: float = 0.0,
                      smooth_end: bool = False):
    """One parameter set (TrajArrays of scalars) over spec.n_phases pump phases (`trajectory_steps`, with
    smooth_end; smooth_cm: kernel.thickness_cm), each chunk of steps recomputed under reverse mode. Scheduled
    sets: the phases are locked to the pump (their own steps each, K passes; see the module docstring).
    Returns (heightmaps (K, nf) m sorted order, n_real () int real steps, length () m path length, on_wall
    () chart validity, pumped (K,) m^3 the steps' volumes per phase). spec.n_vertices, n_steps: padded sizes
    (`Simulator.measure`); a longer path is cut."""
    pv, st, vols, n_real = trajectory_steps(dev, traj, spec, smooth_end=smooth_end)
    pumped = jnp.sum(vols, axis=0)
    if st.tcp.ndim == 2:               # one geometry, K volume columns: one pass
        h = deposit_steps(dev, spec.lay, st.tcp, st.axis, vols, chunk=chunk, smooth_cm=smooth_cm, remat=True)[0]
        return h, n_real, pv.length, pv.on_wall, pumped
    n_steps, n_phases = vols.shape     # locked phases of a schedule: a path per phase, its steps owned by "set" k
    flat = lambda x: jnp.swapaxes(x, 0, 1).reshape(n_phases * n_steps, -1)
    owner = jnp.repeat(jnp.arange(n_phases, dtype=jnp.int32), n_steps)
    h = deposit_steps(dev, spec.lay, flat(st.tcp), flat(st.axis), flat(vols)[:, 0], owner, n_phases, chunk=chunk,
                      smooth_cm=smooth_cm, remat=True)[:, 0]
    return h, n_real, pv.length, pv.on_wall, pumped


def section_objective(dev, traj, spec: SimSpec, objective: ObjectiveSpec, *, chunk: int | None = None):
    """The objective of ONE section: (J () mean over the spec.n_phases pump phases, aux dict of () values:
    objective, nstd, mean_m, std_m, coverage (means over phases), nstd_max (worst phase), steps).
    Differentiable in traj (TrajArrays)."""
    h, n_real, _, _ = simulate_phases(dev, traj, spec, chunk=chunk, smooth_cm=objective.thickness_smooth_cm,
                                      smooth_end=True)
    y_lo, y_hi = section_window(traj, path=spec.path, footprint_m=objective.footprint_m)
    st = soft_stats(h, dev.face_y, dev.face_z, dev.ground_z, y_lo, y_hi, objective)
    J = objective_value(st, objective)
    aux = {k: jnp.mean(v) for k, v in st.items()}
    aux.update(objective=jnp.mean(J), nstd_max=jnp.max(st["nstd"]), steps=n_real)
    return jnp.mean(J), aux


def lining_soft_stats(H, w, objective: ObjectiveSpec):
    """soft_stats of lining values H (..., F) m on window faces with weights w (..., F) (shotsim.lining
    .lining_values): dict of mean_m, std_m, nstd, coverage (smooth indicator 1 - exp(-H / coverage_eps_m)),
    each (...,)."""
    n = jnp.maximum(jnp.sum(w, axis=-1), 1e-12)
    mean = jnp.sum(w * H, axis=-1) / n
    std = safe_sqrt(jnp.sum(w * (H - mean[..., None]) ** 2, axis=-1) / n)
    got = 1.0 - jnp.exp(-jnp.maximum(H, 0.0) / objective.coverage_eps_m)
    return {"mean_m": mean, "std_m": std, "nstd": std / jnp.maximum(mean, 1e-9),
            "coverage": jnp.sum(w * got, axis=-1) / n}


def lining_objective(dev, traj, increment, spec: SimSpec, objective: ObjectiveSpec, plan, *,
                     chunk: int | None = None):
    """The objective of the LINING (docs/lining.md): J of `objective_value` on the steady-state lining of a
    run of the set's sections every `increment` m (traced, within the box of `plan`, a
    shotsim.lining.lining_plan(box=...): NaN outside it), from the smooth layer of `simulate_phases`.
    Differentiable in traj and in the increment together (the lining is linear in the layer and piecewise
    linear in the increment). With objective.minimise "concrete" J is `concrete_value`: the steps' pumped
    volume over the increment plus the rules' smooth penalties on the judged faces (plan.win_judged,
    shotsim.goal.judged_wall; aux gains concrete_m3_per_m). Returns (J ()
    mean over pump phases, aux dict as `section_objective`'s)."""
    from shotsim.lining import lining_values

    h, n_real, _, _, pumped = phases_and_volume(dev, traj, spec, chunk=chunk,
                                                smooth_cm=objective.thickness_smooth_cm, smooth_end=True)
    H, w = lining_values(plan, h, jnp.reshape(increment, (1,)))           # (n_phases, 1, F)
    inside = (increment >= plan.box_lo[0]) & (increment <= plan.box_hi[0])
    st = {k: jnp.where(inside, v[:, 0], jnp.nan) for k, v in lining_soft_stats(H, w, objective).items()}
    if objective.minimise == "concrete":
        st["concrete_m3_per_m"] = jnp.where(inside, pumped / increment, jnp.nan)
        J = concrete_value(st["concrete_m3_per_m"], rule_stats(H[:, 0], w[:, 0] * plan.win_judged, objective),
                           objective)
    else:
        J = objective_value(st, objective)
    aux = {k: jnp.mean(v) for k, v in st.items()}
    aux.update(objective=jnp.mean(J), nstd_max=jnp.max(st["nstd"]), steps=n_real)
    return jnp.mean(J), aux


@functools.partial(jax.jit, static_argnames=("spec",))
def phase_metrics(dev, trajs, spec: SimSpec):
    """Exact section metrics (shotsim.metrics) of a batch (TrajArrays of (B,)) over spec.n_phases pump
    phases: dict name -> (B, K). Phase 0 is each set's own phase, so [:, 0] equals its single-phase metrics."""
    def one(t):
        h, _, _, _ = simulate_phases(dev, t, spec)
        return jax.vmap(lambda hk: section_metrics(hk, dev.face_y, dev.face_z, dev.ground_z))(h)
    return jax.vmap(one)(trajs)


def phase_nstd(sim, trajs, n_phases: int):
    """(B, n_phases) exact nstd over n_phases pump phases of trajectories of one path type (Trajectory objects) on
    sim (a shotsim.Simulator): `phase_metrics` on their common padded sizes."""
    import numpy as np

    from shotsim.params import stack_arrays

    common = sim.common_shapes(trajs)
    spec = sim.spec(trajs[0], n_vertices=common.n_vertices, n_steps=common.n_steps, n_phases=n_phases)
    m = phase_metrics(sim.dev, stack_arrays(trajs), spec)
    return np.asarray(m["nstd"], np.float64)


# ------------------------------------------------------------------------------------------ least concrete
RULE_METRICS = ("mean_cm", "min_cm", "max_cm", "coverage")      # and percentiles pN_cm


def _percentile(metric: str):
    """N / 100 of a percentile metric "pN_cm", else None."""
    if metric.startswith("p") and metric.endswith("_cm") and metric[1:-3].isdigit():
        return int(metric[1:-3]) / 100.0
    return None


def rule_stats(H, w, objective: ObjectiveSpec) -> list:
    """The smooth statistics of the least-concrete objective's rules on lining values H (..., F) m with window
    weights w (..., F): a list in objective.rules' order, each (...,); tau = objective.softmin_m.

    mean_cm: the weighted mean (m). min_cm: the smooth minimum -tau ln(sum w exp(-H / tau) / sum w) (m; between
    the minimum and the mean, -> the minimum as tau -> 0). max_cm: the smooth maximum likewise. pN_cm: the
    smooth share of the window below the rule's bound, sum w sigmoid((bound - H) / tau) / sum w (the rule
    pN >= bound holds when that share is <= N / 100). coverage: the smooth indicator's share (coverage_eps_m)."""
    tau = objective.softmin_m
    n = jnp.maximum(jnp.sum(w, axis=-1), 1e-12)
    live = w > 0
    out = []
    for metric, _, value, _ in objective.rules:
        if metric == "mean_cm":
            out.append(jnp.sum(w * H, axis=-1) / n)
        elif metric in ("min_cm", "max_cm"):
            sgn = -1.0 if metric == "min_cm" else 1.0
            # shifted by the (stopped) extreme for a stable exp; the shift cancels in the value and the gradient
            ext = jax.lax.stop_gradient(jnp.max(jnp.where(live, sgn * H, -1e3), axis=-1, keepdims=True))
            z = jnp.where(live, sgn * H - ext, 0.0) / tau
            lse = jnp.log(jnp.maximum(jnp.sum(jnp.where(live, w * jnp.exp(z), 0.0), axis=-1), 1e-30) / n)
            out.append(sgn * (ext[..., 0] + tau * lse))
        elif metric == "coverage":
            got = 1.0 - jnp.exp(-jnp.maximum(H, 0.0) / objective.coverage_eps_m)
            out.append(jnp.sum(w * got, axis=-1) / n)
        else:                                           # a percentile: the share below its bound
            out.append(jnp.sum(w * jax.nn.sigmoid((value - H) / tau), axis=-1) / n)
    return out


def concrete_value(concrete_m3_per_m, stats: list, objective: ObjectiveSpec):
    """J of the least-concrete objective from concrete per metre and rule_stats (same leading shape):
    concrete_m3_per_m / concrete_scale_m3_per_m + w_rule sum over rules (gap / scale)^2, gap the rule's
    shortfall (0 where it holds), scale its bound for thicknesses (a relative miss) and 1 for shares."""
    J = concrete_m3_per_m / objective.concrete_scale_m3_per_m
    for (metric, op, value, tol), v in zip(objective.rules, stats):
        q = _percentile(metric)
        if q is not None:                               # the share below the bound must be <= N / 100
            gap, scale = jnp.maximum(v - q, 0.0), 1.0
        else:
            if op == "within":
                gap = jnp.maximum(jnp.abs(v - value) - tol, 0.0)
            else:
                gap = jnp.maximum(value - v, 0.0) if op == ">=" else jnp.maximum(v - value, 0.0)
            scale = abs(value) if metric != "coverage" and value else 1.0
        J = J + objective.w_rule * (gap / scale) ** 2
    return J
