"""The target-relative objective of a RUN of sections, each with its own speed schedule (docs/lining.md
"Per-section schedules and the design line").

A run of N sections: section k at y_k = y0 - sum_{j<k} dy_j (dy_j the increment after section j), its own speed
knots k_k (K,) and off-speed factor f_k; every other field is the run's. The combined layer is the sum of the
sections' layers, h = sum_k h_k (nf,) m, each from `shotsim.objective.simulate_phases` (one pass per section,
vmapped over the sections). Against a per-face target t_f (m, the design line's max(t_min, overbreak + D)) on
judged faces with weights a_f (m^2: face area, 0 off the judged window):

    excess_m3  = sum_f a_f sp(h_f - t_f)            volume above the target
    deficit_m3 = sum_f a_f sp(t_f - h_f)            volume missing below it
    below      = sum_f a_f sigmoid((t_f - h_f) / eps_s) / sum_f a_f     smooth share below target
    J = (excess_m3 + w_deficit deficit_m3) / sum_f a_f / scale_m + w_below below
        + w_share sp_s(below - share_max)

with sp(x) = eps softplus(x / eps) (eps = eps_cm / 100 m: sp(x) -> max(x, 0) as eps -> 0, smooth and safe under
grad everywhere), eps_s = share_eps_cm / 100 m the step's softness and sp_s the same hinge over share_tol (a
share). J is dimensionless (scale_m: a thickness scale, default 1 cm). The last term is what a per-section
schedule is judged by (sweeps.section_schedule): least excess at a share below target at most share_max (the
best uniform plan's smooth share), w_deficit = 0. `exact_target_metrics` gives the same quantities with the
hinges and the step exact (the reported numbers).
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from shotsim.objective import simulate_phases


@dataclasses.dataclass(frozen=True)
class TargetSpec:
    """Static settings of the target-relative objective (module docstring).

    eps_cm: softness of the volume hinges (cm, > 0). w_deficit: weight of the missing volume against the
    excess (>= 0: a face under target costs w_deficit times a face over it). w_below: weight of the smooth
    share below target. share_eps_cm: softness of the below-share step (cm, > 0). w_share: weight of the
    hinge on the share above share_max (run_objective's argument), share_tol its softness (a share, > 0).
    scale_cm: thickness scale that makes J dimensionless (cm, > 0). thickness_smooth_cm: the deposit's
    smoothing (shotsim.objective.ObjectiveSpec.thickness_smooth_cm)."""

    eps_cm: float = 1.0
    w_deficit: float = 8.0
    w_below: float = 0.0
    scale_cm: float = 1.0
    thickness_smooth_cm: float = 0.3
    share_eps_cm: float = 1.0
    w_share: float = 0.0
    share_tol: float = 0.002

    def check(self) -> "TargetSpec":
        from shotsim.params import ParamError

        if not (self.eps_cm > 0 and self.scale_cm > 0 and self.share_eps_cm > 0 and self.share_tol > 0):
            raise ParamError(f"eps_cm, share_eps_cm, share_tol and scale_cm must be > 0, got {self.eps_cm:g}, "
                             f"{self.share_eps_cm:g}, {self.share_tol:g}, {self.scale_cm:g}")
        if not (self.w_deficit >= 0 and self.w_below >= 0 and self.w_share >= 0):
            raise ParamError(f"w_deficit, w_below and w_share must be >= 0, got {self.w_deficit:g}, "
                             f"{self.w_below:g}, {self.w_share:g}")
        return self


def soft_plus(x, eps):
    """eps softplus(x / eps) (...,): max(x, 0) smoothed over eps (same units as x); finite gradient everywhere."""
    return eps * jax.nn.softplus(x / eps)


def target_terms(h, target_m, weight_m2, spec: TargetSpec, share_max=1.0):
    """The smooth terms of a layer h (..., nf) m against target_m (nf,) m on weights weight_m2 (nf,) m^2 (face
    areas of the judged faces, 0 elsewhere), the share cap share_max () (traced): dict of objective (J),
    excess_m3, deficit_m3, below (share), share_penalty (w_share's hinge), each (...,)."""
    eps = spec.eps_cm / 100.0
    d = h - target_m
    area = jnp.maximum(jnp.sum(weight_m2), 1e-12)
    excess = jnp.sum(weight_m2 * soft_plus(d, eps), axis=-1)
    deficit = jnp.sum(weight_m2 * soft_plus(-d, eps), axis=-1)
    below = jnp.sum(weight_m2 * jax.nn.sigmoid(-d / (spec.share_eps_cm / 100.0)), axis=-1) / area
    over = spec.w_share * soft_plus(below - share_max, spec.share_tol)
    J = (excess + spec.w_deficit * deficit) / area / (spec.scale_cm / 100.0) + spec.w_below * below + over
    return {"objective": J, "excess_m3": excess, "deficit_m3": deficit, "below": below, "share_penalty": over}


def exact_target_metrics(h, target_m, weight_m2) -> dict:
    """The exact numbers (float64 NumPy) of a layer h (nf,) m against target_m (nf,) m on weight_m2 (nf,) m^2:
    excess_m3 (volume above target), deficit_m3 (volume missing below it), below_share (area share of judged
    faces thinner than target), area_m2, mean_cm and mean_target_cm (area means over the judged faces)."""
    h, t, a = (np.asarray(x, np.float64) for x in (h, target_m, weight_m2))
    area = float(a.sum())
    d = h - t
    return {"excess_m3": float((a * np.maximum(d, 0.0)).sum()), "deficit_m3": float((a * np.maximum(-d, 0.0)).sum()),
            "below_share": float(a[d < 0].sum() / area) if area > 0 else float("nan"), "area_m2": area,
            "mean_cm": float(100 * (a * h).sum() / area) if area > 0 else float("nan"),
            "mean_target_cm": float(100 * (a * t).sum() / area) if area > 0 else float("nan")}


def section_arrays(base, y0, knots, off_factor, increments):
    """TrajArrays of the N sections of a run (leading axis N): base (TrajArrays of scalars, the run's), y0 () m
    of the first section, knots (N, K), off_factor (N,), increments (N - 1,) m (the gap after each section but
    the last)."""
    n = knots.shape[0]
    ys = y0 - jnp.concatenate([jnp.zeros((1,), increments.dtype), jnp.cumsum(increments)])
    tile = lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x))
    arr = jax.tree_util.tree_map(tile, base)
    return arr._replace(y0=ys, speed_knots=knots, off_speed_factor=off_factor)


