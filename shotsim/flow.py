"""Pump flow (docs/design.md §4.2): a square wave Q(t) = flow_high while ((t + phase) mod period) < duty*period.

Volumes come from the exact integral, never from sampling Q, so a step that straddles an on/off edge gets
exactly its share. flow_high is in L/s; volumes are returned in m^3.
"""
from __future__ import annotations

import jax.numpy as jnp

LITRE = 1e-3


def _periods_and_on_time(tau, period, duty, xp):
    """tau = k P + r: returns (k, min(r, d P)), so F = Q (k d P + min(r, d P)) without forming F."""
    k = xp.floor(tau / period)
    r = tau - k * period
    return k, xp.minimum(xp.clip(r, 0.0, period), duty * period)


def interval_volume(t0, t1, *, period, duty, flow_high, phase=0.0, xp=jnp):
    """Volume (m^3) pumped over [t0, t1] (...,). Formed from the whole periods between the ends and the
    on-time inside each end's period, never as F(t1) - F(t0): in float32 that difference loses the step
    volume against F's size on long paths (t ~ 10^4 s); this way a step is off by at most
    flow_high * ulp(t) and the volumes still add up to F exactly.

    xp: jax.numpy (traced or eager), or numpy on the host (`host_interval_volume`: float32 arrays and float32
    settings give the same bits as eager jax, one IEEE operation at a time, without compiling a program per
    array length)."""
    k1, on1 = _periods_and_on_time(t1 + phase, period, duty, xp)
    k0, on0 = _periods_and_on_time(t0 + phase, period, duty, xp)
    return flow_high * LITRE * ((k1 - k0) * duty * period + (on1 - on0))


def host_interval_volume(t0, t1, *, period: float, duty: float, flow_high: float, phase: float = 0.0):
    """`interval_volume` in numpy, in float32 as eager jax computes it with x64 off: t0, t1 (...,) s, any float
    dtype, rounded to float32 as jnp.asarray rounds them; the settings scalars, Python floats here so that numpy
    rounds them to float32 where they meet an array, as jax does with its weakly typed scalars (the same
    operations on the same float32 values: the same bits). Returns float32 (...,) m^3."""
    import numpy as np

    return interval_volume(np.asarray(t0, np.float32), np.asarray(t1, np.float32), period=float(period),
                           duty=float(duty), flow_high=float(flow_high), phase=float(phase), xp=np)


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
