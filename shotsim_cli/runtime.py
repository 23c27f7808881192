"""The runtime configuration of the processes shotsim starts: every SHOTSIM_* environment variable and every XLA
flag, read and applied here and nowhere else (the libraries take these settings as arguments or through their
setters). `apply()` runs in `shotsim_cli.main.main()`, the demo and bench/ (bench/_common.py); the test suite
calls `apply_for_tests()` from tests/conftest.py. Nothing is applied at `import shotsim`.

One convention for every on/off variable (`flag`): set and not "0" means on; `SHOTSIM_NO_<THING>=1` turns a
default off. Every variable is in VARIABLES and in README.md's table (a test keeps the three equal).

XLA options (`xla_options`): `--xla_cpu_use_fusion_emitters=false`, XLA:CPU's classic LLVM elemental emitters
instead of its newer MLIR fusion emitters (compilations take less CPU, the kernel runs at the same speed:
BENCHMARKS.md "XLA:CPU emitters"; results are the same model to float32 rounding; accelerators ignore it), and one XLA host device per core (`--xla_force_host_platform_device_count`, so that a CPU machine shards
a batch over its cores as a GPU node does over its GPUs; SHOTSIM_HOST_DEVICES sets the count). They go into
XLA_FLAGS, which XLA reads once per process before jax's first computation: `apply()` must run before that, and
child processes (Ray workers, the CLI in a subprocess) inherit them. A flag the user already named in XLA_FLAGS
is left as the user set it; SHOTSIM_NO_XLA_OPTIONS=1 leaves out the compiler options (XLA's own defaults).

The test suite's settings (`apply_for_tests`): the coarser size ladder 4 (fewer padded shapes, fewer
compilations; results never depend on it), one LLVM code-generation thread per compilation
(`--xla_cpu_parallel_codegen_split_count=1`: two workers already fill two cores) and LLVM optimisation level 0
(`--xla_backend_optimization_level=0`: the suite is compile-bound; every test passes at the default level
too), a private persistent compilation cache (SHOTSIM_TEST_NO_COMPILE_CACHE=1: none), the user's own
XLA_FLAGS kept in SHOTSIM_TEST_USER_XLA_FLAGS (a child process can run under them), and jax's report of the
constants a trace captures (`JAX_CAPTURED_CONSTANTS_WARN_BYTES` = TEST_CAPTURED_BYTES, with where they were
captured): a scene, layer or plan closed over by a jitted function instead of passed to it becomes constants of
the program, whose persistent-cache key then changes with the data (BENCHMARKS.md "A new scan of the same size
class"); the suite turns that warning into a failure (pyproject.toml, filterwarnings).
"""
from __future__ import annotations

import os
import sys
from typing import NamedTuple


class Variable(NamedTuple):
    """One environment variable: its default (as the user would write it; "" for unset) and what it does."""

    name: str
    default: str
    meaning: str


