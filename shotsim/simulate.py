"""One trajectory family end to end: path -> resampled steps -> flow -> deposit -> metrics.

Jitted entry points take the traced TrajArrays and ONE static `SimSpec`. `simulate_one` runs one set;
`simulate_many` a batch of one path type split over local devices, each device's sets' steps concatenated
(the work is the real step count, not batch * max(T)). `Simulator` holds a prepared scene, sizes sets on
a ladder (`batching.padded`: similar sizes share a compilation) and runs `run` (one set) and `run_many`.
"""
from __future__ import annotations

import dataclasses
import enum
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from shotsim import compile_cache
from shotsim import device as device_mod
from shotsim import schedule
from shotsim.batching import balance, check_ladder, default_ladder, padded, positions
from shotsim.flow import interval_volume, step_volumes
from shotsim.kernel import deposit, deposit_steps
from shotsim.metrics import face_areas, in_place_volume, section_metrics
from shotsim.model import DEFAULT_MODEL, DEFAULT_PARAMS, UNDERLYING_SPACING_M, SprayModel, SprayParams
from shotsim.params import ParamError, SimSpec, TrajArrays, Trajectory, stack_arrays
from shotsim.paths import Steps, arc_lengths, path_vertices, polygon_at, resample, underlying


class SimOutput(NamedTuple):
    """heightmap: (nf,) m, sorted face order (device.to_mesh_order for mesh order).
    tcp, axis: (T, 3); volume: (T,) m^3 (0 past the end); valid: (T,) bool.
    metrics: dict of scalars (docs/design.md §11 names). length: () m. n_steps: () int real steps.
    on_wall: () min chart validity of the path vertices (1 = every vertex on the wall)."""

    heightmap: jax.Array
    tcp: jax.Array
    axis: jax.Array
    volume: jax.Array
    valid: jax.Array
    metrics: dict
    length: jax.Array
    n_steps: jax.Array
    on_wall: jax.Array


class Heightmaps(enum.Enum):
    """Where `Simulator.run_many` leaves a batch's heightmaps."""

    HOST = "host"          # copied to the host: BatchOutput.heightmaps (B, nf) numpy
    DEVICE = "device"      # left on the devices that computed them: a DeviceHeightmaps
    NONE = "none"          # not returned (BatchOutput.heightmaps None; the metrics only)


class BatchOutput(NamedTuple):
    """`Simulator.run_many`'s results (numpy), in the order of its trajs: heightmaps (B, nf) m, sorted face
    order (Heightmaps.HOST; None with Heightmaps.NONE, a DeviceHeightmaps with Heightmaps.DEVICE); metrics dict name -> (B,)
    (docs/design.md §11 names, as SimOutput.metrics); steps (B,) int real steps; on_wall (B,) min chart
    validity of each path's vertices."""

    heightmaps: np.ndarray | None
    metrics: dict
    steps: np.ndarray
    on_wall: np.ndarray


class PendingBatch(NamedTuple):
    """A batch handed to the devices by `Simulator.dispatch_many` (jax arrays, maybe still being computed),
    rows in the devices' order; pos (B,) the row of each set in the order of its trajs."""

    h: jax.Array
    metrics: dict
    steps: jax.Array
    on_wall: jax.Array
    pos: np.ndarray

    def ready(self) -> "PendingBatch":
        """Wait until the devices have computed it; returns self."""
        jax.block_until_ready((self.h, self.metrics, self.steps, self.on_wall))
        return self

    def result(self, heightmaps: Heightmaps = Heightmaps.HOST) -> BatchOutput:
        """The BatchOutput (waits for the devices), heightmaps as `Simulator.run_many` leaves them."""
        take = lambda x: np.asarray(x)[self.pos]
        heightmaps = Heightmaps(heightmaps)
        hm = {Heightmaps.DEVICE: lambda: DeviceHeightmaps(self.h, self.pos), Heightmaps.HOST: lambda: take(self.h),
              Heightmaps.NONE: lambda: None}[heightmaps]()
        return BatchOutput(hm, {k: take(v) for k, v in self.metrics.items()}, take(self.steps), take(self.on_wall))


