"""Calibrate the spray parameters on a measured layer (`shotsim calibrate`, docs/calibrate.md): the executed run's
steps, the measured thickness per face with its standard error, a fit of shotsim.calibrate's weighted least
squares (Levenberg-Marquardt on its Jacobian, or optax L-BFGS), the identifiability at the optimum, and a
hold-out validation per m².

    steps = run_steps(run_dir)                        # RunSteps: scene, the executed steps, the trajectory
    meas = read_measured(measured_dir, steps.scene)   # Measured: thickness, sigma, mask (mesh face order)
    fit = fit_params(sim, steps, meas)                 # Fit: values, se, corr, held, iterations

Fitting works in shotsim.calibrate's scaled coordinates z; each iterate is projected into BOUNDS (a rebound in
[0, 1], efficiency and spread positive and the spread inside the kernel's window). A parameter the data cannot
separate from another, or do not determine, is held at its prior (shotsim.calibrate.unidentifiable at the prior,
and again at the optimum).
"""
from __future__ import annotations

import functools
import json
import os
from typing import NamedTuple

import jax
import numpy as np

from shotsim import calibrate as cal
from shotsim.calibrate import predict_layer
from shotsim.errors import InputError
from shotsim.model import PARAM_DEFAULTS, SprayModel, SprayParams

BOUNDS = {"efficiency": (0.05, 2.0), "spread": (0.5, None), "rebound_base": (0.0, 1.0), "rebound_zone": (0.0, 1.0),
          "rebound_beta": (0.0, 1.0), "rebound_concrete": (0.0, 1.0)}
FIT_MAX_SPREAD = 1.3          # the widest spread the fit may reach (the calibration kernel's window)
MAX_ITER = 60
GRAD_TOL = 1e-6               # L-BFGS: stop when the gradient norm of the per-face loss falls below this
GN_RTOL = 1e-7                # Gauss-Newton: stop when a step lowers the loss by less than this share
METHODS = ("gauss-newton", "lbfgs")


class CalibrationError(InputError):
    """A measured layer or a run that cannot be calibrated on (one line)."""


class RunSteps(NamedTuple):
    """An executed run's deposition steps: scene (shotsim Scene), mesh_info (metrics.json's mesh), traj
    (Trajectory), steps (shotsim.executed.ExecutedSteps), log (path)."""
    scene: object
    mesh_info: dict
    traj: object
    steps: object
    log: str


class Measured(NamedTuple):
    """thickness_m, sigma_m: (nf,) float64 m mesh order (NaN: unmeasured); mask (nf,) bool the faces fitted;
    y_m (nf,) centroid chainage; area_m2 (nf,); judged (nf,) bool the faces the measurement judged (its
    --y-range and wall; None: all)."""
    thickness_m: np.ndarray
    sigma_m: np.ndarray
    mask: np.ndarray
    y_m: np.ndarray
    area_m2: np.ndarray
    judged: np.ndarray | None = None


def _json(path: str, what: str) -> dict:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except OSError:
        raise CalibrationError(f"{path}: no {what} (is the directory right?)") from None
    except ValueError as e:
        raise CalibrationError(f"{path}: not JSON ({e})") from None


