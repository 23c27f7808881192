"""Pump flow (docs/design.md §4.2): a square wave Q(t) = flow_high while ((t + phase) mod period) < duty*period.

Volumes come from the exact integral, never from sampling Q, so a step that straddles an on/off edge gets
exactly its share. flow_high is in L/s; volumes are returned in m^3.
"""
from __future__ import annotations

import jax.numpy as jnp

LITRE = 1e-3


def _periods_and_on_time(tau, period, duty):
    """tau = k P + r: returns (k, min(r, d P)), so F = Q (k d P + min(r, d P)) without forming F."""
    k = jnp.floor(tau / period)
    r = tau - k * period
    return k, jnp.minimum(jnp.clip(r, 0.0, period), duty * period)


def interval_volume(t0, t1, *, period, duty, flow_high, phase=0.0):
    """Volume (m^3) pumped over [t0, t1] (...,). Formed from the whole periods between the ends and the
    on-time inside each end's period, never as F(t1) - F(t0): in float32 that difference loses the step
    volume against F's size on long paths (t ~ 10^4 s); this way a step is off by at most
    flow_high * ulp(t) and the volumes still add up to F exactly."""
    k1, on1 = _periods_and_on_time(t1 + phase, period, duty)
    k0, on0 = _periods_and_on_time(t0 + phase, period, duty)
    return flow_high * LITRE * ((k1 - k0) * duty * period + (on1 - on0))


def flow_integral(t, *, period, duty, flow_high, phase=0.0):
    """Volume (m^3) pumped over [0, t]. t: (...,) s; the flow settings broadcast against it."""
    return interval_volume(jnp.zeros_like(t), t, period=period, duty=duty, flow_high=flow_high, phase=phase)


def step_volumes(n_steps: int, *, dt, period, duty, flow_high, phase=0.0):
    """(n_steps,) m^3 sprayed in steps i = 1..n_steps: V_i = F(i dt) - F((i-1) dt); (n_steps, K) for
    phases (K,) (one column per pump phase)."""
    t = jnp.arange(n_steps + 1, dtype=jnp.result_type(float)) * dt
    t = t.reshape((-1,) + (1,) * jnp.ndim(phase))
    return interval_volume(t[:-1], t[1:], period=period, duty=duty, flow_high=flow_high, phase=phase)


def flow_rate(t, *, period, duty, flow_high, phase=0.0):
    """Q(t) in m^3/s (for plots and tests)."""
    tau = jnp.mod(t + phase, period)
    return jnp.where(tau < duty * period, flow_high * LITRE, 0.0)