class DeviceHeightmaps(NamedTuple):
    """`Simulator.run_many(..., heightmaps=Heightmaps.DEVICE)`: a batch's heightmaps left on the devices that computed
    them (no copy to the host). h: jax Array (B', nf) m, sorted face order, rows in the devices' order
    (sharded over the devices along rows; B' >= B, the extra rows empty places); pos: (B,) int, the row of h
    of each set, in the order of the batch's trajs."""

    h: jax.Array
    pos: np.ndarray


def trajectory_steps(dev, traj, spec: SimSpec, *, smooth_end: bool = False):
    """One set's path, steps and their volumes (traj: TrajArrays of scalars): (PathVertices, Steps over
    spec.n_steps, volumes (n_steps, spec.n_phases) m^3 at pump phases phase + k period / n_phases, n_real ()
    int = floor(L / ds) whole steps); volumes are 0 past the path's end L.

    smooth_end (the differentiable objective): the path ends continuously (`path_vertices(..., smooth_end=True)`) and
    the step after the last whole step gets the fraction (L - T ds) / ds of its volume, so the sprayed
    volume is L / ds steps' worth, continuous in the speed and the path length. The count of whole steps
    is what dominates d mean / d speed: without this the gradient sees only the steps sliding along the path.

    A scheduled spec (spec.n_knots > 0) places the steps by the speed schedule (`_scheduled_steps`: with
    n_phases > 1 the phases are locked to the pump and each has its own steps, Steps of (n_steps, K, ...));
    the unscheduled code below is unchanged."""
    pv = path_vertices(dev, traj, spec, smooth_end=smooth_end)
    if spec.n_knots:
        return _scheduled_steps(pv, traj, spec, smooth_end)
    ds = traj.speed * traj.dt
    st = resample(pv.points, pv.axes, ds, spec.n_steps)
    if smooth_end:
        i = jnp.arange(1, spec.n_steps + 1, dtype=jnp.result_type(ds))
        weight = jnp.clip((pv.length - i * ds) / ds + 1.0, 0.0, 1.0)
    else:
        weight = st.valid.astype(jnp.result_type(ds))
    n_phases = spec.n_phases
    phase = traj.phase + traj.period * jnp.arange(n_phases, dtype=jnp.result_type(traj.dt)) / n_phases
    vols = step_volumes(spec.n_steps, dt=traj.dt, period=traj.period, duty=traj.duty, flow_high=traj.flow_high,
                        phase=phase)
    return pv, st, weight[:, None] * vols, jnp.floor(pv.length / ds).astype(jnp.int32)


def _schedule_tables(pv, traj):
    """(L (K,) cumulative arc lengths m, Phi (K,) s at unit speed, k (K,) factors) at one set's vertices."""
    L = arc_lengths(pv.points)
    k = schedule.vertex_factors(traj, pv)
    return L, schedule.phi_table(L, k), k


