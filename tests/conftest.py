"""Session fixtures shared by the test modules, and the suite's runtime settings:

- shotsim_cli.runtime.apply_for_tests(), before any test module imports jax (the only place the suite sets
  environment variables or XLA flags; subprocesses inherit them): a persistent XLA compilation cache private to
  this test session (a fresh temporary directory, removed at the end; the suite's numbers are cold-cache
  numbers) into which every computation that several tests compile again with the same HLO is stored once
  (SHOTSIM_TEST_NO_COMPILE_CACHE=1 turns it off, to measure it); the coarser size ladder 4 (fewer padded
  shapes, fewer compilations; the ladder itself is tested with explicit ratios, and results never depend on
  it); one thread of LLVM code generation per compilation and LLVM optimisation level 0 (the suite is
  compile-bound: the same XLA programs, less optimised machine code, about half the compile time; every test
  passes at the default level too, `XLA_FLAGS=--xla_backend_optimization_level=2 make test`). A user's own
  setting of any of these is kept. The command line's children run on 2 XLA host devices
  (SHOTSIM_HOST_DEVICES=2) whatever the core count. See runtime's docstring and BENCHMARKS.md "Test suite".
- Test files in the order HEAVY_FIRST (the slowest files first, then the rest as collected): `make test`
  runs them on 2 workers, a file at a time each (pytest-xdist --dist loadfile --no-loadscope-reorder, so that
  xdist keeps this order), and longest-first keeps one worker from finishing a heavy file alone at the end.
- SHOTSIM_TEST_COMPILE_REPORT=1 prints, after the run, the tests that spent the most time compiling
  (tracing + lowering + XLA, from jax.monitoring events), the three events' counts and seconds by duration (how
  much is many small programs, how much a few large ones) and the most CPU outside compilation (getrusage of the
  test's process and of its waited-for children), to see where the suite's time goes. Under `make test` each xdist
  worker writes its share beside the session's XLA cache and the controller prints them merged.
"""
import json
import os
import resource
import shutil
from collections import defaultdict

import numpy as np
import pytest

from shotsim_cli import runtime

_RUNTIME = runtime.apply_for_tests()
_XLA_CACHE = _RUNTIME["test_cache"]

_COMPILE_S = defaultdict(float)       # test nodeid -> seconds of jax compilation events
_COMPILE_FN = defaultdict(lambda: [0.0, 0])   # "test nodeid | jit(fun)" -> [XLA seconds, compilations]
_CPU_S = {}                           # test nodeid -> [own CPU s, children's CPU s]
_BUCKETS_S = (0.05, 0.2, 1.0, 5.0, float("inf"))   # upper bounds of the compilation-duration histogram
_HIST = defaultdict(lambda: [[0, 0.0] for _ in _BUCKETS_S])   # event -> per bucket [count, seconds]
_CURRENT = ["(collection)"]
_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")


# the files by their wall time in a `make test` run on the 2-core machine (BENCHMARKS.md "Test suite"), longest
# first; the other files take under 11 s each. The Makefile passes
# --no-loadscope-reorder: pytest-xdist would otherwise send the files with the MOST TESTS first (test_cli.py's
# many quick cases) and leave the heaviest for the end.
HEAVY_FIRST = ("test_calibrate.py", "test_section_schedule.py", "test_grad_sweep.py", "test_ray_backend.py",
               "test_schedule_sweep.py", "test_lining_objective.py", "test_sweeps.py", "test_objective.py",
               "test_measure.py", "test_ros_industrial.py", "test_concrete_objective.py", "test_results_cli.py",
               "test_kernel.py",
               "test_examples.py", "test_compile_cache.py", "test_lining.py", "test_cli.py", "test_paths_metrics.py", "test_schedule.py",
               "test_report_html.py", "test_executable.py", "test_view.py", "test_cli_style.py", "test_sweep_cli.py",
               "test_lining_cli.py", "test_scene_build.py", "test_device.py", "test_emulator.py")
# ... and files that run last because they reuse what the others compiled (the session's XLA cache is shared by
# the workers): test_offset.py takes 11-28 s at the end (28 s in the profile of BENCHMARKS.md "Test suite",
# 2026-12-25 afternoon), ~50 s when it runs beside the CLI files that compile the same batch kernels and offset
# objective on the 2 m mesh.
LAST = ("test_offset.py",)


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    rank.update({name: len(HEAVY_FIRST) + 1 + i for i, name in enumerate(LAST)})
    items.sort(key=lambda it: rank.get(os.path.basename(str(it.path)), len(HEAVY_FIRST)))   # stable within


def pytest_configure(config):
    if not runtime.flag("SHOTSIM_TEST_COMPILE_REPORT"):
        return
    from jax import monitoring

    def on_duration(name, secs, fun_name="?", **_):
        if name in _COMPILE_EVENTS:
            _COMPILE_S[_CURRENT[0]] += secs
            cell = _HIST[name.rsplit("/", 1)[-1]][next(i for i, b in enumerate(_BUCKETS_S) if secs < b)]
            cell[0] += 1
            cell[1] += secs
        if name == _COMPILE_EVENTS[-1]:
            rec = _COMPILE_FN[f"{_CURRENT[0]} | {fun_name}"]
            rec[0] += secs
            rec[1] += 1
    monitoring.register_event_duration_secs_listener(on_duration)