def run_steps(run_dir: str, *, say=None) -> RunSteps:
    """The executed run of RUN_DIR (a `shotsim simulate --executed LOG` output: metrics.json, executed/
    metrics.json naming the log): its scene and the steps of its log (shotsim.executed). CalibrationError for a
    directory without an executed run or a log without steps."""
    from planner.scene_cache import load_scene_for
    from robot_link.emulator import read_log
    from shotsim import Trajectory
    from shotsim.executed import executed_steps

    top = _json(os.path.join(run_dir, "metrics.json"), "run metrics.json")
    ex = _json(os.path.join(run_dir, "executed", "metrics.json"), "executed run (simulate --executed LOG)")
    log_path = ex.get("log")
    if not isinstance(log_path, str) or not os.path.isfile(log_path):
        raise CalibrationError(f"{run_dir}: the executed run's log {log_path!r} is missing")
    mesh = top.get("mesh", {})
    mesh_path = mesh.get("path") if os.path.isfile(str(mesh.get("path"))) else os.path.join(run_dir, "mesh.ply")
    scene, info = load_scene_for(mesh_path, mesh.get("units", "m"), say=say)
    traj = Trajectory.from_dict(ex.get("params", top.get("params", {})))
    log = read_log(log_path)
    if log["t_s"].shape[0] < 2:
        raise CalibrationError(f"{log_path}: the executed log has no steps")
    steps = executed_steps(log["t_s"], log["tcp"], log["axis"], log["spray"], dt=traj.dt, period=traj.period,
                           duty=traj.duty, flow_high=traj.flow_high, phase=traj.phase, pump=log.get("pump"),
                           rate=log.get("pump_rate"))
    if not np.any(steps.volume > 0):
        raise CalibrationError(f"{log_path}: the executed log has no sprayed steps")
    return RunSteps(scene, info, traj, steps, log_path)


def read_measured(measured_dir: str, scene, *, tol_m: float = 1e-3) -> Measured:
    """The measured layer of `shotsim measure`'s DIR/thickness.parquet on the run's scene: its faces must be the
    scene's (same count, centroids within tol_m), else CalibrationError. Fitted: the faces flagged measured with
    a finite thickness and sigma; judged: its `judged` column (every face without one)."""
    import pyarrow.parquet as pq

    path = os.path.join(measured_dir, "thickness.parquet")
    if not os.path.isfile(path):
        raise CalibrationError(f"{measured_dir}: no thickness.parquet (the output of shotsim measure)")
    t = pq.read_table(path).to_pydict()
    need = ("centroid_x_m", "centroid_y_m", "centroid_z_m", "thickness_m", "sigma_m", "flag", "area_m2")
    missing = [c for c in need if c not in t]
    if missing:
        raise CalibrationError(f"{path}: missing column(s) {', '.join(missing)}")
    cen = np.stack([np.asarray(t[c], np.float64) for c in need[:3]], axis=1)
    if cen.shape[0] != scene.n_faces:
        raise CalibrationError(f"{path}: the measured layer has {cen.shape[0]} faces but the run's mesh has "
                               f"{scene.n_faces}: measure on the run's mesh (shotsim measure --mesh RUN_DIR/mesh.ply)")
    off = float(np.max(np.linalg.norm(cen - scene.face_centroids, axis=1)))
    if not off <= tol_m:
        raise CalibrationError(f"{path}: the measured faces are not the run's mesh faces (centroids off by up to "
                               f"{off * 1000:.1f} mm): measure on the run's mesh")
    th = np.asarray([np.nan if v is None else v for v in t["thickness_m"]], np.float64)
    sg = np.asarray([np.nan if v is None else v for v in t["sigma_m"]], np.float64)
    mask = (np.asarray(t["flag"]) == "measured") & np.isfinite(th) & np.isfinite(sg)
    if not mask.any():
        raise CalibrationError(f"{path}: no measured face to calibrate on")
    judged = np.asarray(t["judged"], bool) if "judged" in t else np.ones(cen.shape[0], bool)
    return Measured(th, sg, mask, cen[:, 1], np.asarray(t["area_m2"], np.float64), judged)


def calib_data(sim, steps, thickness_m, sigma_m, mask, layer0_m=None):
    """shotsim.calibrate.CalibData on sim's scene (sorted order) of mesh-order arrays; layer0_m (nf,) m or None."""
    import jax.numpy as jnp

    from shotsim.device import to_sorted_order

    tcp, axis, vol = cal.pad_steps(steps.tcp, steps.axis, steps.volume)
    w = np.where(mask, 1.0 / np.maximum(np.nan_to_num(sigma_m, nan=1.0), cal.SIGMA_FLOOR_M) ** 2, 0.0)
    t = np.where(mask, np.nan_to_num(thickness_m), 0.0)
    l0 = np.zeros(sim.scene.n_faces) if layer0_m is None else np.asarray(layer0_m, np.float64)
    f32 = lambda a: jnp.asarray(to_sorted_order(sim.dev, a), jnp.float32)
    return cal.CalibData(jnp.asarray(tcp), jnp.asarray(axis), jnp.asarray(vol), f32(t), f32(w), f32(l0))


