"""Calibration of the spray parameters from a measured layer: the forward model, the weighted residuals, their
Jacobian and the Fisher information (jax + numpy; the optimiser that drives it is sweeps.calibrate).

The fitted parameters (`FITTED`) are SprayParams fields; the optimiser works in the scaled coordinates
z = (p - prior) / SCALE (so that every coordinate moves by about 1 over its plausible range and the Fisher matrix
is well conditioned); `held` coordinates stay at their prior (z = 0).

Forward model, `layered_heightmap`: the steps of an executed (or planned) run deposited in n_blocks consecutive
blocks of equal step count, each block seeing the layer the blocks before it left (SprayParams.rebound_concrete
acts on it, shotsim.model's formula) over an optional layer already on the wall. With rebound_concrete = 0 the
heightmap is that of one shotsim.kernel.deposit call up to float32 summation order.

Residuals: r_f = sqrt(w_f) (h_f(p) - t_f) over the faces in sorted order, w_f = 1 / sigma_f^2 for a measured face
(sigma floored at SIGMA_FLOOR_M) and 0 elsewhere; loss = 0.5 sum r^2. The Fisher (Gauss-Newton) matrix in z is
F = J^T J with J = dr/dz; the covariance is s^2 F^-1 with s^2 = sum r^2 / (n - k) the reduced chi-square.
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from shotsim.kernel import deposit_steps
from shotsim.model import SprayParams

FITTED = ("efficiency", "spread", "rebound_base", "rebound_zone", "rebound_beta", "rebound_concrete")
SCALE = {"efficiency": 1.0, "spread": 1.0, "rebound_base": 0.1, "rebound_zone": 0.15, "rebound_beta": 0.25,
         "rebound_concrete": 0.1}
# Which of two parameters the data cannot separate is held at its prior: the later one in this order.
PRIORITY = ("efficiency", "spread", "rebound_zone", "rebound_beta", "rebound_concrete", "rebound_base")
SIGMA_FLOOR_M = 0.0005       # the smallest per-face standard error trusted (m)
CORR_LIMIT = 0.98            # |correlation| above which two parameters are not separable
REL_SE_LIMIT = 0.1            # a standard error above this many SCALE units: the data do not determine it
N_BLOCKS = 8                 # blocks of the layered forward model


class CalibData(NamedTuple):
    """The data of one calibration, device-ready (sorted face order of the DeviceScene).

    tcp, axis: (N, 3) float32 m / unit, the steps (N a multiple of the block count; padding steps have volume 0);
    volume: (N,) float32 m^3; thickness: (nf,) float32 m the measured layer (0 where unmeasured); weight: (nf,)
    float32 1/m^2 (0: not in the fit); layer0: (nf,) float32 m the layer on the wall before the run."""
    tcp: jax.Array
    axis: jax.Array
    volume: jax.Array
    thickness: jax.Array
    weight: jax.Array
    layer0: jax.Array


def pad_steps(tcp, axis, volume, n_blocks: int = N_BLOCKS, multiple: int = 256):
    """Steps padded to a multiple of n_blocks * multiple (repeat the last step, volume 0): float32 arrays."""
    tcp, axis, volume = (np.asarray(a, np.float64) for a in (tcp, axis, volume))
    m = tcp.shape[0]
    q = n_blocks * multiple
    size = max(-(-m // q) * q, q)
    pad = size - m
    return (np.concatenate([tcp, np.repeat(tcp[-1:], pad, 0)]).astype(np.float32),
            np.concatenate([axis, np.repeat(axis[-1:], pad, 0)]).astype(np.float32),
            np.concatenate([volume, np.zeros(pad)]).astype(np.float32))


def layered_heightmap(dev, lay, tcp, axis, volume, layer0, *, n_blocks: int = N_BLOCKS):
    """(nf,) m sorted order: the layer the steps add on top of layer0 (nf,) m, deposited in n_blocks blocks, each
    block over the layer the earlier ones left (module docstring). tcp, axis (N, 3); volume (N,); N a multiple
    of n_blocks. Differentiable in dev.params (forward and reverse: each block is a scan)."""
    n = tcp.shape[0] // n_blocks
    blocks = (tcp.reshape(n_blocks, n, 3), axis.reshape(n_blocks, n, 3), volume.reshape(n_blocks, n))

    def body(h, x):
        p, a, v = x
        dh = deposit_steps(dev, lay, p, a, v, layer0=layer0 + h, remat=True)[0, 0]
        return h + dh, None

    h, _ = jax.lax.scan(body, jnp.zeros_like(layer0), blocks)
    return h


def params_at(z, prior: SprayParams, fitted=FITTED) -> SprayParams:
    """SprayParams with the fitted fields at prior + SCALE z (z (k,) in `fitted` order), the rest the prior's."""
    import dataclasses

    vals = {name: jnp.asarray(getattr(prior, name), jnp.float32) + SCALE[name] * z[i]
            for i, name in enumerate(fitted)}
    return dataclasses.replace(prior, **vals)


