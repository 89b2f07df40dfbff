# Two commands do all the set-up on a fresh machine:
#   make train   creates .venv on first use, installs, trains with the default preset
#   make test    creates .venv on first use, installs, runs the test suite
VENV ?= .venv
PY := $(VENV)/bin/python
ARGS ?=

$(VENV)/.installed: pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $@

.PHONY: install train test test-slow test-isa test-xla-default check-wheel lint bench bench-peer soak evaluate
install: $(VENV)/.installed

train: $(VENV)/.installed
	$(PY) train.py $(ARGS)

# Compilation dominates the suite; two workers (one per core) keep it short.  Whole
# files go to a worker, the slowest first (tests/conftest.py: SLOW_FILES).
# make test leaves out the long end-to-end runs (marker slow: training to a figure, processes
# killed or joined); make test-slow runs them, and .ci/run runs both (docs/testing.md).
XDIST := -n 2 --dist loadfile --no-loadscope-reorder
test: $(VENV)/.installed
	$(PY) -m pytest -q $(XDIST) --durations=15 -m "not slow"

test-slow: $(VENV)/.installed
	$(PY) -m pytest -q $(XDIST) --durations=15 -m slow

# XLA compiles for the CPU it runs on, and float results (so what is learned) follow
# the instruction set.  This reruns the tests whose assertions depend on learned
# values or float rounding (marker float_sensitive) with XLA held to SSE4.2, AVX2
# and, where this CPU has it, AVX-512, so a threshold that only holds on one
# machine shows up here rather than on someone else's.  The suite compiles with
# faster-compiling XLA flags (tests/conftest.py); test-xla-default reruns the same
# tests with XLA's own flags, the training epoch compiled with train.py's options.
# With SKIP_NATIVE=1 (.ci/run) the rerun at this CPU's own highest instruction set is left out:
# make test and make test-slow have just run those tests at it (on an AVX2 CPU, capped at AVX2
# and uncapped, a training run's parameters are bit for bit the same: docs/testing.md).
HAS_AVX512 := $(shell grep -qw avx512f /proc/cpuinfo 2>/dev/null && echo y)
ISAS := SSE4_2 AVX2 $(if $(HAS_AVX512),AVX512)
NATIVE_ISA := $(if $(HAS_AVX512),AVX512,$(if $(shell grep -qw avx2 /proc/cpuinfo 2>/dev/null && echo y),AVX2,SSE4_2))
ifeq ($(SKIP_NATIVE),1)
ISAS := $(filter-out $(NATIVE_ISA),$(ISAS))
endif
test-isa: $(VENV)/.installed
	@set -e; for isa in $(ISAS); do \
	  echo "== XLA_FLAGS=--xla_cpu_max_isa=$$isa"; \
	  XLA_FLAGS=--xla_cpu_max_isa=$$isa $(PY) -m pytest -q $(XDIST) --durations=10 -m float_sensitive; \
	done

test-xla-default: $(VENV)/.installed
	SOURCESEEK_TEST_XLA=default $(PY) -m pytest -q $(XDIST) --durations=10 -m float_sensitive

# A plain (non-editable) install: the wheel, in a fresh venv, used from outside the checkout.
check-wheel: $(VENV)/.installed
	scripts/check_wheel.sh $(PY)

lint: $(VENV)/.installed
	$(PY) -m ruff check sourceseek_jax tests benchmarks train.py
	$(PY) -m ruff format --check sourceseek_jax tests benchmarks train.py

# The benchmarks' figures go to $(OUT) (default runs/bench, ignored by git), never over
# the committed ones in docs/ unless asked: make bench OUT=docs.
OUT ?= runs/bench
bench: $(VENV)/.installed
	mkdir -p $(OUT)
	$(PY) benchmarks/physics.py
	$(PY) benchmarks/env_throughput.py
	$(PY) benchmarks/train_throughput.py --out $(OUT)

# Stable-Baselines3, torch (CPU build) and rejax only here, never for training or tests.  About 3 hours:
# peer_rejax.py's sweep (12 runs of 4 min) and its full runs of 20 min (rejax's three and SB3's).
bench-peer: $(VENV)/.installed
	$(PY) -m pip install -q -e '.[bench]'
	mkdir -p $(OUT)
	$(PY) benchmarks/peer_sb3.py
	$(PY) benchmarks/peer_rejax.py --out $(OUT)

soak: $(VENV)/.installed
	$(PY) benchmarks/soak.py

evaluate: $(VENV)/.installed
	$(PY) -m sourceseek_jax.evaluate --run $(RUN) --plots