class Fit(NamedTuple):
    """A calibration: params (SprayParams, float64 leaves: the prior with the fitted values), values {name: value}
    of every FITTED parameter (held ones at the prior), free (names fitted), se {name: standard error} and
    corr {name: {name: correlation}} of the free ones, held {name: reason}, chi2_reduced, loss_trace (per-face
    loss per iteration), iterations, n_faces (faces fitted), jacobians (points where the model's Jacobian was
    evaluated: one forward pass per parameter each; the checks and the covariance reuse the solver's)."""
    params: SprayParams
    values: dict
    free: tuple
    se: dict
    corr: dict
    held: dict
    chi2_reduced: float
    loss_trace: list
    iterations: int
    n_faces: int
    jacobians: int


def _bounds(prior, model) -> tuple:
    """(lo (6,), hi (6,)) of z for BOUNDS (the spread's upper bound the model's max_spread)."""
    lo = np.array([(BOUNDS[n][0] - float(getattr(prior, n))) / cal.SCALE[n] for n in cal.FITTED])
    hi = np.array([((BOUNDS[n][1] if BOUNDS[n][1] is not None else model.max_spread) - float(getattr(prior, n)))
                   / cal.SCALE[n] for n in cal.FITTED])
    return lo, hi


@functools.cache
def _optimiser():
    import optax

    return optax.lbfgs()


@functools.partial(jax.jit, static_argnames=("lay",))
def _lbfgs_step(z, state, dev, data, prior, free, n_faces, *, lay):
    """One optax L-BFGS step (zoom line search) on the per-face loss over the free coordinates (free (6,) 0/1)."""
    import jax
    import optax

    f = lambda zz: cal.loss(zz * free, dev, lay, data, prior) / n_faces
    v, g = jax.value_and_grad(f)(z)
    g = g * free
    upd, state = _optimiser().update(g, state, z, value=v, grad=g, value_fn=f)
    return optax.apply_updates(z, upd), state, v, g


def _lbfgs(sim, jac: _Jacobian, free_names, z0, n_faces: int, max_iter: int):
    """optax L-BFGS from z0 (6,) with the coordinates not in free_names fixed: (z (6,), loss trace)."""
    import jax.numpy as jnp

    data, prior = jac.data, jac.prior
    free = jnp.asarray([1.0 if n in free_names else 0.0 for n in cal.FITTED], jnp.float32)
    lo, hi = _bounds(prior, sim.layout.model)
    z = jnp.asarray(z0, jnp.float32) * free
    state = _optimiser().init(z)
    trace = []
    for _ in range(max_iter):
        z_new, state, v, g = _lbfgs_step(z, state, sim.dev, data, prior, free, jnp.float32(n_faces), lay=sim.layout)
        trace.append(float(v))
        z_new = jnp.asarray(np.clip(np.asarray(z_new, np.float64), lo, hi), jnp.float32)
        if float(jnp.linalg.norm(g)) < GRAD_TOL or np.allclose(np.asarray(z_new), np.asarray(z), rtol=0, atol=1e-7):
            break
        z = z_new
    return np.asarray(z, np.float64), trace


