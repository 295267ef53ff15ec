# Everything a fresh machine needs: `make demo` and `make test` create .venv and install what is missing.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.radcal-installed
TORCH_PIN := torch==2.13.0

.PHONY: demo test bench bench-quick install clean

$(STAMP): pyproject.toml
	@bash .ci/install-system-deps
	@[ -x $(PY) ] || python3 -m venv $(VENV)
	@# Pin torch first: an unpinned torch would pull a multi-GB CUDA build.
	@$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install -q "$(TORCH_PIN)"
	@# The ouster extra too, so that the real Ouster capture test runs (it pins rosbags 0.9.23, which radcal supports).
	$(PY) -m pip install -q -e '.[dev,ouster]'
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/radcal demo --out runs/demo --force

test: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/mypy src/radcal
	@# two workers (the 2-core CI machine), a test file per worker: module fixtures are built once
	$(PY) -m pytest -q -n 2 --dist loadfile

bench: $(STAMP)
	$(PY) benchmarks/run_all.py --write BENCHMARKS.md

bench-quick: $(STAMP)
	$(PY) benchmarks/run_all.py --quick

clean:
	rm -rf $(VENV) build src/*.egg-info .pytest_cache
