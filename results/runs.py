"""The runs `shotsim simulate` adds beside the planned one (results.run_files writes their files):

- `phase_samples`: nstd over K pump phases (metrics.json `phases`);
- `sections_run`: a full run of N sections at y0, y0 - Δy, ... (`run_sections`), its combined layer and the
  lining over its middle period (DIR/sections/, metrics.json `sections_run`);
- `executed_run`: the deposit of an executed robot log next to the same path replayed at the constant
  commanded speed (DIR/executed/).

Each returns plain data (numpy layers in mesh face order, JSON-ready dicts) and writes nothing.
`SimulateOptions` is what a simulate run asks for besides the trajectory.
"""
from __future__ import annotations

import dataclasses
import math
import os
from typing import TYPE_CHECKING

import numpy as np

from shotsim import ParamError
from shotsim.goal import Goal, judged_wall
from shotsim.device import to_sorted_order
from shotsim.metrics import METRIC_NAMES, nested, section_metrics

if TYPE_CHECKING:
    from shotsim import Simulator, Trajectory

SECTION_KEYS = METRIC_NAMES + ("section_width_m", "section_y_lo_m", "section_y_hi_m")
SPEED_KEYS = ("projection_time_s", "steps", "volume_m3", "speed_mean_mps", "speed_min_mps", "speed_max_mps")


@dataclasses.dataclass(frozen=True)
class SimulateOptions:
    """What a simulate run computes besides the planned section.

    goal: the lining chooser's goal (shotsim.goal.Goal; default the report's). increment: fixed lining
    increment (m; None: chosen). sections, on_post_mesh: a run of N sections at `increment` (each next one on
    the post-shotcrete mesh). require: a requirement (shotsim.goal.Goal, with its design line if any) the
    sections run's middle period is judged by (`sections_compliance`; needs sections > 1). phase_samples: pump phases evaluated (1: none). executed_log: an executed robot
    log (CSV path) to deposit beside the planned run (None: none)."""

    goal: Goal = Goal()
    increment: float | None = None
    sections: int = 1
    on_post_mesh: bool = False
    phase_samples: int = 1
    executed_log: str | None = None
    require: Goal | None = None
    co2_kg_per_m3: float | None = None

    def check(self) -> "SimulateOptions":
        """ParamError (one line) for sections < 1, sections > 1 without an increment, an increment <= 0,
        phase_samples < 1; FileNotFoundError for a missing executed log. (An increment wider than the mesh
        allows fails when the run starts, with the mesh's bounds.)"""
        n, dy = self.sections, self.increment
        if n < 1:
            raise ParamError(f"--sections must be >= 1, got {n}")
        if n > 1 and dy is None:
            raise ParamError(f"--sections {n} needs --increment DY > 0 (m)")
        if dy is not None and not dy > 0:
            raise ParamError(f"--increment must be > 0 m, got {dy:g}")
        if self.require is not None and n < 2:
            raise ParamError("--require/--design judge a predicted layer over a run of sections: add --sections N "
                             "(>= 2) --increment DY")
        if self.phase_samples < 1:
            raise ParamError(f"--phase-samples must be >= 1, got {self.phase_samples}")
        co2 = self.co2_kg_per_m3
        if co2 is not None and not (isinstance(co2, (int, float)) and math.isfinite(co2) and co2 >= 0):
            raise ParamError(f"--co2-kg-per-m3 must be a finite number >= 0, got {co2!r}")
        if self.executed_log is not None and not os.path.isfile(self.executed_log):
            raise FileNotFoundError(2, "no such executed log", self.executed_log)
        return self

    @property
    def stages(self) -> list[str]:
        """The runs of one simulate call, in order: planned, then phases, sections, executed as asked."""
        return ["planned"] + ["phases"] * (self.phase_samples > 1) + ["sections"] * (self.sections > 1) + \
            ["executed"] * (self.executed_log is not None)


def phase_samples(sim: Simulator, traj: Trajectory, k: int) -> dict:
    """metrics.json `phases`: nstd of traj over k pump phases phase + i period / k (shotsim.objective)."""
    from shotsim.objective import phase_nstd

    nstd = phase_nstd(sim, [traj], k)[0]
    return {"n": k, "phase_s": [traj.phase + traj.period * i / k for i in range(k)], "nstd": nstd.tolist(),
            "nstd_mean": float(nstd.mean()), "nstd_max": float(nstd.max())}