def _cpu_s() -> tuple:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _CURRENT[0] = item.nodeid
    before = _cpu_s() if runtime.flag("SHOTSIM_TEST_COMPILE_REPORT") else None
    yield
    if before is not None:
        _CPU_S[item.nodeid] = [a - b for a, b in zip(_cpu_s(), before)]
    _CURRENT[0] = "(between tests)"


def _report_dir():
    """The folder the xdist workers write their report shares to: beside the session's XLA cache (None
    without one)."""
    cache = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    return cache.rstrip(os.sep) + "-report" if cache and runtime.flag("SHOTSIM_TEST_COMPILE_REPORT") else None


def pytest_sessionfinish(session):
    worker, folder = os.environ.get("PYTEST_XDIST_WORKER"), _report_dir()
    if worker and folder and (_COMPILE_S or _CPU_S):
        os.makedirs(folder, exist_ok=True)
        with open(os.path.join(folder, f"{worker}.json"), "w") as fh:
            json.dump({"compile": _COMPILE_S, "fn": _COMPILE_FN, "cpu": _CPU_S, "hist": _HIST}, fh)


def _merge_worker_reports():
    folder = _report_dir()
    if not folder or not os.path.isdir(folder):
        return
    for name in sorted(os.listdir(folder)):
        with open(os.path.join(folder, name)) as fh:
            share = json.load(fh)
        _COMPILE_S.update(share["compile"])
        _CPU_S.update(share["cpu"])
        for key, rec in share["fn"].items():
            _COMPILE_FN[key] = rec
        for event, cells in share["hist"].items():
            for mine, theirs in zip(_HIST[event], cells):
                mine[0] += theirs[0]
                mine[1] += theirs[1]


def pytest_terminal_summary(terminalreporter):
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        _merge_worker_reports()
    if not _COMPILE_S:
        return
    total = sum(_COMPILE_S.values())
    terminalreporter.write_line(f"jax compilation: {total:.1f} s in all; the 25 tests with the most:")
    for nodeid, secs in sorted(_COMPILE_S.items(), key=lambda kv: -kv[1])[:25]:
        terminalreporter.write_line(f"  {secs:7.1f} s  {nodeid}")
    terminalreporter.write_line("compilation events by duration (count / seconds per bucket, upper bounds "
                                f"{', '.join(f'{b:g} s' for b in _BUCKETS_S)}):")
    for event, cells in sorted(_HIST.items()):
        terminalreporter.write_line(f"  {event}: " + "  ".join(f"{n} / {s:.1f}" for n, s in cells))
    terminalreporter.write_line("XLA compilations by test and function (the 40 costliest):")
    for key, (secs, n) in sorted(_COMPILE_FN.items(), key=lambda kv: -kv[1][0])[:40]:
        terminalreporter.write_line(f"  {secs:7.1f} s {n:3d}x  {key}")
    if _CPU_S:
        cpu = sum(a + b for a, b in _CPU_S.values())
        terminalreporter.write_line(f"test CPU: {cpu:.1f} s in all, of which compilation {total:.1f} s; the 25 tests "
                                    "with the most CPU outside compilation (own + children's):")
        rest = {k: a + b - _COMPILE_S.get(k, 0.0) for k, (a, b) in _CPU_S.items()}
        for nodeid, secs in sorted(rest.items(), key=lambda kv: -kv[1])[:25]:
            terminalreporter.write_line(f"  {secs:7.1f} s  {nodeid}")


def pytest_unconfigure(config):
    if _XLA_CACHE:
        shutil.rmtree(_XLA_CACHE, ignore_errors=True)
        shutil.rmtree(_XLA_CACHE.rstrip(os.sep) + "-report", ignore_errors=True)


@pytest.fixture(autouse=True)
def _runtime_settings_restored():
    """A test that runs the command line in-process (runtime.apply under its own SHOTSIM_CACHE or ladder) leaves
    the library's settings as the suite's for the next test."""
    from shotsim import batching, compile_cache

    cache, ladder = compile_cache.project_cache_dir(), batching.default_ladder()
    yield
    compile_cache.set_project_cache_dir(cache)
    batching.set_default_ladder(ladder)


@pytest.fixture(scope="session")
def default_scene():
    from planner.scene_build import default_scene
    return default_scene()


@pytest.fixture(scope="session")
def default_sim(default_scene):
    from shotsim import Simulator
    return Simulator(default_scene)


@pytest.fixture(scope="session")
def coarse_scene():
    """A 2 m tunnel with 40 cm^2 faces (same profile and relief as the default)."""
    from planner.scene_build import build_scene
    from planner.tunnel import make_tunnel
    return build_scene(make_tunnel(length=2.0, face_area_cm2=40.0, seed=3), name="coarse")