VARIABLES = (
    Variable("SHOTSIM_CACHE", "~/.cache/shotsim", "the project cache: built scenes, XLA's compilation cache (xla/), "
             "the command line's stored executables (exe/)"),
    Variable("SHOTSIM_NO_COMPILE_CACHE", "", "1: no persistent compilation cache and no stored executables "
             "(every process compiles afresh)"),
    Variable("SHOTSIM_NO_XLA_OPTIONS", "", "1: shotsim's XLA compiler options (the classic CPU emitters) are not "
             "added to XLA_FLAGS: XLA's defaults"),
    Variable("SHOTSIM_HOST_DEVICES", "the number of cores", "XLA host devices on a CPU machine (batches and "
             "lining chunks are spread over them)"),
    Variable("SHOTSIM_SIZE_LADDER", "1.189 (2^(1/4))", "ratio of the size ladder padded sizes lie on, in (1, 16] "
             "(coarser: fewer compilations, more padding; results do not depend on it)"),
    Variable("SHOTSIM_DEBUG", "", "1: print the traceback of an error besides its one line"),
    Variable("SHOTSIM_PROGRESS", "", "1: draw progress bars on stderr even when it is not a terminal (a log "
             "file); never under -q or --json"),
    Variable("SHOTSIM_RUNS", "runs", "where `make demo` writes (SHOTSIM_RUNS/demo/)"),
    Variable("SHOTSIM_DEMO_GRID", "", "a grid file (TOML) `make demo` sweeps instead of Table 1"),
    Variable("SHOTSIM_TEST_NO_COMPILE_CACHE", "", "test suite: 1 for no private compilation cache (to measure it)"),
    Variable("SHOTSIM_TEST_COMPILE_REPORT", "", "test suite: 1 to print the tests and functions that spent the "
             "most time compiling"),
    Variable("SHOTSIM_TEST_USER_XLA_FLAGS", "", "test suite (set by it): XLA_FLAGS as the user gave them, for "
             "child processes that must run under them"),
    Variable("SHOTSIM_FD_POINTS", "", "test suite: the number of random points of the objective's finite-"
             "difference check (tests/test_objective.py)"),
    Variable("SHOTSIM_GPU_BENCH_QUICK", "", "bench/gpu.sh: 1 for a quick run on any machine (its test)"),
)
NAMES = tuple(v.name for v in VARIABLES)

CPU_OPTIONS = {"xla_cpu_use_fusion_emitters": "false"}
HOST_DEVICES_FLAG = "xla_force_host_platform_device_count"
TEST_OPTIONS = {"xla_cpu_parallel_codegen_split_count": "1", "xla_backend_optimization_level": "0"}
TEST_LADDER = "4"
TEST_CAPTURED_BYTES = 16 * 1024     # constants a test's program may capture: a few small tables, no per-face array


def _check(name: str) -> str:
    if name not in NAMES:
        raise KeyError(f"{name} is not one of shotsim's environment variables (shotsim_cli.runtime.VARIABLES)")
    return name


def value(name: str, environ=None) -> str:
    """The variable's value, "" when unset."""
    return (os.environ if environ is None else environ).get(_check(name), "")


def flag(name: str, environ=None) -> bool:
    """An on/off variable: on when set to anything but "" or "0"."""
    return value(name, environ) not in ("", "0")


def cache_root(environ=None) -> str:
    """The project cache directory: SHOTSIM_CACHE, or ~/.cache/shotsim."""
    return value("SHOTSIM_CACHE", environ) or os.path.join(os.path.expanduser("~"), ".cache", "shotsim")


def runs_root(environ=None) -> str:
    """Where the demo writes: SHOTSIM_RUNS, or ./runs."""
    return value("SHOTSIM_RUNS", environ) or "runs"


def demo_grid(environ=None) -> str | None:
    """The demo's grid file (SHOTSIM_DEMO_GRID), or None for Table 1."""
    return value("SHOTSIM_DEMO_GRID", environ) or None


def debug(environ=None) -> bool:
    return flag("SHOTSIM_DEBUG", environ)


def progress(environ=None) -> bool:
    return flag("SHOTSIM_PROGRESS", environ)


def size_ladder(environ=None) -> float | None:
    """SHOTSIM_SIZE_LADDER as a number (None when unset); InputError when it is not a ratio in (1, 16]."""
    from shotsim.batching import check_ladder

    v = value("SHOTSIM_SIZE_LADDER", environ)
    return check_ladder(v) if v else None


# ------------------------------------------------------------------------------------------ XLA flags
def add_xla_flags(options: dict, environ=None) -> list[str]:
    """Append "--name=value" for every option whose flag XLA_FLAGS does not name yet; returns those added."""
    env = os.environ if environ is None else environ
    current = env.get("XLA_FLAGS", "")
    added = [f"--{k}={v}" for k, v in options.items() if k not in current]
    if added:
        env["XLA_FLAGS"] = " ".join([current] + added).strip()
    return added


