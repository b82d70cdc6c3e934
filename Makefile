# The two commands of the README: `make demo` and `make test`.
PY ?= python3.11
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test lint bench addon clean

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null 2>&1 || { echo "Python 3.11 is needed (set PY=/path/to/python3.11)"; exit 1; }
	$(PY) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/facemap demo -o demo_out

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q -ra

lint: $(STAMP)
	$(VENV)/bin/ruff check facemap_core blender_addon tests scripts

bench: $(STAMP)
	$(VENV)/bin/python scripts/bench_build.py

addon: $(STAMP)
	$(VENV)/bin/python scripts/build_addon.py

clean:
	rm -rf $(VENV) demo_out build dist *.egg-info
