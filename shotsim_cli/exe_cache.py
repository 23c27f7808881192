"""The executable cache of the console script (installed by `shotsim_cli.main`; shotsim.compile_cache's executor).

jax's persistent cache skips XLA only: tracing and lowering still run in every process (about a second per
kernel: BENCHMARKS.md "Latency"). `run` keeps the whole compiled executable of the few big entry points that the core
calls through `shotsim.compile_cache.call` (serialized with jax.experimental.serialize_executable) in
`<cache_root>/exe`, keyed by the function, the source of its package, the static arguments' repr, the arguments'
tree, shapes, dtypes and shardings, and the jax version, backend and devices: a second process loads it and runs
it with no trace. Under a jax transformation (tracers), with a static argument without a stable repr or on any
load error it is the plain jitted call (an entry that fails to load or to run is removed and compiled again).
The key holds the sha256 of the package's sources, so any edit of them compiles these afresh, in full (XLA's
cache is off for that compile: see _compile_and_store). At most EXE_MAX_BYTES, least recently used removed
first. Entries are pickles: the cache directory must be the user's own, as for jax's cache. A second process
loads an entry in a fraction of the time a trace takes.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import sys

from shotsim import compile_cache

EXE_FORMAT = 1                  # bump when the stored entry layout changes
EXE_MAX_BYTES = 512 << 20       # stored executables beyond this: the least recently used are removed
_state = {"exe_dir": None}      # set by enable(): where executables are kept
_loaded: dict = {}              # key -> jax.stages.Compiled, this process
_unchecked: dict = {}           # key -> a stored one `prepare` loaded, not yet run (its first `run` checks it)
_digests: dict = {}             # top-level package -> sha256 of its sources, this process


def enable(cache_root: str) -> str:
    """Keep executables under `<cache_root>/exe` and install `run` as shotsim.compile_cache's executor;
    returns that directory (shotsim_cli.runtime.enable_compile_cache calls it unless the user opted out)."""
    _state["exe_dir"] = os.path.join(os.path.abspath(cache_root), "exe")
    compile_cache.set_executor(run, prepare)
    return _state["exe_dir"]


def run(jitted, args: tuple, static: dict):
    """jitted(*args, **static) through the executable cache (module docstring)."""
    import jax

    leaves, tree = jax.tree_util.tree_flatten(args)
    if _state["exe_dir"] is None or any(isinstance(x, jax.core.Tracer) for x in leaves):
        return jitted(*args, **static)
    key = _key(jitted, leaves, tree, static)
    if key is None:
        return jitted(*args, **static)
    if key in _loaded:
        return _loaded[key](*args)
    compiled = _unchecked.pop(key, None)
    compiled = _load(key) if compiled is None else compiled
    if compiled is not None:
        try:                                       # a bad entry may fail only when it runs: check the first run
            out = jax.block_until_ready(compiled(*args))
            _loaded[key] = compiled
            return out
        except Exception:
            _remove(key)
    _loaded[key] = _compile_and_store(jitted, args, static, key)
    return _loaded[key](*args)


def prepare(jitted, args: tuple, static: dict) -> None:
    """Ready jitted's executable for these arguments without running it (shotsim.compile_cache.prepare): a stored
    one loaded (its first `run` checks it, as any loaded entry), or compiled and stored; the plain
    lower().compile() where `run` would make the plain call."""
    import jax

    leaves, tree = jax.tree_util.tree_flatten(args)
    key = None if _state["exe_dir"] is None else _key(jitted, leaves, tree, static)
    if key is None:
        jitted.lower(*args, **static).compile()
    elif key not in _loaded and key not in _unchecked:
        compiled = _load(key)
        if compiled is not None:
            _unchecked[key] = compiled
        else:
            _loaded[key] = _compile_and_store(jitted, args, static, key)


def _remove(key: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(os.path.join(_state["exe_dir"], key + ".bin"))


def _source_digest(module_name: str) -> str | None:
    """sha256 of the .py files of a module's top-level package (what its traces are made of), cached; None for
    a module without a file (__main__ of `python -c`)."""
    top = module_name.split(".")[0]
    if top not in _digests:
        file = getattr(sys.modules.get(top), "__file__", None)
        if not file:
            return None
        root = os.path.dirname(os.path.abspath(file))
        h = hashlib.sha256()
        for d, _, files in sorted(os.walk(root)):
            for f in sorted(files):
                if f.endswith(".py"):
                    with open(os.path.join(d, f), "rb") as fh:
                        h.update(f.encode() + b"\0" + fh.read())
        _digests[top] = h.hexdigest()
    return _digests[top]


def _key(jitted, leaves, tree, static) -> str | None:
    """Entry name `<function>-<sha256>` or None when a static argument has no stable repr."""
    import jax
    import numpy as np

    text, digest = repr(sorted(static.items())), _source_digest(getattr(jitted, "__module__", None) or "__main__")
    if " at 0x" in text or digest is None:
        return None
    name = getattr(jitted, "__name__", "fn")
    dtype = lambda x: str(x.dtype if hasattr(x, "dtype") else np.result_type(x))
    args = [(np.shape(x), dtype(x), bool(getattr(x, "weak_type", False)),
             repr(x.sharding) if isinstance(x, jax.Array) else type(x).__name__) for x in leaves]
    parts = [EXE_FORMAT, jitted.__module__, name, digest, text,
             str(tree), args, jax.__version__, jax.default_backend(), [str(d) for d in jax.devices()],
             os.environ.get("XLA_FLAGS", ""), bool(jax.config.jax_enable_x64)]
    return f"{name}-{hashlib.sha256(repr(parts).encode()).hexdigest()[:32]}"


def _load(key: str):
    """The stored executable of key (jax.stages.Compiled), or None (missing or unusable: removed)."""
    import jax
    from jax.experimental import serialize_executable

    path = os.path.join(_state["exe_dir"], key + ".bin")
    if not os.path.exists(path):
        return None
    try:
        with open(path, "rb") as fh:
            blob, in_tree, out_tree, device_ids = pickle.load(fh)
        os.utime(path)                             # recently used (trimmed last)
        by_id = {d.id: d for d in jax.devices()}
        return serialize_executable.deserialize_and_load(blob, in_tree, out_tree,
                                                         execution_devices=[by_id[i] for i in device_ids])
    except Exception:                              # stale or corrupt: compile again
        _remove(key)
        return None


def _compile_and_store(jitted, args, static, key: str):
    """Lower and compile (XLA's disk cache off for this one, in this thread only: an executable loaded from it
    does not serialize again on CPU; a compilation running meanwhile in another thread, such as the sweep
    engine's kernels, still reads and fills it), store it under key (best effort) and return it."""
    import jax
    from jax.experimental import serialize_executable

    from shotsim.atomic import write_bytes

    from jax._src import config as jax_config

    lowered = jitted.lower(*args, **static)
    _decide_xla_cache_first()
    with jax_config.enable_compilation_cache(False):      # this thread only: others' compilations still use it
        compiled = lowered.compile()
    try:
        blob, in_tree, out_tree = serialize_executable.serialize(compiled)
        devices = sorted({d.id for s in jax.tree_util.tree_leaves(compiled.input_shardings) for d in s.device_set})
        write_bytes(os.path.join(_state["exe_dir"], key + ".bin"), pickle.dumps((blob, in_tree, out_tree, devices)),
                    makedirs=True)
        _trim(_state["exe_dir"], EXE_MAX_BYTES)
    except Exception:                              # not serializable here, or an unwritable cache: just run it
        pass
    return compiled


def _decide_xla_cache_first() -> None:
    """jax decides ONCE per process, at its first compilation, whether the persistent XLA cache is used
    (jax._src.compilation_cache.is_cache_used, memoised). Have it decide now, with the cache on: were the first
    compilation of a process this module's own (the cache off around it), every later one would neither read
    nor fill the XLA cache (a first run on a fresh cache wrote nothing to xla/)."""
    from jax._src import compilation_cache, xla_bridge

    compilation_cache.is_cache_used(xla_bridge.get_backend())


def _trim(folder: str, max_bytes: int) -> None:
    """Remove the least recently used entries (oldest mtime) of folder until it holds <= max_bytes."""
    entries = []
    for f in os.listdir(folder):
        with contextlib.suppress(OSError):
            st = os.stat(os.path.join(folder, f))
            entries.append((st.st_mtime, st.st_size, f))
    total = sum(e[1] for e in entries)
    for _, size, f in sorted(entries):
        if total <= max_bytes:
            break
        with contextlib.suppress(OSError):
            os.unlink(os.path.join(folder, f))
        total -= size
