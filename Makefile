# The two set-up commands of the README: `make run` and `make test` (which builds the example FMU, `make fmu`).
# Both create the virtual environment .venv and install the project into it on first use.

PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed-stamp

FMU := profiles/hil/spring-damper.fmu
FMU_SRC := profiles/hil/fmu-src

.PHONY: run test lint perf clean fmu

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/loadsim serve

# The example FMU the shipped profiles/hil/fmu-*.yaml load, built from its C source (gcc).
fmu: $(FMU)

$(FMU): $(FMU_SRC)/spring_damper.c $(FMU_SRC)/modelDescription.xml $(FMU_SRC)/build_fmu.py $(STAMP)
	$(VENV)/bin/python $(FMU_SRC)/build_fmu.py $@

test: $(STAMP) $(FMU)
	$(VENV)/bin/python -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check backend tests alembic examples scripts
	$(VENV)/bin/ruff format --check backend tests alembic examples scripts

perf: $(STAMP)
	for script in tests/perf/bench_*.py; do PYTHONPATH=. $(VENV)/bin/python $$script || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache $(FMU) "$${LOADSIM_CACHE_DIR:-$${XDG_CACHE_HOME:-$$HOME/.cache}/loadsim}"
