"""shotsim.xla_options: the XLA compiler options every shotsim process compiles with (set at `import shotsim`)."""
import os
import subprocess
import sys

from shotsim import xla_options


def test_apply_appends_missing_flags_and_keeps_the_users():
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert xla_options.apply(env) == ["--xla_cpu_use_fusion_emitters=false"]
    assert env["XLA_FLAGS"] == "--xla_force_host_platform_device_count=2 --xla_cpu_use_fusion_emitters=false"
    assert xla_options.apply(env) == [] and env["XLA_FLAGS"].count("fusion_emitters") == 1   # idempotent
    user = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}                # the user's own setting wins
    assert xla_options.apply(user) == [] and user["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=true"
    empty = {}
    assert xla_options.apply(empty) == ["--xla_cpu_use_fusion_emitters=false"]
    assert empty["XLA_FLAGS"] == "--xla_cpu_use_fusion_emitters=false"
    off = {xla_options.OPT_OUT_ENV: "0"}
    assert xla_options.apply(off) == [] and "XLA_FLAGS" not in off


def test_import_shotsim_sets_them_for_the_process_and_its_children():
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", xla_options.OPT_OUT_ENV)}
    code = ("import os, subprocess, sys, shotsim; print(os.environ['XLA_FLAGS']); "
            "print(subprocess.run([sys.executable, '-c', 'import os; print(os.environ[\"XLA_FLAGS\"])'], "
            "capture_output=True, text=True).stdout.strip())")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:2] == ["--xla_cpu_use_fusion_emitters=false"] * 2
    env[xla_options.OPT_OUT_ENV] = "0"
    out = subprocess.run([sys.executable, "-c", "import os, shotsim; print(os.environ.get('XLA_FLAGS'))"], env=env,
                         capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "None"