def _scheduled_steps(pv, traj, spec: SimSpec, smooth_end: bool):
    """trajectory_steps under a speed schedule (shotsim.schedule): step i at time i dt sits at
    l_i = Phi^-1(speed G(i dt)), real while i dt <= T_end; the smooth end weights step i by
    clip((T_end - (i - 1) dt) / dt, 0, 1). Volumes are the flow's over [(i - 1) dt, i dt], as unscheduled.

    Pump phases (spec.n_phases = K > 1) are LOCKED: g follows the pump (the RAPID module re-phases it on every
    stroke), so phase k moves sync_phase with the flow's phase by k period / K and has its own step positions:
    Steps of (n_steps, K, ...) (tcp, axis (n_steps, K, 3), valid (n_steps, K)), n_real of phase 0 (the set's
    own). An open-loop phase (g on the nominal clock) is a set with only `phase` moved."""
    L, phi, k = _schedule_tables(pv, traj)
    n_phases = spec.n_phases
    shift = traj.period * jnp.arange(n_phases, dtype=jnp.result_type(traj.dt)) / n_phases
    i = jnp.arange(1, spec.n_steps + 1, dtype=jnp.result_type(traj.dt))

    def steps(sync_phase):
        tr = traj._replace(sync_phase=sync_phase)
        t_end = schedule.end_time(phi[-1], tr)
        tcp, axis = polygon_at(L, pv.points, pv.axes, schedule.step_arc_lengths(L, phi, k, tr, i))
        valid = i * traj.dt <= t_end
        if smooth_end:
            weight = jnp.clip((t_end - (i - 1.0) * traj.dt) / traj.dt, 0.0, 1.0)
        else:
            weight = valid.astype(jnp.result_type(traj.dt))
        return tcp, axis, valid, weight, jnp.floor(t_end / traj.dt).astype(jnp.int32)

    if n_phases == 1:
        tcp, axis, valid, weight, n_real = steps(traj.sync_phase)
        weight = weight[:, None]
    else:
        tcp, axis, valid, weight, n_real = jax.vmap(steps, out_axes=(1, 1, 1, 1, 0))(traj.sync_phase + shift)
        n_real = n_real[0]
    vols = step_volumes(spec.n_steps, dt=traj.dt, period=traj.period, duty=traj.duty, flow_high=traj.flow_high,
                        phase=traj.phase + shift)
    return pv, Steps(tcp, axis, valid), weight * vols, n_real


def projection_time(pv, traj, spec: SimSpec):
    """() s the set sprays: length / speed unscheduled, T_end (shotsim.schedule.end_time) scheduled."""
    if not spec.n_knots:
        return pv.length / traj.speed
    return schedule.end_time(_schedule_tables(pv, traj)[1][-1], traj)


def _metrics(dev, lay, h, traj, t_proj, n_real, pumped_m3):
    m = section_metrics(h, dev.face_y, dev.face_z, dev.ground_z)
    m["projection_time_s"] = t_proj
    m["steps"] = n_real
    m["pumped_m3"] = pumped_m3
    m["in_place_m3"] = in_place_volume(h, face_areas(dev), dev.face_z, dev.ground_z)
    return m


@functools.partial(jax.jit, static_argnames=("spec",))
def simulate_one(dev, traj: TrajArrays, spec: SimSpec) -> SimOutput:
    """Simulate one parameter set (traj: TrajArrays of scalars; spec: n_vertices and n_steps padded)."""
    pv, st, vols, n_real = trajectory_steps(dev, traj, spec)
    vol = vols[:, 0]
    h = deposit(dev, spec.lay, st.tcp, st.axis, vol)
    m = _metrics(dev, spec.lay, h, traj, projection_time(pv, traj, spec), n_real, jnp.sum(vol))
    return SimOutput(h, st.tcp, st.axis, vol, st.valid, m, pv.length, n_real, pv.on_wall)


def _flat_steps(pv, trajs, n_total: int):
    """Resample every set of a batch straight into one flat step list (no per-set padding).

    pv: PathVertices of (B, K, ...); trajs: TrajArrays of (B,). Flat step q belongs to set owner[q] and is
    its local step i = q - offset[owner] + 1 (arc length i ds). Returns tcp (n_total, 3), axis, volume
    (0 past the real steps), owner (n_total,) int, and the real step count of each set (B,)."""
    L = arc_lengths(pv.points)                                    # (B, K)
    ds = trajs.speed * trajs.dt
    counts = jnp.floor(L[:, -1] / ds).astype(jnp.int32)
    real, b, i = _flat_owners(counts, n_total)
    tcp, axis = polygon_at(L, pv.points, pv.axes, i * ds[b], b)
    tr = jax.tree_util.tree_map(lambda x: x[b], trajs)
    vol = interval_volume((i - 1) * tr.dt, i * tr.dt, period=tr.period, duty=tr.duty, flow_high=tr.flow_high,
                          phase=tr.phase)
    return tcp, axis, jnp.where(real, vol, 0.0), jnp.where(real, b, 0), counts


