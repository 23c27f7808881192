"""Planner parts on their own: analytic IK (10,000 random poses per robot) and the coal collision world on the
default tunnel (build, in_collision and min_distance per configuration).

    .venv/bin/python bench/planner_parts.py [ik|collision]      (default: both)
"""
from __future__ import annotations

import sys
import time

import _common  # noqa: F401  (sys.path)

import numpy as np  # noqa: E402


def bench_ik() -> None:
    """IK cost per pose, every robot."""
    from planner.ik import ik_all
    from planner.robot import ROBOTS, load_robot

    for name in ROBOTS:
        robot = load_robot(name)
        T = robot.base_T_flange(np.random.default_rng(0).uniform(robot.q_lower, robot.q_upper, (10_000, 6)))
        ik_all(robot, T[:10])
        t = time.perf_counter()
        res = ik_all(robot, T)
        dt = time.perf_counter() - t
        print(f"{name}: {dt / len(T) * 1e6:.1f} us/pose (10,000 poses, K = {res.q.shape[1]}, "
              f"{res.valid.sum(1).mean():.1f} valid solutions per pose)")


def bench_collision() -> None:
    """CollisionWorld cost per configuration on the default tunnel: IK solutions of wall poses and random ones."""
    import trimesh

    from planner.cell import default_cell
    from planner.collision import CollisionWorld
    from planner.ik import ik_tcp
    from planner.robot import load_robot
    from planner.scene_build import default_mesh_path

    robot, cell = load_robot(), default_cell()
    mesh = trimesh.load(default_mesh_path(), process=False)
    t = time.perf_counter()
    world = CollisionWorld(robot, cell, mesh)
    print(f"world build ({len(mesh.faces)} faces): {time.perf_counter() - t:.2f} s")
    th = np.radians(np.linspace(-34.0, 214.0, 125))
    p = np.stack([4.35 * np.cos(th), np.zeros_like(th), 2.55 + 4.35 * np.sin(th)], -1)
    z = (p - [0.0, 0.0, 2.55]) / 4.35
    y = np.tile([0.0, 1.0, 0.0], (len(z), 1))
    T = np.zeros((len(z), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = np.cross(y, z), y, z, p, 1
    ik = ik_tcp(robot, cell, T)
    sets = {"wall IK solutions": ik.q[ik.valid],
            "random in limits": np.random.default_rng(0).uniform(robot.q_lower, robot.q_upper, (5000, 6))}
    for name, q in sets.items():
        for fn in (world.in_collision, world.min_distance):
            m = len(q) if fn == world.in_collision else min(len(q), 1000)
            t = time.perf_counter()
            r = fn(q[:m])
            dt = (time.perf_counter() - t) / m
            frac = f"{np.mean(r):.1%} colliding" if r.dtype == bool else f"min {r.min():.3f} m"
            print(f"{fn.__name__:13s} {name:18s}: {dt * 1e6:7.1f} us/configuration ({m} configurations, {frac})")


if __name__ == "__main__":
    which = sys.argv[1:] or ["ik", "collision"]
    for w in which:
        {"ik": bench_ik, "collision": bench_collision}[w]()
