# The whole set-up on a fresh machine that has only python3.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
PIP    := $(BIN)/python -m pip --disable-pip-version-check
# setuptools warns on every editable install of a mapped layout (ours maps robot/ etc. into
# uagrasp.*) that folders in the working directory could shadow the package; the mapping is
# deliberate and tested (.ci/run also installs the wheel), so the generic advice is silenced.
EDITABLE_ENV := PYTHONWARNINGS=ignore::UserWarning
# One BLAS thread per process: the machine's cores are shared between workers.
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: demo test bench lint clean

$(BIN)/python:
	@echo ">>> creating $(VENV) with $(PYTHON)"
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip

$(VENV)/.installed-run: pyproject.toml setup.py | $(BIN)/python
	@echo ">>> installing uagrasp and its dependencies into $(VENV) (about 2 minutes the first time)"
	$(EDITABLE_ENV) $(PIP) install --progress-bar off -e . | grep -E "^(Collecting|Successfully)" || true
	$(BIN)/python -c "import uagrasp.experiments.cli" && touch $@

$(VENV)/.installed-test: pyproject.toml setup.py | $(BIN)/python
	@echo ">>> installing uagrasp with its test extras into $(VENV) (about 2 minutes the first time)"
	$(EDITABLE_ENV) $(PIP) install --progress-bar off -e ".[test]" | grep -E "^(Collecting|Successfully)" || true
	$(BIN)/python -c "import uagrasp.experiments.cli, pytest" && touch $@ $(VENV)/.installed-run

demo: $(VENV)/.installed-run
	$(BIN)/uagrasp demo --out demo-output

test: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q

bench: $(VENV)/.installed-test
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

lint: $(VENV)/.installed-test
	$(BIN)/python -m pip install --quiet ruff && $(BIN)/python -m ruff check .

clean:
	rm -rf $(VENV) demo-output .pytest_cache
