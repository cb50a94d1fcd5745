# The two set-up commands of the README: `make run` and `make test`.
# Both create the virtual environment .venv and install the project into it on first use.

PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed-stamp

.PHONY: run test lint perf clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/loadsim serve

test: $(STAMP)
	$(VENV)/bin/python -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check backend tests alembic examples
	$(VENV)/bin/ruff format --check backend tests alembic examples

perf: $(STAMP)
	for script in tests/perf/bench_*.py; do PYTHONPATH=. $(VENV)/bin/python $$script || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache "$${LOADSIM_CACHE_DIR:-$${XDG_CACHE_HOME:-$$HOME/.cache}/loadsim}"