class _Jacobian:
    """The weighted residuals and their Jacobian in z (shotsim.calibrate.jacobian, all six columns) at a point
    z (6,): float64 (r (nf,), J (nf, 6)). The last MEMO_POINTS points are kept: the identifiability checks and
    the covariance ask for the points the solver evaluated (its start, the prior; its end, the optimum)."""

    MEMO_POINTS = 8

    def __init__(self, sim, data, prior):
        self.sim, self.data, self.prior = sim, data, prior
        self.memo, self.evaluations = {}, 0          # float32 bytes of z -> (r, J), oldest first

    def __call__(self, z):
        import jax.numpy as jnp

        z32 = np.asarray(z, np.float32)
        key = z32.tobytes()
        if key in self.memo:
            self.memo[key] = self.memo.pop(key)      # the newest again
        else:
            self.evaluations += 1
            r, J = cal.jacobian(jnp.asarray(z32), self.sim.dev, self.data, self.prior, lay=self.sim.layout)
            self.memo[key] = (np.asarray(r, np.float64), np.asarray(J, np.float64))
            if len(self.memo) > self.MEMO_POINTS:
                del self.memo[next(iter(self.memo))]
        return self.memo[key]


def _gauss_newton(sim, jac: _Jacobian, free_names, z0, n_faces: int, max_iter: int):
    """Levenberg-Marquardt on the weighted residuals from z0 (6,) with the coordinates not in free_names fixed,
    each step from the Jacobian (forward mode) the identifiability uses: (z (6,), per-face loss trace)."""
    cols = [cal.FITTED.index(n) for n in free_names]
    lo, hi = _bounds(jac.prior, sim.layout.model)
    z = np.asarray(z0, np.float64).copy()
    r, J = jac(z)
    cost, lam, trace = 0.5 * float(r @ r), 1e-3, []
    for _ in range(max_iter):
        trace.append(cost / n_faces)
        A, g = J[:, cols].T @ J[:, cols], J[:, cols].T @ r
        z_try = z.copy()
        z_try[cols] += np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -g)
        z_try = np.clip(z_try, lo, hi)
        r_try, J_try = jac(z_try)
        c_try = 0.5 * float(r_try @ r_try)
        if c_try < cost:
            done = cost - c_try <= GN_RTOL * cost
            z, r, J, cost, lam = z_try, r_try, J_try, c_try, max(lam / 10, 1e-9)
            if done:
                break
        else:
            lam *= 10
            if lam > 1e6:
                break
    trace.append(cost / n_faces)
    return z, trace


def _identify(jac: _Jacobian, names, z, n_faces: int) -> dict:
    """shotsim.calibrate.unidentifiable over `names` at z (6,)."""
    r, J = jac(z)
    cols = [cal.FITTED.index(n) for n in names]
    return cal.unidentifiable(J[:, cols], r, n_faces, tuple(names))