def heightmaps(sim: Simulator, trajs, shapes=None) -> np.ndarray:
    """(B, nf) float64 heightmaps, sorted face order, of sets of one path type (exact kernel)."""
    return np.asarray(sim.run_many(trajs, shapes=shapes).heightmaps, np.float64)


def whole_section(sim: Simulator, h_sorted) -> dict:
    """Exact whole-section metrics (Python floats) of a sorted-order layer h (nf,) m."""
    import jax.numpy as jnp

    m = section_metrics(jnp.asarray(h_sorted, jnp.float32), sim.dev.face_y, sim.dev.face_z, sim.dev.ground_z)
    return {k: float(v) for k, v in m.items()}


def run_sections(sim: Simulator, traj: Trajectory, n_sections: int, increment: float, *, on_post_mesh: bool = False,
                 say=None):
    """N sections at y0 - k increment (k = 0..N-1), each section's layer added to the previous ones; with
    on_post_mesh each next section is simulated on the post-shotcrete mesh of the layers so far (docs/design.md
    §4.9; the scene rebuilt from the moved vertices by planner.scene_build.build_scene). Returns (h (nf,) float64
    combined layer in MESH face order, per-section list of whole-section metrics of the layer so far, the last
    Simulator)."""
    say = say or (lambda s: None)
    if n_sections < 1:
        raise ParamError(f"--sections must be >= 1, got {n_sections}")
    if n_sections > 1 and not increment > 0:
        raise ParamError(f"--increment must be > 0 m with --sections {n_sections}, got {increment}")
    trajs = [dataclasses.replace(traj, y0=traj.y0 - k * increment).validate() for k in range(n_sections)]
    shapes = sim.measure(trajs)                           # every section must lie on the mesh
    if not on_post_mesh:
        h = heightmaps(sim, trajs, shapes)
        history = [whole_section(sim, h[: k + 1].sum(axis=0)) for k in range(n_sections)]
        return sim.to_mesh_order(h.sum(axis=0)).astype(np.float64), history, sim
    import trimesh

    from planner.scene_build import build_scene
    from shotsim.metrics import post_shotcrete_vertices

    scene0, cur = sim.scene, sim
    total, history = np.zeros(sim.scene.n_faces), []
    for k, t in enumerate(trajs):
        total += cur.to_mesh_order(heightmaps(cur, [t])[0])
        history.append(whole_section(sim, to_sorted_order(sim.dev, total)))
        say(f"section  {k + 1}/{n_sections} at y0 {t.y0:.3f} m: whole-section nstd so far {history[-1]['nstd']:.4f}")
        if k + 1 < n_sections:
            v, _ = post_shotcrete_vertices(scene0.vertices, scene0.faces, scene0.vertex_normals_in, total)
            mesh = trimesh.Trimesh(v, scene0.faces, process=False)
            cur = sim.like(build_scene(mesh, axis_xz=scene0.axis_xz, ground_z=scene0.ground_z,
                                       name=f"{scene0.name}+{k + 1}"))
    return total, history, cur


def sections_run(sim: Simulator, traj: Trajectory, options: SimulateOptions, projection_time_s: float,
                 say=None) -> tuple:
    """The --sections run: (h (nf,) float64 combined layer, mesh order; DIR/sections/metrics.json as a dict:
    params, sections, increment, on_post_mesh, first_section, combined, after_each_section (SECTION_KEYS of the
    layer so far), lining (shotsim.lining.run_lining_metrics over the middle period of the run, the window of
    one increment centred on the middle of the run's section bounds, with advance_m_per_min))."""
    from shotsim.lining import run_lining_metrics

    n, dy = options.sections, options.increment
    h, history, _ = run_sections(sim, traj, n, dy, on_post_mesh=options.on_post_mesh, say=say)
    cen = sim.scene.face_centroids
    lm = run_lining_metrics(h, cen[:, 1], cen[:, 2], sim.scene.ground_z, dy)
    lining = {k: float(np.asarray(v)) for k, v in lm.items()}
    lining["advance_m_per_min"] = dy / projection_time_s * 60.0 if projection_time_s else None
    doc = {"params": traj.to_dict(), "sections": n, "increment": dy, "on_post_mesh": bool(options.on_post_mesh),
           "first_section": {k: history[0][k] for k in SECTION_KEYS},
           "combined": {k: history[-1][k] for k in SECTION_KEYS},
           "after_each_section": [{k: m[k] for k in SECTION_KEYS} for m in history], "lining": lining}
    return h, doc


