"""Latency: the persistent compilation cache (a second process loads the kernel from disk), size classes
(a new mesh of the same class reuses the compiled kernel, with its own values) and a jax-free start-up."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from shotsim import compile_cache
from shotsim_cli import exe_cache

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OPT_OUT = "SHOTSIM_NO_COMPILE_CACHE"

# One process: enable the cache under argv[1] BEFORE jax loads (as the CLI does), jit the culled kernel on a
# tiny flat wall and report whether jax's compiler logged a persistent-cache hit for it.
KERNEL_RUN = r"""
import json, logging, sys
from shotsim_cli import runtime
path = runtime.enable_compile_cache(sys.argv[1])
assert "jax" not in sys.modules
import jax, jax.numpy as jnp
msgs = []
class Keep(logging.Handler):
    def emit(self, record):
        msgs.append(record.getMessage())
log = logging.getLogger("jax._src.compiler")
log.setLevel(logging.DEBUG)
log.addHandler(Keep())
from planner.scene_build import build_scene, flat_wall
from shotsim import deposit, prepare
dev, lay = prepare(build_scene(flat_wall(width=1.0, height=1.0, x=1.5, face_area_cm2=60.0, z0=0.5),
                               axis_xz=(0.0, 1.0), ground_z=0.0))
tcp = jnp.asarray([[1.0, -0.1, 1.0], [1.0, 0.1, 1.0]], jnp.float32)
axis = jnp.asarray([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]], jnp.float32)
h = jax.jit(deposit, static_argnums=1)(dev, lay, tcp, axis, jnp.full(2, 2e-4, jnp.float32))
print(json.dumps({"dir": path, "sum": float(h.sum()), "env": jax.config.jax_compilation_cache_dir,
                  "hit": any("cache hit for 'jit_deposit'" in m for m in msgs)}))