def _flat_owners(counts, n_total: int):
    """Flat step q of sets with counts (B,) real steps: (real (n_total,) bool, owner b (clipped to B - 1), its
    local step i = q - offset[b] + 1 as float32)."""
    B = counts.shape[0]
    ends = jnp.cumsum(counts)
    q = jnp.arange(n_total, dtype=jnp.int32)
    owner = jnp.searchsorted(ends, q, side="right").astype(jnp.int32)
    b = jnp.minimum(owner, B - 1)
    return owner < B, b, (q - (ends[b] - counts[b]) + 1).astype(jnp.float32)


def _flat_steps_scheduled(pv, trajs, n_total: int):
    """_flat_steps under speed schedules (spec.n_knots > 0): set b's step i at l = Phi_b^-1(speed G_b(i dt)),
    counts floor(T_end / dt) (`_scheduled_steps` for one set). Same returns."""
    L, phi, k = jax.vmap(_schedule_tables)(pv, trajs)           # (B, K) each
    t_end = jax.vmap(schedule.end_time)(phi[:, -1], trajs)
    counts = jnp.floor(t_end / trajs.dt).astype(jnp.int32)
    real, b, i = _flat_owners(counts, n_total)
    tr = jax.tree_util.tree_map(lambda x: x[b], trajs)
    tcp, axis = polygon_at(L, pv.points, pv.axes, schedule.step_arc_lengths(L, phi, k, tr, i, b), b)
    vol = interval_volume((i - 1) * tr.dt, i * tr.dt, period=tr.period, duty=tr.duty, flow_high=tr.flow_high,
                          phase=tr.phase)
    return tcp, axis, jnp.where(real, vol, 0.0), jnp.where(real, b, 0), counts


def _many_body(dev, trajs, spec):
    pv = jax.vmap(lambda t: path_vertices(dev, t, spec))(trajs)
    flat = _flat_steps_scheduled if spec.n_knots else _flat_steps
    tcp, axis, vol, owner, n_real = flat(pv, trajs, spec.n_total)
    h = deposit_steps(dev, spec.lay, tcp, axis, vol, owner, trajs.speed.shape[0], n_valid=jnp.sum(n_real))[:, 0]
    t_proj = jax.vmap(lambda p, t: projection_time(p, t, spec))(pv, trajs)
    pumped = jax.ops.segment_sum(vol, owner, num_segments=trajs.speed.shape[0])
    metrics = jax.vmap(lambda hh, t, T, n, v: _metrics(dev, spec.lay, hh, t, T, n, v))(h, trajs, t_proj, n_real, pumped)
    return h, metrics, n_real, pv.on_wall


@functools.partial(jax.jit, static_argnames=("spec",))
def simulate_many(dev, trajs: TrajArrays, spec: SimSpec):
    """Simulate a batch (trajs: TrajArrays of (B,)) of one path type split over the first spec.n_devices
    local devices (shard_map; B a multiple of n_devices). Each device concatenates the real steps of its
    B / n_devices sets into spec.n_total steps (more are dropped); `Simulator.run_many` sizes that and
    orders the sets so that the devices balance. Returns (heightmaps (B, nf) sorted order, metrics dict of
    (B,), n_steps (B,) int, on_wall (B,))."""
    device_mesh = jax.sharding.Mesh(np.array(jax.devices()[:spec.n_devices]), ("d",))
    P = jax.sharding.PartitionSpec
    body = functools.partial(_many_body, spec=spec)
    return jax.shard_map(body, mesh=device_mesh, in_specs=(P(), P("d")), out_specs=P("d"), check_vma=False)(dev, trajs)


@functools.partial(jax.jit, static_argnames=("spec",))
def _extents(dev, trajs, spec):
    """Per set (B,): the unrolled underlying length S, m."""
    return jax.vmap(lambda t: underlying(dev, spec.lay, t, spec.path.startswith("zigzag"))[-1])(trajs)