@pytest.fixture(scope="session")
def flat_scene():
    """A planar wall x = 1.5, y in [-1.5, 1.5], z in [0.5, 3.5], chart axis through (0, 2)."""
    from planner.scene_build import build_scene, flat_wall
    return build_scene(flat_wall(width=3.0, height=3.0, x=1.5, face_area_cm2=9.0, z0=0.5), axis_xz=(0.0, 2.0),
                       ground_z=0.0, name="flat")


RESULTS_GRID = """path = "straight-circles"
[fixed]
dt = 0.2
points_per_circle = 8
[vary]
speed = [0.4, 0.5]
radius = [0.2, 0.3]
frequency = [2, 3]
"""


@pytest.fixture(scope="session")
def results_sweep(tmp_path_factory):
    """A small real sweep for the results tests, made through the CLI (so sweep.json records its mesh): a 2 m
    tunnel with 40 cm² faces (`shotsim tunnel`), 8 straight-circles sets (v 0.4/0.5, r 0.2/0.3, λ 2/3, 8
    points per circle), heightmaps kept. Returns {"dir", "mesh", "cache"} (str paths)."""
    import contextlib
    import io

    from cli_util import use_cache
    from shotsim_cli.main import main

    d = tmp_path_factory.mktemp("results-sweep")
    grid_file, mesh, out, cache = d / "grid.toml", d / "coarse.ply", d / "ds", d / "cache"
    grid_file.write_text(RESULTS_GRID)
    with pytest.MonkeyPatch.context() as mp:
        use_cache(mp, str(cache))
        for argv in (["tunnel", "--out", mesh, "--length", 2, "--face-area-cm2", 40],
                     ["sweep", "grid", "--grid", grid_file, "--mesh", mesh, "--out", out, "--keep-heightmaps", "-q"]):
            err = io.StringIO()
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
                rc = main([str(a) for a in argv])
            assert rc == 0, err.getvalue()
    return {"dir": str(out), "mesh": str(mesh), "cache": str(cache)}


def _measure_layer(mesh):
    """The test layer on a tunnel mesh (nf,) m: 5 cm ± 2 cm in waves along y and around the profile, a 1 cm
    thin patch near the crown at y 0.3..0.6 m, nothing below 0.4 m above the floor (the reference region)."""
    c = mesh.triangles_center
    th = np.arctan2(c[:, 2] - 2.55, c[:, 0])
    h = 0.05 + 0.02 * np.sin(2 * np.pi * c[:, 1] / 0.9) * np.cos(3 * th)
    thin = (np.abs(th - 1.4) < 0.15) & (c[:, 1] > 0.3) & (c[:, 1] < 0.6)
    h[thin] = 0.01
    return np.where(c[:, 2] > 0.4, h * np.clip((c[:, 2] - 0.4) / 0.3, 0, 1), 0.0)


@pytest.fixture(scope="session")
def scan_pair(tmp_path_factory):
    """Synthetic scan pairs (`shotsim scan synth`, planner.scanner) of a 2 m tunnel (20 cm² faces, relief seed 3)
    under the layer of `_measure_layer`, written as a simulate-style run directory (mesh.ply, heightmap.npy; a
    sections/ folder with the heightmap only): 2 stations, 1.5 cm spacing, 3 mm noise, 2 % dust, files
    before/after .ply .las .e57 in "dir"; the same scanner in mm (PLY) in "mm"; profiles every 0.5 m in
    "profile". Returns {"dir", "mm", "profile", "run", "rock" (trimesh), "layer" (nf,) m}."""
    import contextlib
    import io

    from planner.tunnel import make_tunnel
    from results.export import write_mesh_ply, write_npy
    from shotsim_cli.main import main

    d = tmp_path_factory.mktemp("scan-pair")
    rock = make_tunnel(length=2.0, face_area_cm2=20.0, seed=3)
    layer = _measure_layer(rock)
    run = d / "run"
    write_mesh_ply(str(run / "mesh.ply"), rock.vertices, rock.faces)
    write_npy(str(run / "heightmap.npy"), layer.astype(np.float32))
    write_npy(str(run / "sections" / "heightmap.npy"), layer.astype(np.float32))
    common = ["scan", "synth", "--layer", str(run), "--stations", "2", "--spacing-m", "0.015", "--noise-mm", "3",
              "--outliers", "0.02"]
    runs = {"dir": common + ["--out", str(d / "pair")],
            "mm": common + ["--out", str(d / "mm"), "--units", "mm", "--formats", "ply"],
            "profile": ["scan", "synth", "--layer", str(run / "sections"), "--profiles-m", "0.5", "--noise-mm", "2",
                        "--formats", "ply", "--out", str(d / "profile")]}
    for argv in runs.values():
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            rc = main(argv)
        assert rc == 0, err.getvalue()
    return {"dir": str(d / "pair"), "mm": str(d / "mm"), "profile": str(d / "profile"), "run": str(run),
            "rock": rock, "layer": layer}