def sections_compliance(sim: Simulator, h, doc: dict, goal: Goal) -> dict:
    """planner.compliance's report (with `outline`) of the --sections run's layer h (nf,) m mesh order over its
    middle period: the judged faces (shotsim.goal.judged_wall) within increment / 2 of the lining window's centre
    (doc["lining"]["centre_m"]), the scene's mesh and axis; with goal's design line the per-face targets."""
    from planner.compliance import judge_layer

    scene = sim.scene
    cen = scene.face_centroids
    c, dy = float(doc["lining"]["centre_m"]), float(doc["increment"])
    judged = judged_wall(cen[:, 2], scene.ground_z) & (np.abs(cen[:, 1] - c) <= 0.5 * dy)
    rep = judge_layer(goal, np.asarray(h, np.float64), scene.vertices, scene.faces, scene.axis_xz, judged)
    rep.pop("face_target_cm"), rep.pop("overbreak_m")
    rep["window_m"] = [c - 0.5 * dy, c + 0.5 * dy]
    return rep


def executed_run(sim: Simulator, traj: Trajectory, log_path: str, *, run_length_m: float | None = None,
                 co2_kg_per_m3: float | None = None) -> tuple:
    """The --executed run: the deposit of an executed log (shotsim.executed) with traj's flow and dt, and the
    same path replayed at the constant commanded speed. The log's TCP must be in the scene's world frame.
    Returns (h_executed (nf,) float64 mesh order, DIR/executed/metrics.json as a dict: log, params,
    executed and replay_constant_speed (SPEED_KEYS and the sections metrics), dwell (shotsim.executed
    .dwell_explanation: the thickness ratio against the dwell-time ratio), ledger (shotsim.ledger of the
    executed steps, per metre over run_length_m m when given, with `log_pumped_m3`: the log's own pump
    columns integrated, None without them))."""
    from robot_link.emulator import read_log
    from shotsim.executed import deposit_steps, dwell_explanation, executed_steps, planned_log

    if not os.path.isfile(log_path):
        raise FileNotFoundError(2, "no such executed log", log_path)
    log = read_log(log_path)
    flow = dict(dt=traj.dt, period=traj.period, duty=traj.duty, flow_high=traj.flow_high, phase=traj.phase)
    ex_steps = executed_steps(log["t_s"], log["tcp"], log["axis"], log["spray"], **flow, pump=log.get("pump"),
                              rate=log.get("pump_rate"))
    h_ex, m_ex = deposit_steps(sim, ex_steps)
    on = log["spray"]
    t_r, p_r, a_r, s_r = planned_log(log["tcp"][on], log["axis"][on], speed=traj.speed)
    h_re, m_re = deposit_steps(sim, executed_steps(t_r, p_r, a_r, s_r, **flow))
    why = dwell_explanation(sim.scene, log["t_s"], log["tcp"], on, h_ex, t_r, p_r, s_r, h_re)
    doc = {"log": os.path.abspath(log_path), "params": traj.to_dict(),
           "executed": dict({k: m_ex[k] for k in SPEED_KEYS}, sections=nested(m_ex)),
           "replay_constant_speed": dict({k: m_re[k] for k in SPEED_KEYS}, sections=nested(m_re)),
           "dwell": {k: np.asarray(v).tolist() for k, v in why.items()},
           "ledger": _executed_ledger(sim, traj, log, ex_steps, h_ex, run_length_m, co2_kg_per_m3)}
    return h_ex, doc


def _executed_ledger(sim, traj, log, steps, h_ex, run_length_m, co2_kg_per_m3) -> dict:
    from shotsim.ledger import CO2_KG_PER_M3, executed_ledger, log_pumped_m3

    led = executed_ledger(sim, steps, h_ex)
    doc = led.to_dict(increment_m=run_length_m or None,
                      co2_kg_per_m3=CO2_KG_PER_M3 if co2_kg_per_m3 is None else co2_kg_per_m3)
    doc["log_pumped_m3"] = log_pumped_m3(log["t_s"], log["spray"], flow_high=traj.flow_high, pump=log.get("pump"),
                                         rate=log.get("pump_rate"))
    return doc