@functools.partial(jax.jit, static_argnames=("spec",))
def _path_summary(dev, trajs, spec):
    """Per set (B,): polygon length, chart validity, y range of the vertices, projection time (s)."""
    def one(t):
        pv = path_vertices(dev, t, spec)
        return (pv.length, pv.on_wall, jnp.min(pv.points[:, 1]), jnp.max(pv.points[:, 1]),
                projection_time(pv, t, spec))
    return jax.vmap(one)(trajs)


_vertices = jax.jit(path_vertices, static_argnames=("spec", "smooth_end"))


def _one_kind(trajs) -> Trajectory:
    """The first of sets that share path type, points_per_circle and n_knots (ParamError otherwise)."""
    if not trajs:
        raise ParamError("no parameter sets")
    if len({(t.path, int(t.points_per_circle)) for t in trajs}) != 1:
        raise ParamError("a batch must share path type and points_per_circle")
    if len({t.n_knots for t in trajs}) != 1:
        raise ParamError("a batch must share the number of speed knots (and be all scheduled or all not)")
    return trajs[0]


def _filler(first: Trajectory) -> Trajectory:
    """The set in a batch's empty places: zero steps (ds longer than any path); a scheduled one with the
    batch's n_knots and g = 1 (with f = 0 it would wait for the pump and get steps)."""
    if not first.scheduled:
        return dataclasses.replace(first, speed=1e9)
    return dataclasses.replace(first, speed=1e9, off_speed_factor=1.0, speed_knots=first.speed_knots or (1.0, 1.0))


class Shapes(NamedTuple):
    """Padded static sizes of one set: polygon vertices, steps; and its real step count."""
    n_vertices: int
    n_steps: int
    n_steps_real: int


