# The two set-up commands of the README: `make run` and `make test` (which builds the example FMU, `make fmu`).
# Both create the virtual environment .venv and install the project into it on first use.

PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed-stamp

FMU := profiles/hil/spring-damper.fmu
FMU3 := profiles/hil/spring-damper-fmi3.fmu
FMU_SRC := profiles/hil/fmu-src

.PHONY: run test lint perf clean fmu

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[dev]'
	$(VENV)/bin/python -m compileall -q backend/loadsim  # the editable install writes no bytecode; a start without it compiles ~40 modules
	touch $(STAMP)

run: $(STAMP)
	$(VENV)/bin/loadsim serve

# The example FMUs the shipped profiles/hil/fmu-*.yaml load (FMI 2.0 and 3.0), built from their C source (gcc).
fmu: $(FMU) $(FMU3)

$(FMU): $(FMU_SRC)/spring_damper.c $(FMU_SRC)/spring_damper_model.h $(FMU_SRC)/modelDescription.xml $(FMU_SRC)/build_fmu.py $(STAMP)
	$(VENV)/bin/python $(FMU_SRC)/build_fmu.py $@

$(FMU3): $(FMU_SRC)/spring_damper_fmi3.c $(FMU_SRC)/spring_damper_model.h $(FMU_SRC)/modelDescription-fmi3.xml $(FMU_SRC)/build_fmu.py $(STAMP)
	$(VENV)/bin/python $(FMU_SRC)/build_fmu.py $@ --fmi 3

test: $(STAMP) $(FMU) $(FMU3)
	$(VENV)/bin/python -m pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check backend tests alembic examples scripts
	$(VENV)/bin/ruff format --check backend tests alembic examples scripts

perf: $(STAMP)
	for script in tests/perf/bench_*.py; do PYTHONPATH=. $(VENV)/bin/python $$script || exit 1; done

clean:
	rm -rf $(VENV) .pytest_cache $(FMU) "$${LOADSIM_CACHE_DIR:-$${XDG_CACHE_HOME:-$$HOME/.cache}/loadsim}"
