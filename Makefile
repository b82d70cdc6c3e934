# The two commands of the README: `make demo` and `make test`.
PY ?= python3.11
VENV := .venv
STAMP := $(VENV)/.installed
WHEELS := build/wheels
WHEELS_STAMP := $(WHEELS)/.linux-x64
# Blender 4.2's Python module beside 5.0's, so the tests install the extension into both (numpy 1.26, as Blender 4.2 ships)
BPY42 := build/bpy42
BPY42_STAMP := $(BPY42)/.installed

.PHONY: demo test test-fast lint typecheck bench addon clean

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null 2>&1 || { echo "Python 3.11 is needed (set PY=/path/to/python3.11)"; exit 1; }
	$(PY) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[dev]'
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/facemap demo -o demo_out

# The Blender extension's Linux wheels (scipy, OpenCV), fetched at set-up time for tests/test_addon_track.py.
$(WHEELS_STAMP): $(STAMP) scripts/build_addon.py
	$(VENV)/bin/python scripts/build_addon.py --wheels $(WHEELS) --fetch --fetch-only --platform linux-x64
	@touch $(WHEELS_STAMP)

$(BPY42_STAMP):
	$(PY) -m venv $(BPY42)
	$(BPY42)/bin/python -m pip install --quiet bpy==4.2.0 numpy==1.26.4
	@touch $(BPY42_STAMP)

# The type check first (mypy, configured in pyproject.toml; its cache in .mypy_cache/), then the suite on
# TEST_WORKERS pytest-xdist processes (0: in pytest's own process). --dist loadgroup keeps each test file on one
# worker; the models that several files use are built once per run (tests/conftest.py: built_once).
TEST_WORKERS ?= 2
PYTEST := $(VENV)/bin/python -m pytest -q -ra -n $(TEST_WORKERS) --dist loadgroup

test: $(STAMP) $(WHEELS_STAMP) $(BPY42_STAMP) typecheck
	FACEMAP_BPY_PYTHONS=$(abspath $(BPY42))/bin/python $(PYTEST)

# The inner loop: the tests not marked slow, Blender 5.0 only, with the built test assets kept in build/test-cache
# across runs (keyed by a hash of facemap_core and the inputs, so a change to the code rebuilds them).
test-fast: $(STAMP)
	FACEMAP_TEST_CACHE=$(abspath build/test-cache) $(PYTEST) -m "not slow"

typecheck: $(STAMP)
	$(VENV)/bin/mypy

lint: $(STAMP)
	$(VENV)/bin/ruff check facemap_core blender_addon tests scripts
	$(VENV)/bin/mypy

bench: $(STAMP)
	$(VENV)/bin/python scripts/bench_build.py

addon: $(STAMP)
	$(VENV)/bin/python scripts/build_addon.py
	$(VENV)/bin/python scripts/build_addon.py --wheels $(WHEELS) --fetch

clean:
	rm -rf $(VENV) demo_out build dist *.egg-info .mypy_cache