def residuals(z, dev, lay, data: CalibData, prior: SprayParams, *, fitted=FITTED, n_blocks: int = N_BLOCKS):
    """(nf,) the weighted residuals sqrt(w) (h(prior + SCALE z) - t) (module docstring)."""
    d = dev.with_params(params_at(z, prior, fitted))
    h = layered_heightmap(d, lay, data.tcp, data.axis, data.volume, data.layer0, n_blocks=n_blocks)
    return jnp.sqrt(data.weight) * (h - data.thickness)


def loss(z, dev, lay, data, prior, *, fitted=FITTED, n_blocks: int = N_BLOCKS):
    """() 0.5 sum of the squared weighted residuals."""
    r = residuals(z, dev, lay, data, prior, fitted=fitted, n_blocks=n_blocks)
    return 0.5 * jnp.sum(r * r)


@functools.partial(jax.jit, static_argnames=("lay", "fitted", "n_blocks"))
def loss_and_grad(z, dev, data, prior, *, lay, fitted=FITTED, n_blocks: int = N_BLOCKS):
    """(loss (), gradient (k,)) in z."""
    return jax.value_and_grad(loss)(z, dev, lay, data, prior, fitted=fitted, n_blocks=n_blocks)


@functools.partial(jax.jit, static_argnames=("lay", "fitted", "n_blocks"))
def jacobian(z, dev, data, prior, *, lay, fitted=FITTED, n_blocks: int = N_BLOCKS):
    """(r (nf,), J (nf, k)): the weighted residuals and their Jacobian in z (forward mode, one pass per
    parameter)."""
    f = lambda zz: residuals(zz, dev, lay, data, prior, fitted=fitted, n_blocks=n_blocks)
    return f(z), jax.jacfwd(f)(z)


@functools.partial(jax.jit, static_argnames=("lay", "n_blocks"))
def predict(dev, tcp, axis, volume, layer0, *, lay, n_blocks: int = N_BLOCKS):
    """(nf,) m sorted order: the layered forward model at dev.params (jitted layered_heightmap)."""
    return layered_heightmap(dev, lay, tcp, axis, volume, layer0, n_blocks=n_blocks)


def predict_layer(sim, steps, params: SprayParams, layer0_m=None) -> np.ndarray:
    """(nf,) float64 m mesh order: the layer the steps add with params (the layered forward model,
    over layer0_m (nf,) m or bare rock)."""
    from shotsim.device import device_params, to_sorted_order

    tcp, axis, vol = pad_steps(steps.tcp, steps.axis, steps.volume)
    l0 = np.zeros(sim.scene.n_faces) if layer0_m is None else np.asarray(layer0_m, np.float64)
    dev = sim.dev.with_params(device_params(params))
    h = predict(dev, jnp.asarray(tcp), jnp.asarray(axis), jnp.asarray(vol),
                    jnp.asarray(to_sorted_order(sim.dev, l0), jnp.float32), lay=sim.layout)
    return np.asarray(sim.to_mesh_order(h), np.float64)


@functools.partial(jax.jit, static_argnames=("lay", "n_sets"))
def _deposit_sets(dev, tcp, axis, volumes, owner, layer0, *, lay, n_sets: int):
    return deposit_steps(dev, lay, tcp, axis, volumes, owner, n_sets, layer0=layer0)


