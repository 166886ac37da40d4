# One-command entry points. The virtual environment is made on first use.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test lint prepare clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# CPU build of torch first: a plain "torch" requirement pulls a multi-GB CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev,study,sumo-rl]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/atd3-sumo demo --out runs/demo

prepare: $(STAMP)
	$(VENV)/bin/atd3-sumo data prepare

test: $(STAMP)
	# the prepared cache (a cache hit after the first run), so that the golden test runs too
	$(VENV)/bin/atd3-sumo data prepare > /dev/null
	# every test, the slow (training, longer SUMO) ones included; a plain `pytest` skips those
	$(PY) -m pytest -q -m 'slow or not slow'

lint: $(STAMP)
	$(VENV)/bin/ruff check atd3_sumo tests benchmarks

clean:
	rm -rf $(VENV) data/cache runs
