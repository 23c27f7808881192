# Two entry points: `make demo` and `make test`. Both create .venv when it is missing.
# demo installs the package with its dependencies only; test adds the test extras (pytest, pytest-xdist,
# hypothesis, duckdb, ray, laspy, pye57, rapidchecker). Each install is remembered by a stamp and redone when pyproject.toml changes.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
DEMO_STAMP := $(VENV)/.installed-demo
TEST_STAMP := $(VENV)/.installed-test

.PHONY: demo test test-isa test-slow bench rapid-check clean

# The installer is uv (from PyPI, into the venv by pip): it resolves the same versions as pip from
# pyproject.toml and installs and byte-compiles them on every core (pip compiles on one); without the
# byte-compiling, the suite's first processes (Ray's workers, the CLI's children) would pay it instead.
UV := $(BIN)/uv pip install --quiet --compile-bytecode --python $(BIN)/python
# ... and the project's own packages (an editable install: uv compiles only what it puts into the venv), before
# every run, so that no process compiles them from source (with PYTHONDONTWRITEBYTECODE set, every process did:
# ~1.4 s of CPU for a process importing most of them, BENCHMARKS.md "Test suite"); up-to-date files are skipped
PACKAGES := shotsim planner sweeps results robot_link shotsim_cli
BYTECODE := $(BIN)/python -m compileall -q $(PACKAGES)

$(DEMO_STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	test -x $(BIN)/uv || $(BIN)/python -m pip install --quiet --disable-pip-version-check uv
	$(UV) -e .
	touch $(DEMO_STAMP)

$(TEST_STAMP): $(DEMO_STAMP)
	$(UV) -e '.[test]'
	touch $(TEST_STAMP)

demo: $(DEMO_STAMP)
	$(BYTECODE)
	$(BIN)/python -m shotsim_cli.demo

# the suite runs in TEST_WORKERS processes (pytest-xdist), one test file per worker at a time (module fixtures
# and compiled kernels stay in one process; the compilation cache in tests/conftest.py is shared by all)
TEST_WORKERS ?= 2

test: $(TEST_STAMP)
	$(BYTECODE)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

# a plan's RAPID modules (default: the demo's, after `make demo`) as a controller reads them: tests/rapid_check.py
# (load checks, PROC main replayed against plan.json with the URDF's FK), then rapidchecker's grammar on every
# module, RAPID_CHECK_JOBS at a time (slow: minutes per section module; docs/rapid.md "Checks")
PLAN_DIR ?= runs/demo/plan
RAPID_CHECK_JOBS ?= 2

rapid-check: $(TEST_STAMP)
	$(BIN)/python tests/rapid_check.py $(PLAN_DIR)
	ls $(PLAN_DIR)/*.mod | xargs -P $(RAPID_CHECK_JOBS) -n 1 sh -c 'start=$$(date +%s); $(BIN)/python -m rapidchecker "$$0" && echo "$$0: parsed in $$(( $$(date +%s) - start )) s"'

# The value-sensitive test files (float32 results against float64 references, records and other code paths)
# under each x86-64 code generation XLA:CPU can emit, one after the other, at the users' LLVM level (2; the
# suite alone compiles at level 0, tests/conftest.py), then bench/isa_metrics.py: one set's metrics and a
# Table 1 sample must agree within 1e-4 across them. ISA_LEVELS=native runs only the machine's own ISA.
ISA_TESTS ?= tests/test_kernel.py tests/test_lining.py tests/test_schedule.py tests/test_objective.py \
	tests/test_sweeps.py tests/test_offset.py tests/test_executed.py tests/test_paths_metrics.py \
	tests/test_lining_objective.py tests/test_schedule_sweep.py tests/test_grad_sweep.py
ISA_LEVELS ?= SSE4_2 AVX AVX2 native

test-isa: $(TEST_STAMP)
	$(BYTECODE)
	@set -e; for isa in $(ISA_LEVELS); do \
		flags="--xla_backend_optimization_level=2"; \
		[ "$$isa" = native ] || flags="--xla_cpu_max_isa=$$isa $$flags"; \
		echo "== XLA_FLAGS=$$flags"; \
		XLA_FLAGS="$$flags" $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder $(ISA_TESTS); \
	done
	$(BIN)/python bench/isa_metrics.py --sample 48 --check 1e-4

# the opt-in tests marked slow (pyproject.toml: the default-tunnel reference cases, the demo end to end, the
# executed must-show over a socket, the zoom line search, bench/gpu.sh on the CPU, dense IK; ~8 min on 2 cores):
# outside `make test`, which must stay within its time; run them before a release
test-slow: $(TEST_STAMP)
	$(BYTECODE)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m slow

bench: $(DEMO_STAMP)
	$(BIN)/python bench/kernel.py

clean:
	rm -rf runs .cache
