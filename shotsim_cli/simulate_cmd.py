"""`shotsim simulate`: one trajectory on one mesh, end to end, with every result file written.

Trajectory flags and `--params`: shotsim_cli.params (defaults < --params FILE.json < flags). Scene: the default
tunnel, or --mesh FILE charted once and cached (planner.scene_cache). `--sections`, `--phase-samples` and
`--executed` add runs beside the planned one (shotsim_cli.simulate_runs); a bar over these runs (the planned
one, the phases, the sections, the executed log) on stderr on a terminal or with --progress
(shotsim_cli.output.bar); -q prints the table only, --json metrics.json only.

Outputs in --out DIR (each file written atomically; metrics.json last, so its presence means a complete run):
  metrics.json    params, steps, projection_time_s, section_width_m, section_y_lo_m, section_y_hi_m (the
                  dataset columns), section_bounds_m (per part: [lo, hi] m), sections (1/3, 2/3, 3/3 x mean_cm,
                  std_cm, nstd, max_cm, coverage), lining (the steady-state lining of a run of this section:
                  increment_m, mean_cm, std_cm, nstd, max_cm, coverage, advance_m_per_min, meets_goal, ...;
                  docs/lining.md), profile, mesh, shotsim_version; with --sections, sections_run (its
                  `lining`: the same metrics over the middle period of the exact run)
  steps.parquet   the real steps only: t_s (step i at i*dt), tcp_*, axis_*, nozzle_* (= tcp - h*axis), volume_m3
  heightmap.npy   (nf,) float32 layer thickness per face, m, mesh face order (= faces of mesh.ply)
  mesh.ply        the scene mesh (vertices and faces in scene order)
  shotcrete.ply   the post-shotcrete mesh (docs/design.md §4.9) with per-vertex thickness_m and colours
  heightmap.png   the unrolled wall, colour-mapped, with the 1/3, 2/3, 3/3 section bounds
  profile.png     thickness along the section middle line
"""
from __future__ import annotations

import functools
import importlib
import math
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from shotsim_cli import output
from shotsim_cli.args import (add_goal_arguments, add_increment_argument, add_mesh_arguments, cell, check_out_dir,
                              goal_from_args, lining_line, section_table)
from shotsim_cli.params import add_trajectory_arguments, trajectory_from_args

OUTPUT_FILES = ("metrics.json", "steps.parquet", "heightmap.npy", "mesh.ply", "shotcrete.ply", "heightmap.png",
                "profile.png")
HEIGHTMAP_DTYPE = "float32"     # the kernels' precision (docs/design.md §3)


# ------------------------------------------------------------------------------------------ simulation
def run_simulation(sim, traj, out_dir: str, *, mesh_info: dict, goal=None, increment: float | None = None):
    """Simulate `traj` on `sim` (a shotsim.Simulator) and write every output file into out_dir.

    Shared by `shotsim simulate` and the demo. goal (results.analysis.Goal, default Goal()) and increment
    (m, fixed; else searched): metrics.json's `lining` (sweeps.lining.section_lining; LiningError before
    anything is simulated for an increment <= 0 or wider than the mesh allows around y0). Returns (metrics
    dict as written to metrics.json, simulation wall time in s including JIT compilation)."""
    from sweeps.lining import check_increment, section_lining
    import jax
    import numpy as np

    import shotsim
    from results.export import to_jsonable, write_json
    from shotsim.metrics import nested

    scene = sim.scene
    check_out_dir(out_dir)
    if increment is not None:
        check_increment(increment, scene.y_range, traj.y0)
    t0 = time.perf_counter()
    shapes = sim.shapes(traj)                      # validates; ParamError if the path leaves the wall
    out = jax.block_until_ready(sim.run(traj, shapes))
    wall_s = time.perf_counter() - t0
    os.makedirs(out_dir, exist_ok=True)
    stale = os.path.join(out_dir, "metrics.json")     # a rerun into the same directory: metrics.json last
    if os.path.exists(stale):
        os.unlink(stale)

    n = int(out.n_steps)
    valid = np.asarray(out.valid)
    if not (0 <= n <= valid.shape[0] and valid[:n].all() and not valid[n:].any()):
        raise RuntimeError(f"simulation returned {n} steps but {int(valid.sum())} valid of {valid.shape[0]}")
    h = np.asarray(sim.to_mesh_order(out.heightmap), dtype=HEIGHTMAP_DTYPE)
    if h.shape != (scene.n_faces,):
        raise RuntimeError(f"heightmap has shape {h.shape}, scene has {scene.n_faces} faces")
    flat = {k: float(v) for k, v in out.metrics.items()}
    # the pictures (matplotlib, ~0.9 s) in a second thread while this one runs the lining's executable and
    # writes the other files (XLA, pyarrow and file writes release the GIL); metrics.json is still written last
    with ThreadPoolExecutor(max_workers=1) as pool:
        pictures = pool.submit(write_pictures, out_dir, scene, h.astype(np.float64), flat, traj)
        lining = section_lining(sim, traj, out.heightmap, flat["projection_time_s"], goal=goal, increment=increment)
        write_steps(os.path.join(out_dir, "steps.parquet"), out, n, float(traj.dt))
        write_heightmap_files(out_dir, scene, h)
        bounds, profile = pictures.result()
    metrics = {
        "params": traj.to_dict(),
        "steps": n,
        "projection_time_s": flat["projection_time_s"],
        "section_width_m": flat["section_width_m"],
        "section_y_lo_m": flat["section_y_lo_m"],
        "section_y_hi_m": flat["section_y_hi_m"],
        "section_bounds_m": bounds,
        "sections": nested(flat),
        "lining": lining,
        "profile": profile,
        "mesh": dict(mesh_info, sha256=scene.mesh_sha256, faces=scene.n_faces),
        "shotsim_version": shotsim.__version__,
    }
    write_json(os.path.join(out_dir, "metrics.json"), metrics)
    return to_jsonable(metrics), wall_s