def deposit_sets(sim, tcp, axis, volumes, owner, n_sets: int, params: SprayParams, layer0_m=None, *,
                 group: int = 32) -> list:
    """The layers of sets of steps, each deposited alone over layer0_m (nf,) m mesh order (bare rock: None;
    its rebound on concrete, one block: the steps do not see each other's deposit) with params: the basis of a
    layer linear in each set's volume. tcp, axis: (N, 3) m / unit; volumes: (N, P) m^3, P volume columns per
    step (each its own layer); owner: (N,) int in [0, n_sets), nondecreasing is cheapest. Deposited `group`
    sets per call (one compiled program per padded step count). Returns [(faces (q,) int mesh order, values
    (q, n, P) float32 m)] per group of n <= group consecutive sets, the faces any of them reaches."""
    from shotsim.device import device_params, to_sorted_order

    volumes = np.asarray(volumes, np.float64).reshape(len(owner), -1)
    owner = np.asarray(owner, np.int64)
    l0 = np.zeros(sim.scene.n_faces) if layer0_m is None else np.asarray(layer0_m, np.float64)
    dev = sim.dev.with_params(device_params(params))
    layer0 = jnp.asarray(to_sorted_order(sim.dev, l0), jnp.float32)
    out = []
    for g0 in range(0, int(n_sets), group):
        sel = np.flatnonzero((owner >= g0) & (owner < g0 + group))
        n = min(group, int(n_sets) - g0)
        if sel.size == 0:
            out.append((np.zeros(0, np.int64), np.zeros((0, n, volumes.shape[1]), np.float32)))
            continue
        size = sim.padded(sel.size)
        take = np.concatenate([sel, np.repeat(sel[-1:], size - sel.size)])
        vol = np.where((np.arange(size) < sel.size)[:, None], volumes[take], 0.0)
        h = _deposit_sets(dev, jnp.asarray(tcp[take], jnp.float32), jnp.asarray(axis[take], jnp.float32),
                          jnp.asarray(vol, jnp.float32), jnp.asarray(owner[take] - g0, jnp.int32), layer0,
                          lay=sim.layout, n_sets=group)
        h = np.moveaxis(sim.to_mesh_order(h), -1, 0)[:, :n]                 # (nf, n, P)
        faces = np.flatnonzero(np.any(h != 0, axis=(1, 2)))
        out.append((faces, h[faces]))
    return out


def covariance(J, r, n_data: int, fitted) -> tuple:
    """(se (k,) in the parameters' units, corr (k, k), chi2_reduced) from the Jacobian J (nf, k) in z and the
    residuals r (nf,) at the optimum; n_data: the measured faces. float64 numpy; a singular F gives inf se."""
    J, r = np.asarray(J, np.float64), np.asarray(r, np.float64)
    k = J.shape[1]
    s2 = float(r @ r) / max(n_data - k, 1)
    F = J.T @ J
    cov = np.linalg.pinv(F, rcond=1e-12, hermitian=True) * s2
    d = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = cov / np.outer(d, d)
    if np.linalg.matrix_rank(F, hermitian=True) < k:
        d = np.where(np.diag(F) > 0, d, np.inf)
    scale = np.array([SCALE[n] for n in fitted])
    return d * scale, np.clip(np.nan_to_num(corr), -1.0, 1.0), s2


def unidentifiable(J, r, n_data: int, fitted) -> dict:
    """{name: reason} of the parameters to hold at their prior: greedily, while two free parameters correlate
    above CORR_LIMIT, the one later in PRIORITY; then any whose standard error exceeds REL_SE_LIMIT SCALE units."""
    free = list(fitted)
    cols = {n: i for i, n in enumerate(fitted)}
    held = {}
    while len(free) > 1:
        se, corr, _ = covariance(J[:, [cols[n] for n in free]], r, n_data, free)
        a = np.abs(corr)
        np.fill_diagonal(a, 0.0)
        i, j = np.unravel_index(np.argmax(a), a.shape)
        if a[i, j] <= CORR_LIMIT:
            break
        drop = max(free[i], free[j], key=PRIORITY.index)
        other = free[j] if drop == free[i] else free[i]
        held[drop] = f"not separable from {other} (correlation {corr[i, j]:+.3f})"
        free.remove(drop)
    se, _, _ = covariance(J[:, [cols[n] for n in free]], r, n_data, free)
    for n, s in zip(list(free), se):
        if not s / SCALE[n] <= REL_SE_LIMIT:
            held[n] = f"not determined by the data (standard error {s:.3g})"
            free.remove(n)
    return held


def fitted_values(z, prior: SprayParams, fitted=FITTED) -> dict:
    """{name: value} float of the fitted fields at z."""
    return {n: float(np.asarray(getattr(prior, n), np.float64)) + SCALE[n] * float(z[i]) for i, n in enumerate(fitted)}


__all__ = ["FITTED", "SCALE", "PRIORITY", "CalibData", "pad_steps", "layered_heightmap",
           "params_at", "residuals", "loss", "loss_and_grad", "jacobian", "predict", "predict_layer", "covariance", "unidentifiable",
           "fitted_values"]
