"""The XLA compiler options shotsim runs with, in one place (stdlib only: they must be in XLA_FLAGS before
jax's first computation, when XLA reads that variable once per process).

`import shotsim` calls `apply()`: each option below whose flag XLA_FLAGS does not already name is appended, so
the library, the command line, the benchmarks, the tests and every child process (Ray workers, the CLI run as
a subprocess: they inherit the environment) compile the same code. A process that ran a jax computation before
importing shotsim keeps XLA's defaults (the flag comes too late; nothing fails). SHOTSIM_XLA_DEFAULTS=0 leaves
XLA_FLAGS alone; a flag the user set in XLA_FLAGS always wins.

- `--xla_cpu_use_fusion_emitters=false`: XLA:CPU's classic LLVM elemental emitters instead of its newer MLIR
  fusion emitters (the default since jax 0.5). Measured on the 2-core developer machine (`bench/xla_emitters.py`,
  BENCHMARKS.md "XLA:CPU emitters"): compilations take 1.8x less CPU (simulate_one 3.5 s against 6.4 s, the
  objective's value and gradient 16.5 s against 30.6 s), which is most of a first run and of the test suite;
  today's kernel runs at the same speed with both (1.03x; before its single-fused-loop rewrite, 1.5x faster with
  these). Results are the same model to float32 rounding: the emitters lower transcendental functions and
  contractions differently (heightmaps differ by 1.5e-5 of their maximum, inside the float64 reference's 1e-4).
  CPU only: accelerators ignore it.
"""
from __future__ import annotations

import os

CPU_OPTIONS = {"xla_cpu_use_fusion_emitters": "false"}
OPT_OUT_ENV = "SHOTSIM_XLA_DEFAULTS"


def apply(environ=None) -> list[str]:
    """Append shotsim's options to environ["XLA_FLAGS"] (default os.environ) where the flag is not named there
    already; nothing when environ[OPT_OUT_ENV] is "0". Returns the flags added (strings "--name=value")."""
    env = os.environ if environ is None else environ
    if env.get(OPT_OUT_ENV, "") == "0":
        return []
    current = env.get("XLA_FLAGS", "")
    added = [f"--{name}={value}" for name, value in CPU_OPTIONS.items() if name not in current]
    if added:
        env["XLA_FLAGS"] = " ".join([current] + added).strip()
    return added