def write_steps(path: str, out, n: int, dt: float) -> None:
    """steps.parquet of a SimOutput's first n (real) steps: time i * dt (s), TCP, axis, nozzle, volume."""
    import numpy as np

    from results.export import write_steps_parquet
    from shotsim import DEFAULT_MODEL

    tcp = np.asarray(out.tcp, dtype=np.float64)[:n]
    axis = np.asarray(out.axis, dtype=np.float64)[:n]
    nozzle = tcp - DEFAULT_MODEL.nozzle_distance * axis
    t_s = np.arange(1, n + 1, dtype=np.float64) * dt
    write_steps_parquet(path, t_s, tcp, axis, nozzle, np.asarray(out.volume, dtype=np.float64)[:n])


def write_heightmap_files(out_dir: str, scene, h, *, mesh: bool = True) -> None:
    """heightmap.npy (HEIGHTMAP_DTYPE), shotcrete.ply (from h as given) and, with mesh, mesh.ply into out_dir.
    h: (nf,) layer thickness, m, mesh face order."""
    import numpy as np

    from results.export import write_mesh_ply, write_npy, write_shotcrete_ply
    from shotsim.metrics import post_shotcrete_vertices

    write_npy(os.path.join(out_dir, "heightmap.npy"), np.asarray(h).astype(HEIGHTMAP_DTYPE))
    if mesh:
        write_mesh_ply(os.path.join(out_dir, "mesh.ply"), scene.vertices, scene.faces)
    v_after, v_thick = post_shotcrete_vertices(scene.vertices, scene.faces, scene.vertex_normals_in,
                                               np.asarray(h, np.float64))
    write_shotcrete_ply(os.path.join(out_dir, "shotcrete.ply"), v_after, scene.faces, v_thick)


def write_pictures(out_dir: str, scene, h64, flat: dict, traj):
    """heightmap.png (with the section bounds) and profile.png (thickness along the section middle line).
    h64: (nf,) float64 m; flat: the run's flat metrics. Returns (section_bounds_m {part: [lo, hi] m or None},
    profile {arc_m, thickness_cm} lists) for metrics.json."""
    import numpy as np

    from results.render import render_heightmap_png, render_profile_png
    from shotsim.metrics import part_bounds, thickness_profile

    y_lo, y_hi = flat.get("section_y_lo_m", math.nan), flat.get("section_y_hi_m", math.nan)
    if math.isfinite(y_lo) and math.isfinite(y_hi):
        bounds = {k: [float(lo), float(hi)] for k, (lo, hi) in part_bounds(y_lo, y_hi).items()}
        y_mid = 0.5 * (y_lo + y_hi)
        arc, thick = thickness_profile(scene, h64, y_mid)
    else:                                          # nothing deposited
        bounds = {k: None for k in ("1/3", "2/3", "3/3")}
        y_mid, arc, thick = float(traj.y0), np.zeros(0), np.zeros(0)
    title = traj.describe()
    render_heightmap_png(os.path.join(out_dir, "heightmap.png"), scene, h64,
                         section_bounds={k: v for k, v in bounds.items() if v is not None} or None, title=title)
    render_profile_png(os.path.join(out_dir, "profile.png"), arc, thick,
                       title=f"{title}: thickness along y = {y_mid:.2f} m")
    return bounds, {"arc_m": np.asarray(arc, np.float64).tolist(),
                    "thickness_cm": (np.asarray(thick, np.float64) * 100.0).tolist()}


