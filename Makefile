# redsim: the two commands are `make demo` and `make test`; both install on first use.
VENV   ?= .venv
PYTHON ?= python3
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: install test test-slow demo lint bench assets clean

install: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	bash scripts/ensure_egl.sh
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt torch==2.13.0
	$(PY) -m pip install -q -c constraints.txt -e '.[dev]'
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

demo: $(STAMP)
	$(VENV)/bin/redsim bench

lint: $(STAMP)
	$(VENV)/bin/ruff check redsim tests benchmarks examples
	$(VENV)/bin/ruff format --check redsim tests benchmarks examples
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(PY) benchmarks/bench_render.py

assets: $(STAMP)
	$(VENV)/bin/redsim assets build

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache .ruff_cache