def run_layer(dev, trajs, spec, *, smooth_cm: float = 0.0, smooth_end: bool = False, chunk: int | None = None):
    """(nf,) m sorted face order: the combined layer of the sections trajs (TrajArrays of (N,)), their
    single-phase layers (spec.n_phases = 1) summed; vmapped over the sections."""
    one = lambda t: simulate_phases(dev, t, spec, chunk=chunk, smooth_cm=smooth_cm, smooth_end=smooth_end)[0][0]
    return jnp.sum(jax.vmap(one)(trajs), axis=0)


def run_objective(dev, base, y0, knots, off_factor, increments, target_m, weight_m2, spec, tspec: TargetSpec, *,
                  share_max=1.0, chunk: int | None = None):
    """J () of a run of sections (section_arrays of base, y0, knots (N, K), off_factor (N,), increments (N-1,))
    against target_m (nf,) m on weight_m2 (nf,) m^2 (sorted face order) with the share cap share_max (),
    and the aux dict of target_terms. Differentiable in knots, off_factor and increments (and base's traced
    fields)."""
    trajs = section_arrays(base, y0, knots, off_factor, increments)
    h = run_layer(dev, trajs, spec, smooth_cm=tspec.thickness_smooth_cm, smooth_end=True, chunk=chunk)
    aux = target_terms(h, target_m, weight_m2, tspec, share_max)
    return aux["objective"], aux
