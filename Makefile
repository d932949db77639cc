# All set-up happens here: a fresh clone needs nothing but Python 3.10+.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed
DOCS_STAMP = $(VENV)/.installed-docs
DEV_STAMP  = $(VENV)/.installed-dev

export MUJOCO_GL ?= egl

.PHONY: test reproduce install clean bench pins pins-record docs lint type \
	test-mujoco3 pins-mujoco3 pins-record-mujoco3

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch first and pinned: the CPU build lies on disk here; an open range would pull CUDA.
	# (The package itself asks only torch>=2.2,<3, so it installs next to any torch 2.x.)
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)
	@$(PY) -c "from importlib.metadata import version as v; print(f'installed $(VENV): introspect {v(\"introspect\")}, torch {v(\"torch\")}, mujoco {v(\"mujoco\")}, and the test extra (pytest, Ray, TensorBoard, Stable-Baselines3, rliable). Next: make reproduce, or $(VENV)/bin/introspect reproduce --preset smoke --out runs/smoke')"

install: $(STAMP)

# The documentation tools: the package's `docs` extra, in the same venv (torch is pinned first by $(STAMP)).
$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(PY) -m pip install -q -e '.[docs]'
	touch $(DOCS_STAMP)

# The documentation site, strictly: a broken link, a missing page or a bad docstring fails the build.
docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --site-dir site
	@echo "site: site/index.html"

# The linter (ruff: pyflakes, pycodestyle, import order, pyupgrade, bugbear; pyproject.toml [tool.ruff]).
$(DEV_STAMP): $(STAMP) pyproject.toml
	$(PY) -m pip install -q -e '.[dev]'
	touch $(DEV_STAMP)

lint: $(DEV_STAMP)
	$(VENV)/bin/ruff check src tests scripts examples docs/hooks

# The type checker (mypy, pyproject.toml [tool.mypy]) on the package.
type: $(DEV_STAMP)
	$(VENV)/bin/mypy

test: $(STAMP)
	$(PY) -m pytest

reproduce: $(STAMP)
	$(VENV)/bin/introspect reproduce --preset quick --out runs/quick
	@echo "report: runs/quick/report.html (and runs/quick/report.md)"

bench: $(STAMP)
	$(VENV)/bin/introspect bench

# Same-machine, bit-for-bit guard for a speed-up: `make pins-record` before, `make pins` after.
# (tests/test_pinned.py compares the same pins portably, with a tolerance, on any CPU.)
pins: $(STAMP)
	$(PY) scripts/pins.py check

pins-record: $(STAMP)
	$(PY) scripts/pins.py record

# The last MuJoCo 3 release in a venv of its own: the physics moved at 3.12, so each line has its
# own pins (tests/pins/mujoco-<version>/); these targets check and record the 3.x ones.
MUJOCO3    ?= 3.11.0
VENV3      ?= .venv-mujoco3
PY3         = $(VENV3)/bin/python
STAMP3      = $(VENV3)/.installed

$(STAMP3): pyproject.toml
	test -x $(PY3) || $(PYTHON) -m venv $(VENV3)
	$(PY3) -m pip install -q --upgrade pip
	$(PY3) -m pip install -q torch==2.13.0
	$(PY3) -m pip install -q -e '.[test]' 'mujoco==$(MUJOCO3)'
	touch $(STAMP3)

test-mujoco3: $(STAMP3)
	$(PY3) -m pytest

pins-mujoco3: $(STAMP3)
	$(PY3) scripts/pins.py check

pins-record-mujoco3: $(STAMP3)
	$(PY3) scripts/pins.py record

clean:
	rm -rf $(VENV) $(VENV3) build site *.egg-info src/*.egg-info