def format_table(metrics: dict) -> str:
    """Compact human table of one run's metrics.json."""
    rows = section_table(metrics["sections"])
    rows.append(lining_line(metrics.get("lining")))
    rows.append(f"projection time {metrics['projection_time_s']:.1f} s, {metrics['steps']} steps "
                f"(dt {metrics['params']['dt']:g} s), section width {cell(metrics['section_width_m'], 0, 2)} m")
    return "\n".join(rows)


# ------------------------------------------------------------------------------------------ command
def add_arguments(p) -> None:
    add_mesh_arguments(p)
    p.add_argument("--params", metavar="FILE.json", help="trajectory parameters as a JSON object (flat, or "
                   "under a \"params\" key as in metrics.json); flags override it")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--json", action="store_true", help="print metrics.json to stdout and nothing else there")
    p.add_argument("--sections", type=int, default=1, metavar="N", help="simulate a full run of N sections at "
                   "y0, y0 - DY, ... (each section's layer added before the next) into DIR/sections/")
    add_increment_argument(p, what="the lining and of the --sections run")
    add_goal_arguments(p, title="goal of the lining increment chooser (metrics.json lining)", choose=False)
    p.add_argument("--on-post-mesh", action="store_true", help="simulate each next section on the post-shotcrete "
                   "mesh of the layers so far (the scene is rebuilt per section)")
    p.add_argument("--phase-samples", type=int, default=1, metavar="K", help="also evaluate K pump phases "
                   "(phase + k period / K): metrics.json gets phases.nstd, nstd_mean, nstd_max")
    p.add_argument("--executed", metavar="LOG.csv", help="also re-simulate the deposit from an executed robot log "
                   "(shotsim robot emulate --log, or a real robot's) into DIR/executed/, next to the planned result")
    output.add_quiet_argument(p, "the metric table")
    output.add_progress_argument(p)
    add_trajectory_arguments(p)


def _stages(args) -> list[str]:
    """The runs of one simulate call, in order: the bar's steps."""
    return ["planned"] + ["phases"] * (getattr(args, "phase_samples", 1) > 1) + \
        ["sections"] * (getattr(args, "sections", 1) > 1) + ["executed"] * bool(getattr(args, "executed", None))


def _step(bar, stages: list[str], name: str) -> None:
    """The bar moves to the start of run `name` (the runs before it are done)."""
    output.set_bar(bar, stages.index(name), postfix=name)


def run(args) -> int:
    from shotsim_cli import simulate_runs

    traj = trajectory_from_args(args)              # bad parameters fail before any heavy work
    simulate_runs.check_args(args)
    goal = goal_from_args(args)
    check_out_dir(args.out)
    if getattr(args, "executed", None) and not os.path.isfile(args.executed):
        raise FileNotFoundError(2, "no such executed log", args.executed)
    say = (lambda s: None) if args.json else output.say_for(args)
    note = output.say_for(args)

    from planner.scene_cache import load_scene_for
    from shotsim import Simulator

    # matplotlib's import (~0.5 s, for the pictures at the end) in the background, while this thread waits on
    # numpy, the stored executables and the kernel (which release the GIL)
    threading.Thread(target=importlib.import_module, args=("results.render",), daemon=True).start()
    scene, info = load_scene_for(args.mesh, args.units, say=say)
    sim = Simulator(scene)
    say(f"simulate {traj.describe()}")
    stages = _stages(args)
    with output.bar(args, len(stages), "simulate", "run", postfix=stages[0]) as bar:
        metrics, wall_s = run_simulation(sim, traj, args.out, mesh_info=info, goal=goal, increment=args.increment)
        step = functools.partial(_step, bar, stages)
        if getattr(args, "phase_samples", 1) > 1:
            step("phases")
            metrics["phases"] = simulate_runs.run_phase_samples(sim, traj, args.phase_samples, args.out)
        if getattr(args, "sections", 1) > 1:
            step("sections")
            metrics["sections_run"] = simulate_runs.run_sections_cmd(sim, traj, args, note)
        if getattr(args, "executed", None):
            step("executed")
            simulate_runs.run_executed(sim, traj, args.executed, os.path.join(args.out, "executed"),
                                       planned=metrics, say=note)
        output.set_bar(bar, len(stages), postfix="done")
    if args.json:
        output.emit_json(metrics)
        print(f"simulation wall time {wall_s:.2f} s (incl. JIT compile)", file=sys.stderr)
    else:
        print(format_table(metrics))
        print(f"simulation wall time {wall_s:.2f} s (incl. JIT compile)")
        print(f"outputs  {args.out}: {', '.join(OUTPUT_FILES)}")
    return 0