class Simulator:
    """A prepared scene (host side) that simulates Trajectory objects.

    model: the static shotsim.model.SprayModel (default DEFAULT_MODEL); params: its SprayParams (default
    DEFAULT_PARAMS; traced: `with_params` runs others on the same compiled kernels). ladder: the ratio of the
    size ladder its padded sizes lie on (shotsim.batching: similar sets share a compilation; results never
    depend on it); default the process default, batching.default_ladder()."""

    def __init__(self, scene, model: SprayModel | None = None, *, params: SprayParams | None = None,
                 ladder: float | None = None):
        self.scene = scene
        self.ladder = default_ladder() if ladder is None else check_ladder(ladder)
        self.params = DEFAULT_PARAMS if params is None else params
        self.dev, self.layout = device_mod.prepare(scene, model or DEFAULT_MODEL, self.params)

    def like(self, scene) -> "Simulator":
        """A Simulator of another scene (a post-shotcrete mesh, say) with this one's model, params and ladder."""
        return Simulator(scene, self.layout.model, params=self.params, ladder=self.ladder)

    def with_params(self, params: SprayParams) -> "Simulator":
        """This Simulator with other spray parameters (host values; ModelError for values the model cannot use):
        the same prepared scene and compiled kernels, new traced values."""
        other = object.__new__(Simulator)          # a shallow copy: the same scene, layout and ladder
        other.__dict__.update(self.__dict__)
        other.params = params.check(self.layout.model)
        other.dev = self.dev.with_params(device_mod.device_params(params))
        return other

    @property
    def model_record(self) -> dict:
        """The model and its parameters as plain numbers (SprayModel.record: sweep identities, run_ids)."""
        return self.layout.model.record(self.params)

    def padded(self, n: int) -> int:
        """n steps (or vertices) padded on this simulator's size ladder."""
        return padded(n, ratio=self.ladder)

    @property
    def nozzle_distance(self) -> float:
        """Nozzle tip to TCP along the attack axis (m), the static model's."""
        return float(self.layout.model.nozzle_distance)

    def spec(self, traj: Trajectory, **sizes) -> SimSpec:
        """The SimSpec of traj's path type, points_per_circle and n_knots on this scene, with the given sizes
        (n_vertices, n_steps, ...; see SimSpec)."""
        return SimSpec(self.layout, traj.path, int(traj.points_per_circle), **{"n_knots": traj.n_knots, **sizes})

    # sizes --------------------------------------------------------------------------------------------
    def measure(self, trajs, *, on_vertices=None) -> list[Shapes]:
        """Validate sets of one path type and points_per_circle and size them (two small vmapped calls over the
        sets, their count padded on the size ladder): polygon vertices and steps, each padded on the size
        ladder. Raises ParamError for a set whose path leaves the wall. on_vertices(n_vertices): called
        between the two calls with the polygon size that fits every set (the largest Shapes.n_vertices; a
        caller can start compiling with it)."""
        trajs = [t.validate() for t in trajs]
        spec = self.spec(_one_kind(trajs), n_vertices=0)
        # the batch padded on the size ladder with copies of the first set (their sizes are not read), so that
        # sizing a few more or fewer sets runs the same two compiled programs
        arrays = stack_arrays(trajs + trajs[:1] * (padded(len(trajs), multiple=1, ratio=self.ladder) - len(trajs)))
        S = np.asarray(compile_cache.call(_extents, self.dev, arrays, spec=spec), np.float64)[:len(trajs)]
        bad = ~(np.isfinite(S) & (S > 0))
        if bad.any():
            raise ParamError(f"path leaves the wall: no section found at y0 {trajs[int(np.argmax(bad))].y0} m")
        if spec.path.endswith("-circles"):
            per_m = np.array([t.frequency * t.points_per_circle for t in trajs])
            need = np.floor(S * per_m).astype(np.int64) + 1
        else:
            need = np.ceil(S / UNDERLYING_SPACING_M).astype(np.int64) + 1
        spec = dataclasses.replace(spec, n_vertices=self.padded(int(need.max()) + 1))
        if on_vertices is not None:
            on_vertices(spec.n_vertices)
        summary = compile_cache.call(_path_summary, self.dev, arrays, spec=spec)
        length, on_wall, y_min, y_max, t_proj = (np.asarray(x)[:len(trajs)] for x in summary)
        y_lo, y_hi = self.scene.y_range
        out = []
        for t, k, L, ok, a, b, T in zip(trajs, need, length, on_wall, y_min, y_max, t_proj):
            if ok < 0.999 or a < y_lo or b > y_hi:
                raise ParamError(
                    f"path leaves the wall: it spans y {a:.2f}..{b:.2f} m but the mesh covers y {y_lo:.2f}.."
                    f"{y_hi:.2f} m (move y0 or shrink h_dist/radius)")
            if spec.n_knots:                                      # the device's floor(T_end / dt), + 1 spare
                n = int(math.floor(float(T) / float(np.float32(t.dt)))) + 2
            else:
                n = int(math.floor(float(L) / (np.float32(t.speed) * np.float32(t.dt)))) + 1
            out.append(Shapes(self.padded(int(k) + 1), self.padded(n), n))
        return out

    def shapes(self, traj: Trajectory) -> Shapes:
        return self.measure([traj])[0]

    def common_shapes(self, trajs) -> Shapes:
        """One Shapes that fits every set of trajs (one path type and points_per_circle): `run(t, shapes)`
        then compiles once for all of them (n_steps_real: the largest real count)."""
        return Shapes(*(max(col) for col in zip(*self.measure(trajs))))

    def path(self, traj: Trajectory, n_vertices: int | None = None):
        """PathVertices of one trajectory (numpy-convertible jax arrays)."""
        n_vertices = n_vertices or self.shapes(traj).n_vertices
        return _vertices(self.dev, traj.arrays(), self.spec(traj, n_vertices=n_vertices))

    # simulation ---------------------------------------------------------------------------------------
    def run(self, traj: Trajectory, shapes: Shapes | None = None) -> SimOutput:
        """One set with its steps (shapes: self.shapes(traj), or larger sizes to share a compilation)."""
        shapes = shapes or self.shapes(traj)
        return compile_cache.call(simulate_one, self.dev, traj.arrays(),
                                  spec=self.spec(traj, n_vertices=shapes.n_vertices, n_steps=shapes.n_steps))

    def run_many(self, trajs, *, shapes=None, n_vertices: int = 0, n_total: int = 0, per_device: int = 0,
                 n_devices: int | None = None, heightmaps: Heightmaps = Heightmaps.HOST) -> BatchOutput:
        """Simulate sets of one path type and points_per_circle, sharded over the local devices (or the
        first n_devices) with the real steps balanced (batching.balance), in the order of trajs.

        shapes: self.measure(trajs) if already known. Fixed sizes, so that batches of different content
        share one compilation (the sweep engine): n_vertices polygon size (at least); n_total real steps
        per device (kept while the fullest device fits, else its load padded on the ladder); per_device
        sets per device (at least; empty places get a zero-step set). heightmaps: where the layers go
        (Heightmaps: HOST numpy, DEVICE a DeviceHeightmaps where they were computed, NONE not returned).
        `dispatch_many(...).result()`: the same call, waited for."""
        return self.dispatch_many(trajs, shapes=shapes, n_vertices=n_vertices, n_total=n_total,
                                  per_device=per_device, n_devices=n_devices).result(heightmaps)

    def _many_call(self, trajs, shapes, n_vertices: int, n_total: int, per_device: int, n_devices: int | None):
        """(stacked TrajArrays in device order, SimSpec, positions) of a `run_many` batch."""
        trajs = list(trajs)
        first = _one_kind(trajs)
        shapes = shapes if shapes is not None else self.measure(trajs)
        n_dev = n_devices or jax.local_device_count()
        per = max(per_device, -(-len(trajs) // n_dev))
        order, load = balance([s.n_steps_real for s in shapes], n_dev, per, filler=len(trajs), filler_steps=0)
        spec = self.spec(first, n_vertices=max([n_vertices] + [s.n_vertices for s in shapes]),
                         n_total=n_total if load <= n_total else self.padded(load), n_devices=n_dev)
        sets = trajs + [_filler(first)]
        return stack_arrays([sets[i] for i in order]), spec, positions(order, len(trajs))

    def dispatch_many(self, trajs, *, shapes=None, n_vertices: int = 0, n_total: int = 0, per_device: int = 0,
                      n_devices: int | None = None) -> "PendingBatch":
        """`run_many` without waiting: the batch is handed to the devices (jax's asynchronous dispatch) and
        this returns at once; PendingBatch.result(heightmaps) waits for it. The same arguments and results."""
        arrays, spec, pos = self._many_call(trajs, shapes, n_vertices, n_total, per_device, n_devices)
        h, metrics, steps, on_wall = compile_cache.call(simulate_many, self.dev, arrays, spec=spec)
        return PendingBatch(h, metrics, steps, on_wall, pos)

    def compile_many(self, traj: Trajectory, *, n_vertices: int, n_total: int, per_device: int,
                     n_devices: int | None = None) -> None:
        """Compile the `run_many` kernel of batches like traj's (its path type, points_per_circle and n_knots)
        with these fixed sizes, without running it: a later `run_many` / `dispatch_many` of those sizes finds
        it compiled (the sweep engine compiles while it sizes and plans)."""
        n_dev = n_devices or jax.local_device_count()
        filler = _filler(traj.validate())
        n = per_device * n_dev
        arrays, spec, _ = self._many_call([filler] * n, [Shapes(n_vertices, 0, 0)] * n, n_vertices, n_total,
                                          per_device, n_dev)
        compile_cache.prepare(simulate_many, self.dev, arrays, spec=spec)

    def to_mesh_order(self, h_sorted):
        return device_mod.to_mesh_order_host(self.dev, h_sorted)
