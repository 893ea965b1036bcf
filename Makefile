# Every target works on a fresh machine with Python >= 3.11 and make: the first
# run creates .venv and installs the project (editable) with its test and lint
# extras, every package at the version constraints.txt locks; later runs reuse it
# until pyproject.toml or constraints.txt changes.

PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: all demo test test-fast lint docs format bench soak fuzz clean browser lock

all: test

PIP_VERSION := 26.3.1

$(STAMP): pyproject.toml constraints.txt
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "swarm-gcs needs Python >= 3.11, found " + sys.version.split()[0])'
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet 'pip==$(PIP_VERSION)'
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[test,dev]'
	@touch $(STAMP)

# Move the lock on purpose: resolve pyproject's ranges afresh in a scratch venv and write
# what it got to constraints.txt (its comment header kept). Then `make test` is the gate.
LOCK_VENV := .venv-lock
lock:
	rm -rf $(LOCK_VENV) && $(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install --quiet 'pip==$(PIP_VERSION)'
	$(LOCK_VENV)/bin/python -m pip install --quiet -e '.[test,dev]'
	{ grep '^#' constraints.txt; $(LOCK_VENV)/bin/python -m pip freeze --exclude-editable; } > constraints.txt.new
	mv constraints.txt.new constraints.txt && rm -rf $(LOCK_VENV)
	@echo "lock: constraints.txt moved; git diff constraints.txt shows what changed, make test is the gate"

demo: $(STAMP)
	$(BIN)/swarm demo

# The unit and property tests on two pytest-xdist workers, then the end-to-end tests two at a
# time. They were serial while two flights side by side could starve each other's ground
# station into unsafe flight (the 20%-loss fault flight came to 0.2 m between two vehicles at
# 70% of its command rate); with the heartbeat on its own thread, the filter planned over each
# command's real hold and the governor slowing a late swarm, a shared machine is what every
# user's is. Each file is one xdist group (its module stack up once); the heaviest share one
# group (tests/conftest.py HEAVY_FILES), so no two of them run at once.
test: $(STAMP) lint browser
	$(BIN)/python -m pytest -m "not e2e" -n 2 -q
	$(BIN)/python -m pytest -m e2e -n 2 --dist loadgroup

# The browser tests drive Debian's chromium through Playwright (never Playwright's own browser
# download, which needs the internet). Installed here when missing and we are root with apt-get
# (apt-get update only when the package lists do not know chromium yet); otherwise one line says
# why the browser tests will skip, and the rest of the suite runs. A no-op once installed.
CHROMIUM := $(or $(SWARM_CHROMIUM),/usr/bin/chromium)
browser:
	@if [ -x "$(CHROMIUM)" ] || { [ -z "$(SWARM_CHROMIUM)" ] && command -v chromium >/dev/null; }; then :; \
	elif [ "$$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then \
		echo "browser: no $(CHROMIUM) and no way to install it here (needs root and apt-get): the browser tests will be skipped"; \
	else \
		echo "browser: installing Debian's chromium for the browser tests"; \
		{ apt-cache show chromium >/dev/null 2>&1 || apt-get update -qq; } && \
		DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null && [ -x "$(CHROMIUM)" ] || \
		echo "browser: apt-get could not install chromium at $(CHROMIUM): the browser tests will be skipped"; \
	fi

# The inner loop: unit and property tests, no processes, no sockets (about a minute).
test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not e2e" -q -n 2

# ruff, the layer contracts (import-linter), types (mypy) and the docs site with its links.
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports
	$(BIN)/mypy
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --quiet --site-dir $(VENV)/site
	$(BIN)/python -m pytest -q -p no:cacheprovider tests/test_docs_links.py

docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site
	@echo "docs: open site/index.html"

format: $(STAMP)
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

fuzz: $(STAMP)
	FUZZ_EXAMPLES=20000 API_FUZZ_EXAMPLES=1000 $(BIN)/python -m pytest -q tests/test_fuzz.py tests/test_api_fuzz.py

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_swarm_core.py
	$(BIN)/python benchmarks/bench_safety.py
	$(BIN)/python benchmarks/bench_runner.py
	$(BIN)/python benchmarks/bench_recorder.py
	$(BIN)/python benchmarks/bench_sitl.py
	$(BIN)/python benchmarks/bench_gcs.py
	$(BIN)/python benchmarks/bench_api.py
	$(BIN)/python benchmarks/bench_fullstack.py
	$(BIN)/python benchmarks/bench_speedup.py
	$(BIN)/python benchmarks/bench_metrics.py
	$(BIN)/python benchmarks/bench_foxglove_live.py
	$(BIN)/python benchmarks/bench_console.py

soak: $(STAMP)
	$(BIN)/python benchmarks/bench_soak.py

clean:
	rm -rf $(VENV) $(LOCK_VENV) build site *.egg-info .pytest_cache .ruff_cache .hypothesis .mypy_cache .import_linter_cache