def xla_options(environ=None, *, host_devices: bool = True) -> dict:
    """shotsim's XLA options ({flag: value}, the module docstring): the CPU emitters (not under
    SHOTSIM_NO_XLA_OPTIONS) and, with host_devices, one host device per core (SHOTSIM_HOST_DEVICES)."""
    out = {} if flag("SHOTSIM_NO_XLA_OPTIONS", environ) else dict(CPU_OPTIONS)
    if host_devices:
        out[HOST_DEVICES_FLAG] = value("SHOTSIM_HOST_DEVICES", environ) or str(os.cpu_count() or 1)
    return out


# ------------------------------------------------------------------------------------------ apply
def enable_compile_cache(root: str | None = None, environ=None) -> str | None:
    """JAX's persistent compilation cache under <root>/xla (shotsim.compile_cache.enable) and the command
    line's executable cache beside it (shotsim_cli.exe_cache); root default cache_root(). Nothing under
    SHOTSIM_NO_COMPILE_CACHE. Returns the XLA cache directory or None."""
    from shotsim import compile_cache
    from shotsim_cli import exe_cache

    if flag("SHOTSIM_NO_COMPILE_CACHE", environ):
        return None
    root = root or cache_root(environ)
    path = compile_cache.enable(root)
    exe_cache.enable(root)
    return path


def apply(*, host_devices: bool = True, compile_cache: bool = False, environ=None) -> dict:
    """Apply the environment to this process before jax's first computation: shotsim's XLA options into
    XLA_FLAGS (xla_options; too late once jax has computed: then nothing changes and nothing fails), the
    project cache directory (shotsim.compile_cache.set_project_cache_dir) and the default size ladder
    (shotsim.batching.set_default_ladder); with compile_cache, the persistent caches (enable_compile_cache).
    Returns {"xla_flags": the flags added, "cache": the cache root, "ladder": the ladder or None,
    "compile_cache": its directory or None}."""
    from shotsim import batching
    from shotsim import compile_cache as cc

    flags = [] if "jax" in sys.modules else add_xla_flags(xla_options(environ, host_devices=host_devices), environ)
    root = cache_root(environ)
    cc.set_project_cache_dir(root)
    ladder = size_ladder(environ)
    batching.set_default_ladder(ladder)
    cache = enable_compile_cache(root, environ) if compile_cache else None
    return {"xla_flags": flags, "cache": root, "ladder": ladder, "compile_cache": cache}


def apply_for_tests(environ=None) -> dict:
    """The test suite's settings (module docstring), before any test module imports jax; child processes inherit
    them through the environment. Returns apply()'s dict plus "test_cache": the private XLA cache directory
    (remove it at the end) or None."""
    import tempfile

    env = os.environ if environ is None else environ
    env.setdefault("SHOTSIM_TEST_USER_XLA_FLAGS", env.get("XLA_FLAGS", ""))
    env.setdefault("SHOTSIM_SIZE_LADDER", TEST_LADDER)
    # the command line's children on 2 XLA host devices whatever the core count, so that a 64-core machine runs
    # the shards of the 2-core one that timed the suite (results do not depend on the count)
    env.setdefault("SHOTSIM_HOST_DEVICES", "2")
    test_cache = None
    if "JAX_COMPILATION_CACHE_DIR" not in env and not flag("SHOTSIM_TEST_NO_COMPILE_CACHE", env):
        test_cache = tempfile.mkdtemp(prefix="shotsim-test-xla-")
        env["JAX_COMPILATION_CACHE_DIR"] = test_cache
        env.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
        env.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "-1")
    env.setdefault("JAX_CAPTURED_CONSTANTS_WARN_BYTES", str(TEST_CAPTURED_BYTES))
    env.setdefault("JAX_CAPTURED_CONSTANTS_REPORT_FRAMES", "4")
    add_xla_flags(TEST_OPTIONS, env)
    out = apply(host_devices=False, environ=env)
    return dict(out, test_cache=test_cache)
