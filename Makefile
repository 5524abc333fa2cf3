# The two entry points of the README: `make demo` and `make test`.
# Each creates .venv on first use (only python3 >= 3.11 and pip are needed).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.geoavoid-installed

.PHONY: demo test test-fast lint bench clean

$(STAMP): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev,plot]'
	@# MAVProxy is the outside ground tool the tests drive; its GUI dependencies are not needed.
	$(PY) -m pip install -q --no-deps mavproxy
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/geoavoid demo

# Every tier (unit, integration, flight; tests/conftest.py): what CI runs. Two workers
# (pytest-xdist), tests dealt one by one, a module with a module-scoped fixture kept together.
test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m mypy
	$(PY) -m pytest -q -n 2 --dist loadgroup

# The unit tier alone: pure, no sockets or processes; under a minute on two workers.
test-fast: $(STAMP)
	$(PY) -m pytest -q -m unit -n 2

# ruff, then mypy on geoavoid_mav/ (pyproject.toml [tool.mypy]).
lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m mypy

bench: $(STAMP)
	@for script in bench/bench_*.py; do $(PY) $$script; done

clean:
	rm -rf $(VENV) geoavoid-demo geoavoid-campaign .pytest_cache .ruff_cache .mypy_cache
