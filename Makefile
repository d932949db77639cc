# All set-up happens here: a fresh clone needs nothing but Python 3.10+.
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
STAMP   = $(VENV)/.installed

export MUJOCO_GL ?= egl

.PHONY: test reproduce install clean bench

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# torch first and pinned: the CPU build lies on disk here; an open range would pull CUDA.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

reproduce: $(STAMP)
	$(VENV)/bin/introspect reproduce --preset quick --out runs/quick
	@echo "report: runs/quick/report.html (and runs/quick/report.md)"

bench: $(STAMP)
	$(VENV)/bin/introspect bench

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info
