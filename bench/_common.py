"""Shared set-up of the benchmarks (imported before jax)."""
from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def apply_runtime(host_devices: bool = False) -> None:
    """The command line's runtime settings (shotsim_cli.runtime.apply: shotsim's XLA options, the cache directory,
    the size ladder of the environment; with host_devices one XLA host device per core). Before jax loads."""
    from shotsim_cli import runtime

    runtime.apply(host_devices=host_devices)


apply_runtime()                    # every benchmark compiles as the command line does


def force_host_devices() -> None:
    """One XLA host device per core (SHOTSIM_HOST_DEVICES overrides), so a CPU run shards a batch the way a
    multi-GPU node does (no effect on GPUs). Must run before jax is imported."""
    apply_runtime(host_devices=True)


def load_bench_scene(path: str | None):
    """A scene file, or the default tunnel (built and cached by planner) when path is None."""
    from shotsim import load_scene
    if path:
        return load_scene(path)
    from planner.scene_build import default_scene
    return default_scene()


def describe_devices() -> str:
    import jax
    dev = jax.devices()[0]
    return f"{dev.platform} {getattr(dev, 'device_kind', '')} x{jax.device_count()}  jax {jax.__version__}"


def add_step_sample_arguments(ap) -> None:
    """The flags of the kernel micro-benchmarks' step sample (bench/kernel_profile.py, kernel_variants.py):
    --scene, --sets Table 1 sets drawn with --seed, the first --max-steps of their flat step list."""
    ap.add_argument("--scene", help="scene .npz (default: the built-in default tunnel)")
    ap.add_argument("--sets", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-steps", type=int, default=40960)


def emit_json(out: dict, path: str | None) -> None:
    """Print a benchmark's result object as indented JSON, and write it to path (when given) as well."""
    import json

    text = json.dumps(out, indent=2, default=float)
    print(text)
    if path:
        with open(path, "w") as fh:
            fh.write(text + "\n")