def fit_params(sim, steps, meas: Measured, *, prior: SprayParams | None = None, fitted=cal.FITTED, mask=None,
               layer0_m=None, max_iter: int = MAX_ITER, method: str = "gauss-newton") -> Fit:
    """Fit `fitted` (shotsim.calibrate.FITTED names) on sim's scene to the measured layer over meas.mask (and
    `mask` (nf,) bool where given: the training faces), from the prior (default SprayParams.of()). method:
    "gauss-newton" (Levenberg-Marquardt on the forward-mode Jacobian: one compilation, serves the
    identifiability too) or "lbfgs" (optax L-BFGS with its zoom line search on the reverse-mode gradient). sim's
    SprayModel must have max_spread >= the spreads tried (FIT_MAX_SPREAD: `calibration_model`)."""
    if method not in METHODS:
        raise CalibrationError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    solve = _gauss_newton if method == "gauss-newton" else _lbfgs
    prior = prior if prior is not None else SprayParams.of()
    prior = SprayParams.of(**{k: np.asarray(getattr(prior, k)) for k in PARAM_DEFAULTS})
    use = meas.mask if mask is None else (meas.mask & mask)
    n = int(use.sum())
    if n < 2 * len(fitted):
        raise CalibrationError(f"only {n} measured faces to fit {len(fitted)} parameters on")
    data = calib_data(sim, steps, meas.thickness_m, meas.sigma_m, use, layer0_m)
    jac = _Jacobian(sim, data, prior)
    held = {k: "not fitted" for k in cal.FITTED if k not in fitted}
    held.update(_identify(jac, fitted, np.zeros(6), n))
    trace, z = [], np.zeros(6)
    for _ in range(3):                         # fit, check at the optimum, refit if a parameter drops out
        free = tuple(p for p in cal.FITTED if p not in held)
        z, tr = solve(sim, jac, free, z, n, max_iter)
        trace += tr
        more = _identify(jac, free, z, n)
        if not more:
            break
        held.update({k: v + " at the optimum" for k, v in more.items()})
    free = tuple(p for p in cal.FITTED if p not in held)
    z = z * np.array([p in free for p in cal.FITTED])
    r, J = jac(z)
    cols = [cal.FITTED.index(p) for p in free]
    se, corr, s2 = cal.covariance(J[:, cols], r, n, free)
    values = cal.fitted_values(z, prior)
    params = SprayParams.of(thickness_coeffs=np.asarray(prior.thickness_coeffs), **values)
    return Fit(params, values, free, dict(zip(free, map(float, se))),
               {a: {b: float(corr[i, j]) for j, b in enumerate(free)} for i, a in enumerate(free)},
               held, float(s2), trace, len(trace), n, jac.evaluations)


def calibration_model(base: SprayModel | None = None) -> SprayModel:
    """The SprayModel the fit runs with: base's with max_spread FIT_MAX_SPREAD (its window holds every spread
    tried)."""
    import dataclasses

    base = base or SprayModel()
    return dataclasses.replace(base, max_spread=max(base.max_spread, FIT_MAX_SPREAD))


def fitted_model(base: SprayModel, params: SprayParams) -> SprayModel:
    """The SprayModel model.json records for params: base's, with max_spread the fitted spread rounded up to
    0.05 where it is wider than base's (the kernels of every command sized for it, no wider)."""
    import dataclasses
    import math

    s = float(np.asarray(params.spread))
    need = math.ceil(s / 0.05 - 1e-9) * 0.05
    return dataclasses.replace(base, max_spread=round(max(base.max_spread, need), 2))


def cell_errors(scene, predicted_m, measured_m, mask) -> dict:
    """The per-m² error of a predicted layer against a measured one over the faces in mask (nf,) bool: both averaged
    over the 1 m² cells of planner.layer_cells; |difference| of the cell means in mm: mean, p50, p95, max, and
    the cell count."""
    from planner.layer_cells import cell_layer, face_chart

    chart = face_chart(scene.face_centroids, scene.axis_xz)
    areas = scene.face_areas
    a = cell_layer(np.where(mask, predicted_m, np.nan), areas, chart, mask=mask)
    b = cell_layer(np.where(mask, measured_m, np.nan), areas, chart, mask=mask)
    d = np.abs(a.mean_m - b.mean_m) * 1000.0
    d = d[np.isfinite(d)]
    if d.size == 0:
        return {"cells": 0, "mean_mm": None, "p50_mm": None, "p95_mm": None, "max_mm": None}
    return {"cells": int(d.size), "mean_mm": float(d.mean()), "p50_mm": float(np.percentile(d, 50)),
            "p95_mm": float(np.percentile(d, 95)), "max_mm": float(d.max())}


