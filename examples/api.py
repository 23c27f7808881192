"""Use shotsim from Python: build a small tunnel, simulate one trajectory, read a sweep dataset with pandas.

    python examples/api.py [SWEEP_DIR]

SWEEP_DIR: a dataset written by `shotsim sweep grid --grid examples/grid.toml --out SWEEP_DIR` (optional).
Metric names (mean_cm, nstd, coverage, ..._1_3, ..._2_3): docs/design.md §11.
"""
import sys

from planner.scene_build import build_scene
from planner.tunnel import make_tunnel
from shotsim import Simulator, Trajectory

# A 2 m piece of the default tunnel profile with coarse 40 cm² faces (quick; the default is 8 m at 9 cm²).
scene = build_scene(make_tunnel(length=2.0, face_area_cm2=40.0, seed=0), name="example")
sim = Simulator(scene)

traj = Trajectory(path="straight-circles", speed=0.3, radius=0.2, frequency=4.0)
out = sim.run(traj)
print(f"{traj}: {int(out.n_steps)} steps")
for name in ("mean_cm", "std_cm", "nstd", "max_cm", "coverage", "nstd_1_3", "projection_time_s"):
    print(f"  {name:18s} {float(out.metrics[name]):.4g}")

if len(sys.argv) > 1:
    from results import load_pandas
    df = load_pandas([sys.argv[1]])                  # one row per set, every column and dtype kept
    best = df.sort_values("nstd").head(3)
    print(best[["run_id", "speed", "radius", "mean_cm", "nstd", "coverage"]].to_string(index=False))