"""


def _run_kernel(cache_root, **env):
    e = {k: v for k, v in os.environ.items() if not k.startswith("JAX_") and k != OPT_OUT}
    e.update(env, JAX_PLATFORMS="cpu", PYTHONPATH=ROOT)
    p = subprocess.run([sys.executable, "-c", KERNEL_RUN, str(cache_root)], env=e, capture_output=True, text=True,
                       timeout=600, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def _files(d):
    return sorted(os.path.join(r, f) for r, _, fs in os.walk(d) for f in fs)


def test_second_process_loads_the_kernel_from_the_cache(tmp_path):
    first = _run_kernel(tmp_path)
    xla = str(tmp_path / "xla")
    assert first["dir"] == xla == first["env"] and not first["hit"] and first["sum"] > 0
    stored = _files(xla)
    assert stored, "the first process wrote no cache entry"
    second = _run_kernel(tmp_path)
    assert second["hit"], "the second process compiled the kernel again"
    assert second["sum"] == first["sum"]
    assert _files(xla) == stored                                        # nothing new compiled and written


def test_opt_out(tmp_path, monkeypatch):
    from shotsim_cli import runtime

    monkeypatch.setenv(OPT_OUT, "1")
    assert runtime.enable_compile_cache(str(tmp_path)) is None
    assert not (tmp_path / "xla").exists() and not (tmp_path / "exe").exists()
    monkeypatch.setenv(OPT_OUT, "0")                 # "0": not set
    assert runtime.flag(OPT_OUT) is False
    s = compile_cache.settings(str(tmp_path))
    assert s["jax_compilation_cache_dir"] == str(tmp_path / "xla")
    assert s["jax_persistent_cache_min_compile_time_secs"] == compile_cache.MIN_COMPILE_TIME_S < 1.0  # jax: 1 s


def test_opt_out_in_a_process(tmp_path):
    out = _run_kernel(tmp_path, SHOTSIM_NO_COMPILE_CACHE="1")
    assert out["dir"] is None and out["env"] is None and not out["hit"]
    assert not (tmp_path / "xla").exists()


def test_start_up_does_not_import_jax(tmp_path):
    """`shotsim tunnel` never loads jax; the console script (argv None) turns the cache on through JAX_*
    environment variables only, an in-process caller (argv given) does not."""
    code = ("import os, sys; from shotsim_cli.main import main; args = ['tunnel', '--out', sys.argv[1], '--length', "
            "'1', '--face-area-cm2', '60']; rc = main(args); given = os.environ.get('JAX_COMPILATION_CACHE_DIR'); "
            "sys.argv = ['shotsim'] + args; rc2 = main(); import shotsim; assert shotsim.__all__; "
            "print(rc, rc2, given, os.environ.get('JAX_COMPILATION_CACHE_DIR'), 'jax' in sys.modules)")
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_") and k != OPT_OUT}
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path / "t.ply")], capture_output=True, text=True,
                       timeout=300, cwd=ROOT, env=dict(env, PYTHONPATH=ROOT, SHOTSIM_CACHE=str(tmp_path)))
    assert p.returncode == 0, p.stderr[-3000:]
    assert p.stdout.split()[-5:] == ["0", "0", "None", str(tmp_path / "xla"), "False"], p.stdout
    assert (tmp_path / "xla").is_dir()


def test_lazy_exports_resolve():
    import shotsim
    for name in shotsim.__all__:
        assert getattr(shotsim, name) is not None
    with pytest.raises(AttributeError):
        shotsim.no_such_name  # noqa: B018


def test_new_mesh_of_the_same_size_class_compiles_once(coarse_scene):
    """Two different meshes (relief seed, face size: 10560 and 10340 faces) share a size class: one compile
    of simulate_one serves both, and each result still equals the float64 reference on its own mesh."""
    from planner.scene_build import build_scene
    from planner.tunnel import make_tunnel
    from shotsim import Simulator, Trajectory, reference
    from shotsim.simulate import Shapes, simulate_one

    other = build_scene(make_tunnel(length=2.0, face_area_cm2=41.0, seed=4), name="coarse-41")
    sims = [Simulator(coarse_scene), Simulator(other)]
    assert coarse_scene.n_faces != other.n_faces and sims[0].layout == sims[1].layout
    traj = Trajectory(path="straight", speed=0.5, y0=0.1)
    sh = [s.shapes(traj) for s in sims]
    shapes = Shapes(max(s.n_vertices for s in sh), max(s.n_steps for s in sh), 0)
    sizes = []
    for sim in sims:
        sizes.append(simulate_one._cache_size())
        out = sim.run(traj, shapes)
        v = np.asarray(out.valid)
        tcp, axis, vol = (np.asarray(a)[v] for a in (out.tcp, out.axis, out.volume))
        h = np.asarray(sim.to_mesh_order(out.heightmap), np.float64)       # the shared compiled kernel's
        ref = reference.deposit(sim.scene.vertices, sim.scene.faces, tcp, axis, vol)
        assert h.shape == (sim.scene.n_faces,) and ref.max() > 0
        assert np.abs(h - ref).max() <= 1e-4 * ref.max()
    assert simulate_one._cache_size() == sizes[1]                     # the second mesh: no new compile



# One process with the cache on (as the CLI): simulate one set on a saved scene and run one program of jax's own
# path; report which functions jax traced, the heightmap's bytes (sha256), the stored executables and the files
# of jax's XLA cache.
EXE_RUN = r"""
import hashlib, json, os, sys
from shotsim_cli import runtime
runtime.apply(host_devices=False)                 # the suite's settings (the ladder) from the inherited environment
runtime.enable_compile_cache(sys.argv[1])
import jax, jax.monitoring, numpy as np
traced = set()
jax.monitoring.register_event_duration_secs_listener(
    lambda ev, d, **kw: traced.add(kw.get("fun_name")) if ev == "/jax/core/compile/jaxpr_trace_duration" else None)
from shotsim import Simulator, Trajectory, load_scene
sim = Simulator(load_scene(sys.argv[2]))
out = sim.run(Trajectory(path="straight", speed=0.5, y0=0.1))
h = sim.to_mesh_order(out.heightmap)
float(jax.jit(lambda x: (x * x).sum())(out.heightmap))     # a program of jax's own path, after the stored ones
exe, xla = os.path.join(sys.argv[1], "exe"), os.path.join(sys.argv[1], "xla")
print(json.dumps({"h": hashlib.sha256(h.tobytes()).hexdigest(), "sum": float(h.sum()), "traced": sorted(map(str, traced)),
                  "files": sorted(os.listdir(exe)) if os.path.isdir(exe) else [],
                  "xla": sorted(os.listdir(xla)) if os.path.isdir(xla) else []}))
