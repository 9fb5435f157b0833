# `make test` and `make demo` set up their own virtual environment on a fresh machine.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: test demo bench docs clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test,plot,jax,docs,dask]"
	@# tests/test_docs.py looks at the built site in headless Chromium: install it where we
	@# may (root with apt-get); otherwise that test skips and says why
	-@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 \
	    && (apt-get update -qq && apt-get install -y -qq chromium) >/dev/null 2>&1; } || true
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

demo: $(STAMP)
	$(VENV)/bin/lieflow figure1 --out results
	@echo "Figure 1 files: $(CURDIR)/results/figure1.png, figure1.csv, figure1.json"

bench: $(STAMP)
	$(PY) -m benchmarks.example23
	$(PY) -m benchmarks.second_order
	$(PY) -m benchmarks.adaptive
	$(PY) -m benchmarks.compiled
	$(PY) -m benchmarks.attitude
	$(PY) -m benchmarks.formulations
	$(PY) -m benchmarks.imu
	$(PY) -m benchmarks.ensemble_scaling

# the documentation site (docs/_build/html/index.html); warnings are errors
docs: $(STAMP)
	$(PY) -m sphinx -W --keep-going -b html docs docs/_build/html
	@echo "Site: $(CURDIR)/docs/_build/html/index.html"

clean:
	rm -rf $(VENV) results docs/_build docs/auto_examples