def holdout(sim, steps, meas: Measured, *, prior: SprayParams | None = None, n_folds: int = 2,
            layer0_m=None, method: str = "gauss-newton") -> dict:
    """Fit on all but one of n_folds contiguous chainage bands of the sprayed, measured faces, predict the band
    left out; per fold the band (y m), the fitted values and the per-m² error (cell_errors) of the fitted and
    of the prior model on the band."""
    prior = prior if prior is not None else SprayParams.of()
    y = meas.y_m[meas.mask & (np.nan_to_num(meas.thickness_m) > 0.005)]
    if y.size == 0:
        raise CalibrationError("no sprayed measured face to validate on")
    edges = np.linspace(y.min(), y.max(), n_folds + 1)
    edges[-1] += 1e-9
    h_prior = predict_layer(sim, steps, prior, layer0_m)
    folds = []
    for k in range(n_folds):
        test = (meas.y_m >= edges[k]) & (meas.y_m < edges[k + 1]) & meas.mask
        f = fit_params(sim, steps, meas, prior=prior, mask=~test, layer0_m=layer0_m, method=method)
        h = predict_layer(sim, steps, f.params, layer0_m)
        folds.append({"y_m": [float(edges[k]), float(edges[k + 1])], "values": f.values, "held": sorted(f.held),
                      "fitted": cell_errors(sim.scene, h, meas.thickness_m, test),
                      "prior": cell_errors(sim.scene, h_prior, meas.thickness_m, test)})
    return {"folds": folds}


class Calibration(NamedTuple):
    """`calibrate_dir`'s result: doc (calibration.json's report), fit (Fit), run (RunSteps), sim (the calibration
    Simulator, prior params), fitted_m, prior_m ((nf,) m mesh order: the run predicted with the fit, the prior)."""
    doc: dict
    fit: Fit
    run: RunSteps
    sim: object
    fitted_m: np.ndarray
    prior_m: np.ndarray


def calibrate_dir(run_dir: str, measured_dir: str, out_dir: str, *, model: SprayModel | None = None,
                  prior: SprayParams | None = None, method: str = "gauss-newton", folds: int | None = 2,
                  steps: RunSteps | None = None, say=None) -> Calibration:
    """`shotsim calibrate`: fit the executed run of run_dir (`run_steps`, or `steps` where already read) to the
    measured layer of measured_dir (`read_measured`) from the prior (model, prior: default the built-in ones),
    predict the run with the fit and with the prior (per-m² errors: `cell_errors`), validate on `folds`
    chainage bands (None: no validation), and write out_dir/model.json (shotsim.model_file, its `calibration`
    the report) and calibration.json (the report with the loss trace) last."""
    import time

    from results.export import write_json
    from shotsim import Simulator
    from shotsim.model_file import model_document

    model = model if model is not None else SprayModel()
    prior = prior if prior is not None else SprayParams.of()
    t0 = time.perf_counter()
    rs = steps if steps is not None else run_steps(run_dir, say=say)
    meas = read_measured(measured_dir, rs.scene)
    sim = Simulator(rs.scene, calibration_model(model), params=prior)
    fit = fit_params(sim, rs.steps, meas, prior=prior, method=method)
    h_fit, h_prior = (predict_layer(sim, rs.steps, p) for p in (fit.params, prior))
    fit_doc = {k: getattr(fit, k) for k in ("values", "free", "se", "corr", "held", "chi2_reduced", "iterations",
                                            "n_faces", "jacobians")}
    doc = {"measured": os.path.abspath(measured_dir), "run": os.path.abspath(run_dir), "log": rs.log,
           "fit": fit_doc,
           "in_sample": {"fitted": cell_errors(rs.scene, h_fit, meas.thickness_m, meas.mask),
                         "prior": cell_errors(rs.scene, h_prior, meas.thickness_m, meas.mask)},
           "validation": None if folds is None else holdout(sim, rs.steps, meas, prior=prior, n_folds=max(folds, 2),
                                                            method=method)}
    doc["calibrate_s"] = time.perf_counter() - t0
    os.makedirs(out_dir, exist_ok=True)
    write_json(os.path.join(out_dir, "model.json"), model_document(fitted_model(model, fit.params), fit.params,
                                                                   calibration=doc))
    write_json(os.path.join(out_dir, "calibration.json"), dict(doc, loss_trace=fit.loss_trace))
    return Calibration(doc, fit, rs, sim, h_fit, h_prior)