"""


def test_second_process_runs_the_stored_executables(tmp_path):
    """`compile_cache.call` with the CLI's executor (shotsim_cli.exe_cache): the first process traces and stores
    simulate_one and the sizing passes, a second runs them without tracing, with the same bytes as the plain
    jitted call here; a corrupt entry is compiled again (same bytes) and replaced. The first process also fills
    jax's XLA cache with its other programs (jax decides once per process whether that cache is used: the
    executor's own compilations, which run with it off, must not be the ones that decide), and the second
    compiles none of those again."""
    from planner.scene_build import build_scene
    from planner.tunnel import make_tunnel
    from shotsim import Simulator, Trajectory, save_scene

    scene = build_scene(make_tunnel(length=2.0, face_area_cm2=60.0, seed=1), name="exe")
    save_scene(scene, tmp_path / "scene.npz")
    sim = Simulator(scene)
    h_here = sim.to_mesh_order(sim.run(Trajectory(path="straight", speed=0.5, y0=0.1)).heightmap)

    def run():
        e = {k: v for k, v in os.environ.items() if not k.startswith("JAX_") and k != OPT_OUT}
        p = subprocess.run([sys.executable, "-c", EXE_RUN, str(tmp_path / "cache"), str(tmp_path / "scene.npz")],
                           env=dict(e, JAX_PLATFORMS="cpu", PYTHONPATH=ROOT), capture_output=True, text=True,
                           timeout=600, cwd=ROOT)
        assert p.returncode == 0, p.stderr[-3000:]
        return json.loads(p.stdout.strip().splitlines()[-1])

    first = run()
    kernels = {"simulate_one", "_extents", "_path_summary"}
    assert kernels <= set(first["traced"]) and first["sum"] > 0
    assert {f.split("-")[0] for f in first["files"]} == kernels
    assert any(f.endswith("-cache") for f in first["xla"]), first["xla"]     # the first run fills jax's cache too
    second = run()
    assert not kernels & set(second["traced"]), second["traced"]
    assert second["files"] == first["files"] and second["h"] == first["h"]
    assert second["xla"] == first["xla"]                                      # nothing compiled the second time
    import hashlib
    assert first["h"] == hashlib.sha256(np.asarray(h_here).tobytes()).hexdigest()
    one = next(f for f in first["files"] if f.startswith("simulate_one-"))
    (tmp_path / "cache" / "exe" / one).write_bytes(b"not a pickle")
    third = run()
    assert "simulate_one" in third["traced"] and third["h"] == first["h"] and third["files"] == first["files"]
    assert (tmp_path / "cache" / "exe" / one).stat().st_size > 1000


def test_trim_removes_the_least_recently_used(tmp_path):
    for i, name in enumerate(["a.bin", "b.bin", "c.bin"]):
        (tmp_path / name).write_bytes(b"x" * 100)
        os.utime(tmp_path / name, (1000 + i, 1000 + i))
    exe_cache._trim(str(tmp_path), 250)
    assert sorted(os.listdir(tmp_path)) == ["b.bin", "c.bin"]
    exe_cache._trim(str(tmp_path), 1000)
    assert sorted(os.listdir(tmp_path)) == ["b.bin", "c.bin"]


def _dummy_wheel(folder):
    """A minimal pure-Python wheel (one module) standing in for the carried dependency wheels (offline)."""
    import zipfile
    name = "gpu_bench_probe-1.0-py3-none-any.whl"
    files = {"gpu_bench_probe.py": "OK = 1\n",
             "gpu_bench_probe-1.0.dist-info/METADATA": "Metadata-Version: 2.1\nName: gpu-bench-probe\nVersion: 1.0\n",
             "gpu_bench_probe-1.0.dist-info/WHEEL": "Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\n"
                                                   "Tag: py3-none-any\n"}
    files["gpu_bench_probe-1.0.dist-info/RECORD"] = "".join(f"{k},,\n" for k in files) + \
        "gpu_bench_probe-1.0.dist-info/RECORD,,\n"
    with zipfile.ZipFile(folder / name, "w") as z:
        for k, v in files.items():
            z.writestr(k, v)


@pytest.mark.slow          # ~1-2 min on 2 loaded cores: two bench scripts, each compiling its kernels
def test_gpu_script_runs_end_to_end_on_cpu(tmp_path):
    """bench/gpu.sh run in its quick mode on the CPU: installs the carried wheels with --no-index into its own
    folder, runs both benches on the carried scene file and prints the one table."""
    from planner.scene_build import build_scene
    from planner.tunnel import make_tunnel
    from shotsim import save_scene

    save_scene(build_scene(make_tunnel(length=2.0, face_area_cm2=60.0, seed=1), name="quick"),
               tmp_path / "quick-scene.npz")
    _dummy_wheel(tmp_path)
    (tmp_path / "requirements.txt").write_text("gpu-bench-probe\n")
    env = dict(os.environ, PYTHON=sys.executable, SHOTSIM_GPU_BENCH_QUICK="1", JAX_PLATFORMS="cpu",
               SHOTSIM_CACHE=str(tmp_path / "cache"))
    p = subprocess.run(["bash", os.path.join(ROOT, "bench", "gpu.sh"), "run", str(tmp_path)], env=env,
                       capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-3000:]
    table = p.stdout[p.stdout.index("| gpu.sh | value |"):].splitlines()
    rows = dict(line.strip("|").split("|")[:2] for line in table[2:] if line.startswith("|"))
    rows = {k.strip(): v.strip() for k, v in rows.items()}
    assert rows["card"].startswith("cpu") and rows["jax"] == __import__("jax").__version__
    assert int(rows["steps_per_s_batch"]) > 0 and rows["sweep sets"] == "4"
    assert rows["sweep grid"] == "quick (examples/grid.toml, 4 sets)"
    cold_wall, warm_wall = (float(x) for x in rows["sweep wall s (cold, then warm)"].split(", "))
    assert cold_wall > 0 and warm_wall > 0
    for which in ("cold", "warm"):        # the sweep's wall over its batch kernel's own time (>= 1), its overhead share
        assert float(rows[f"sweep wall / batch kernel, {which}"]) >= 1.0
        assert 0.0 <= float(rows[f"overhead share, {which}"]) < 1.0
    site = [d for d in os.listdir(tmp_path) if d.startswith("site-py")]
    assert len(site) == 1 and (tmp_path / site[0] / "gpu_bench_probe.py").exists()


def _traced_twice(x, *, k):
    _traced_twice.count += 1                      # runs when jax traces it, not when it runs
    return 2.0 * x + k


_traced_twice.count = 0


def test_prepare_readies_a_stored_executable_without_running_it(tmp_path, monkeypatch):
    """`compile_cache.prepare` through the CLI's executable cache (the sweep engine's batch kernel, readied while
    the sets are sized): the first time it compiles and stores the entry, a fresh process (the in-process
    tables emptied) loads it with no trace, and the first `call` checks and runs that executable: the same
    bytes; a corrupt entry is compiled again."""
    import jax
    import jax.numpy as jnp

    monkeypatch.setattr(exe_cache, "_loaded", {})
    monkeypatch.setattr(exe_cache, "_unchecked", {})
    monkeypatch.setitem(exe_cache._state, "exe_dir", None)
    fn = jax.jit(_traced_twice, static_argnames=("k",))
    x = jnp.arange(5, dtype=jnp.float32)
    try:
        exe_cache.enable(str(tmp_path))
        compile_cache.prepare(fn, x, k=3.0)
        assert _traced_twice.count == 1 and len(os.listdir(tmp_path / "exe")) == 1
        first = np.asarray(compile_cache.call(fn, x, k=3.0))
        assert _traced_twice.count == 1                            # the prepared executable ran
        entry = tmp_path / "exe" / os.listdir(tmp_path / "exe")[0]
        for corrupt in (False, True):
            exe_cache._loaded.clear()                              # as a second process starts
            if corrupt:
                entry.write_bytes(b"not a pickle")
            compile_cache.prepare(fn, x, k=3.0)
            assert _traced_twice.count == 1                        # (in a new process, a corrupt entry traces)
            assert bool(exe_cache._unchecked) != corrupt            # loaded, to be checked by its first call
            assert np.asarray(compile_cache.call(fn, x, k=3.0)).tobytes() == first.tobytes()
            assert not exe_cache._unchecked and entry.stat().st_size > 100
        np.testing.assert_array_equal(first, 2.0 * np.arange(5) + 3.0)
    finally:
        compile_cache.set_executor(None)
