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

.PHONY: install train test lint bench bench-peer soak evaluate
install: $(VENV)/.installed

train: $(VENV)/.installed
	$(PY) train.py $(ARGS)

# Compilation dominates the suite; two workers (one per core) keep it short.
test: $(VENV)/.installed
	$(PY) -m pytest -q -n 2 --dist loadfile --durations=15

lint: $(VENV)/.installed
	$(PY) -m ruff check sourceseek_jax tests benchmarks train.py

bench: $(VENV)/.installed
	$(PY) benchmarks/physics.py
	$(PY) benchmarks/env_throughput.py
	$(PY) benchmarks/train_throughput.py --out docs

# Stable-Baselines3 and torch (CPU build) only here, never for training or tests.
bench-peer: $(VENV)/.installed
	$(PY) -m pip install -q -e '.[bench]'
	$(PY) benchmarks/peer_sb3.py

soak: $(VENV)/.installed
	$(PY) benchmarks/soak.py

evaluate: $(VENV)/.installed
	$(PY) -m sourceseek_jax.evaluate --run $(RUN) --plots
