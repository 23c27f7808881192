"""shotsim_cli.runtime: the one owner of shotsim's environment variables and XLA flags. Its options are added to
XLA_FLAGS by the programs that apply it (the console script, the demo, bench/, the test suite), never at
`import shotsim`; a flag the user set wins; SHOTSIM_NO_* opt-outs follow one convention; every variable the
code reads is in runtime.VARIABLES and in the README's table, and no library module reads the environment."""
import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from shotsim_cli import runtime

ROOT = Path(__file__).resolve().parents[1]
LIBRARIES = ("shotsim", "sweeps", "results", "planner", "robot_link")


def test_xla_options_are_added_where_missing_and_the_users_win():
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert runtime.add_xla_flags(runtime.xla_options(env), env) == ["--xla_cpu_use_fusion_emitters=false"]
    assert env["XLA_FLAGS"] == "--xla_force_host_platform_device_count=2 --xla_cpu_use_fusion_emitters=false"
    assert runtime.add_xla_flags(runtime.xla_options(env), env) == [] and env["XLA_FLAGS"].count("fusion") == 1
    user = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}                # the user's own setting wins
    assert runtime.add_xla_flags(runtime.xla_options(user, host_devices=False), user) == []
    assert user["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true"
    empty = {"SHOTSIM_HOST_DEVICES": "3"}
    assert runtime.add_xla_flags(runtime.xla_options(empty), empty) == [
        "--xla_cpu_use_fusion_emitters=false", "--xla_force_host_platform_device_count=3"]
    for off, want in (("1", {}), ("yes", {}), ("0", runtime.CPU_OPTIONS), ("", runtime.CPU_OPTIONS)):
        assert runtime.xla_options({"SHOTSIM_NO_XLA_OPTIONS": off}, host_devices=False) == want, off


def test_one_on_off_convention_and_the_values():
    for v, on in (("", False), ("0", False), ("1", True), ("yes", True), ("true", True)):
        assert runtime.flag("SHOTSIM_DEBUG", {"SHOTSIM_DEBUG": v}) is on
        assert runtime.flag("SHOTSIM_NO_COMPILE_CACHE", {"SHOTSIM_NO_COMPILE_CACHE": v}) is on
    assert runtime.cache_root({}) == os.path.join(os.path.expanduser("~"), ".cache", "shotsim")
    assert runtime.cache_root({"SHOTSIM_CACHE": "/x"}) == "/x" and runtime.runs_root({}) == "runs"
    assert runtime.size_ladder({}) is None and runtime.size_ladder({"SHOTSIM_SIZE_LADDER": "2"}) == 2.0
    from shotsim.errors import InputError
    with pytest.raises(InputError, match="ratio must be a number in"):
        runtime.size_ladder({"SHOTSIM_SIZE_LADDER": "1"})
    with pytest.raises(KeyError, match="not one of shotsim's"):
        runtime.flag("SHOTSIM_" + "NOT_A_VARIABLE", {})


CHILD = """import os, sys
import shotsim, shotsim.goal                               # importing the library changes no setting
from shotsim import batching, compile_cache
print(os.environ.get("XLA_FLAGS"))
print(batching.default_ladder(), compile_cache.project_cache_dir())
from shotsim_cli import runtime
runtime.apply(host_devices=False)
print(os.environ.get("XLA_FLAGS"))
print(batching.default_ladder(), compile_cache.project_cache_dir())
import shotsim.simulate
print(os.environ.get("XLA_FLAGS"))
"""
JAX_FIRST = "import os, shotsim.simulate, shotsim.objective; print(os.environ.get('XLA_FLAGS'))"


def test_import_changes_nothing_and_apply_sets_everything(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SHOTSIM_", "XLA_"))}
    env.update(SHOTSIM_SIZE_LADDER="2", SHOTSIM_CACHE=str(tmp_path), PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, check=True).stdout
    lines = out.strip().split("\n")
    default = os.path.join(os.path.expanduser("~"), ".cache", "shotsim")
    assert lines == ["None", f"{2 ** 0.25} {default}", "--xla_cpu_use_fusion_emitters=false", f"2.0 {tmp_path}",
                     "--xla_cpu_use_fusion_emitters=false"]
    out = subprocess.run([sys.executable, "-c", JAX_FIRST], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "None"                       # the kernels' import sets nothing either
    env["SHOTSIM_SIZE_LADDER"] = "17"                          # a bad value: one line from the command line
    p = subprocess.run([sys.executable, "-m", "shotsim_cli.main", "tunnel", "--out", str(tmp_path / "t.ply")],
                       env=env, capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.strip() == ("shotsim: error: the size ladder's ratio must be a number in "
                                                      "(1, 16], got '17'")


def _environment_reads(path: Path) -> list[str]:
    """The literal names a module reads with os.environ[...] / .get / getenv / setdefault (SHOTSIM_* ones)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and re.fullmatch(r"SHOTSIM_[A-Z0-9_]+",
                                                                                        node.value):
            found.append(node.value)
    return found


def test_every_variable_is_the_runtimes_and_in_the_readme():
    names = set(runtime.NAMES)
    lib = {str(p.relative_to(ROOT)): _environment_reads(p) for pkg in LIBRARIES for p in (ROOT / pkg).rglob("*.py")}
    assert {f: v for f, v in lib.items() if v} == {}                         # no library names one
    used = set()
    for d in ("shotsim_cli", "tests", "bench"):
        for p in (ROOT / d).rglob("*.py"):
            used |= set(_environment_reads(p))
    used |= set(re.findall(r"SHOTSIM_[A-Z0-9_]+", (ROOT / "bench" / "gpu.sh").read_text()))
    assert used <= names, sorted(used - names)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    table = set(re.findall(r"^\| `(SHOTSIM_[A-Z0-9_]+)` \|", readme, flags=re.M))
    assert table == names, (sorted(names - table), sorted(table - names))


def test_a_program_that_captures_a_scene_sized_array_fails_the_suite():
    """The suite's settings make jax report the constants a trace captures (JAX_CAPTURED_CONSTANTS_WARN_BYTES =
    runtime.TEST_CAPTURED_BYTES) and pyproject.toml turns the report into a failure: an array closed over by a
    jitted function is compiled into the program (its cache key then changes with the data), one passed to it is
    not."""
    import jax
    import jax.numpy as jnp

    assert os.environ["JAX_CAPTURED_CONSTANTS_WARN_BYTES"] == str(runtime.TEST_CAPTURED_BYTES)
    face_z = jnp.full(runtime.TEST_CAPTURED_BYTES // 2, 0.25, jnp.float32)   # 32 KiB: a small scene's face column
    with pytest.raises(UserWarning, match="constants were captured"):
        jax.jit(lambda h: jnp.sum(h * face_z))(jnp.float32(2.0))
    assert float(jax.jit(lambda h, z: jnp.sum(h * z))(jnp.float32(2.0), face_z)) == 0.5 * face_z.size   # exact
    small = jnp.arange(64, dtype=jnp.float32)                                  # a small table may be captured
    assert float(jax.jit(lambda h: jnp.sum(h * small))(jnp.float32(1.0))) == 64 * 63 / 2
