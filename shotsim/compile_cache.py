"""JAX's persistent compilation cache under a project cache directory (stdlib only until jax is loaded).

`enable(cache_root)` points jax at `<cache_root>/xla` so that a second process compiling the same
computations (same shapes, same static Layout / SimSpec) loads the executables from disk instead of
running XLA again: a second `shotsim simulate` on the same scene size class skips the kernel's compilation
(BENCHMARKS.md "Latency").

Settings, and why:
- jax_persistent_cache_min_compile_time_secs = MIN_COMPILE_TIME_S (0: every compilation; jax's default is
  1 s): besides the kernel, one `shotsim simulate` compiles dozens of small computations (the sizing passes,
  the metrics, eager one-op jits), each under jax's floor but together seconds; with jax's default all of
  those compile again in every process. They add some small files per scene size class.
- jax_persistent_cache_min_entry_size_bytes = -1: no size floor (an executable of a few kB is still worth a
  disk read; -1 also stops jax from raising the floor for some file systems).
- jax_compilation_cache_max_size = MAX_SIZE_BYTES (1 GiB): least recently used entries are evicted beyond
  it, so the directory cannot grow without bound across jax versions and scenes.

Who enables it: the command line (shotsim_cli.runtime.enable_compile_cache, which honours the user's opt-out
SHOTSIM_NO_COMPILE_CACHE); this module reads no environment variable of shotsim's. Settings the user already
gave jax through its own JAX_* environment variables win over these.

Executables (`call`): jax's cache skips XLA only; tracing and lowering still run in every process (~0.5-1.5 s
per kernel on a loaded 2-core machine). The few big entry points (simulate_one, the sweep's batch kernel
simulate_many, the sizing passes, lining_metrics) are called through `call(jitted, *args, **static)`: plainly by
default, or by the executor installed with `set_executor`; `prepare(jitted, *args, **static)` readies one ahead of
its first call without running it (the sweep engine's batch kernel, while the sets are sized). The console
script installs `shotsim_cli.exe_cache` (whole compiled executables serialized under `<cache_root>/exe`, loaded by
a second process without tracing); the store lives there, not in the core, which needs only jax and numpy.
"""
from __future__ import annotations

import os
import sys

MIN_COMPILE_TIME_S = 0.0
MAX_SIZE_BYTES = 1 << 30
DEFAULT_CACHE_DIR = os.path.join("~", ".cache", "shotsim")
# set_executor(): how `call` runs a jitted entry point (None: plainly); set_project_cache_dir(): the cache root
_state = {"executor": None, "compiler": None, "cache_dir": None}


def project_cache_dir() -> str:
    """The project's cache directory (scenes, compiled kernels): the one set by set_project_cache_dir (the
    command line's SHOTSIM_CACHE, shotsim_cli.runtime), else ~/.cache/shotsim."""
    return _state["cache_dir"] or os.path.expanduser(DEFAULT_CACHE_DIR)


def set_project_cache_dir(path: str | None) -> str | None:
    """Set the project's cache directory (None: the default); returns the previous setting."""
    prev = _state["cache_dir"]
    _state["cache_dir"] = None if path is None else os.fspath(path)
    return prev


def settings(cache_root: str) -> dict:
    """The jax config options enable() sets: {option name: value}."""
    return {
        "jax_compilation_cache_dir": os.path.join(os.path.abspath(cache_root), "xla"),
        "jax_persistent_cache_min_compile_time_secs": MIN_COMPILE_TIME_S,
        "jax_persistent_cache_min_entry_size_bytes": -1,
        "jax_compilation_cache_max_size": MAX_SIZE_BYTES,
    }


def enable(cache_root: str) -> str:
    """Turn on the persistent compilation cache in `<cache_root>/xla`; returns that directory. Before jax is
    imported this only sets JAX_* environment variables (jax reads them when it loads, and child processes
    inherit them), so it costs nothing on commands that never load jax; after, it updates jax.config. A JAX_*
    variable already set by the user is left alone."""
    opts = {k: v for k, v in settings(cache_root).items() if k.upper() not in os.environ}
    path = opts.get("jax_compilation_cache_dir") or os.environ["JAX_COMPILATION_CACHE_DIR"]
    os.makedirs(path, exist_ok=True)
    if "jax" in sys.modules:
        import jax
        for k, v in opts.items():
            jax.config.update(k, v)
    else:
        for k, v in opts.items():
            os.environ[k.upper()] = str(v)
    return path


# ------------------------------------------------------------------------------------------ executables
def set_executor(executor, compiler=None) -> None:
    """Run `call`'s entry points through executor(jitted, args (tuple), static (dict)) -> outputs (the CLI's
    executable cache, shotsim_cli.exe_cache), and `prepare`'s through compiler(jitted, args, static) (the same
    cache, filled or read without running); None: plain jitted calls again."""
    _state["executor"], _state["compiler"] = executor, compiler


def call(jitted, *args, **static):
    """jitted(*args, **static), through the installed executor if any (set_executor); jitted: a jax.jit
    function whose keyword arguments are its static arguments. Same results: the same executable."""
    executor = _state["executor"]
    return jitted(*args, **static) if executor is None else executor(jitted, args, static)


def prepare(jitted, *args, **static) -> None:
    """Make a later `call(jitted, *args, **static)` (the same shapes, dtypes and statics) find its executable
    ready, without running it: through the installed compiler (set_executor; the CLI's stored executables:
    loaded, or compiled and stored), else jitted.lower(*args, **static).compile(), which fills jax's own caches
    (the in-process one and the persistent one)."""
    compiler = _state["compiler"]
    if compiler is None:
        jitted.lower(*args, **static).compile()
    else:
        compiler(jitted, args, static)
