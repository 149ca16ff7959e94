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

.PHONY: demo test bench lint typecheck docs clean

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

$(VENV)/.installed-docs: pyproject.toml setup.py $(VENV)/.installed-test
	@echo ">>> installing the documentation tools into $(VENV) (pinned: the docs extra)"
	$(EDITABLE_ENV) $(PIP) install --progress-bar off -e ".[test,docs]" | grep -E "^(Collecting|Successfully)" || true
	$(BIN)/python -c "import sphinx, myst_parser, furo, sphinx_gallery" && touch $@

$(VENV)/.installed-typing: pyproject.toml setup.py $(VENV)/.installed-test
	@echo ">>> installing the type checker into $(VENV) (pinned: the typing extra)"
	$(EDITABLE_ENV) $(PIP) install --progress-bar off -e ".[test,typing]" | grep -E "^(Collecting|Successfully)" || true
	$(BIN)/python -c "import mypy" && touch $@

demo: $(VENV)/.installed-run
	$(BIN)/uagrasp demo --out demo-output

test: $(VENV)/.installed-test
	$(BIN)/python -m pytest -q

bench: $(VENV)/.installed-test
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

lint: $(VENV)/.installed-test
	$(BIN)/python -m pip install --quiet ruff && $(BIN)/python -m ruff check .
	$(MAKE) typecheck

# mypy over the package as it installs: setup.py maps robot/, gpisp/, ... into uagrasp.*, so the
# checker reads a tree of links with that layout (its strictness is in pyproject.toml).
TYPED := build/typed
typecheck: $(VENV)/.installed-typing
	rm -rf $(TYPED) && mkdir -p $(TYPED)/uagrasp
	for f in uagrasp/*.py uagrasp/py.typed; do ln -s ../../../$$f $(TYPED)/uagrasp/; done
	for d in robot gpisp taskspace experiments urdf; do ln -s ../../../$$d $(TYPED)/uagrasp/$$d; done
	cd $(TYPED) && ../../$(BIN)/python -m mypy --config-file ../../pyproject.toml -p uagrasp

# The site: build/docs/index.html. Warnings are errors; the reference's inventory is then
# checked against every public name (tests/test_docs.py).
docs: $(VENV)/.installed-docs
	rm -rf build/docs build/gallery-output docs/gallery
	$(BIN)/python -m sphinx -b html -q -W --keep-going docs build/docs
	$(BIN)/python -m pytest -q -p no:cacheprovider tests/test_docs.py
	@echo ">>> the site: build/docs/index.html"

clean:
	rm -rf $(VENV) demo-output examples-output build docs/gallery .pytest_cache
