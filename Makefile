# dse: two commands. `make demo` runs the main job, `make test` runs ctest + pytest.
# Both install what is missing (Debian packages from debian-deps.txt, a .venv with the pinned
# tools and torch==2.13.0, the package built with scikit-build-core) and are idempotent.
SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
BUILD := build/py
DEMO_OUT ?= runs/demo
JOBS ?= $(shell nproc)

.PHONY: all deps venv install test ctest pytest demo real lint format stubs benchmark clean

all: install

# Debian packages: install only the missing ones (needs root, as on CI and the dev machines).
build/.deps-stamp: debian-deps.txt
	@missing=$$(while read -r p; do [[ -z "$$p" || "$$p" == \#* ]] && continue; \
	  dpkg-query -W -f='$${Status}' "$$p" 2>/dev/null | grep -q "install ok installed" || echo "$$p"; \
	  done < debian-deps.txt); \
	if [[ -n "$$missing" ]]; then \
	  echo "installing Debian packages: $$missing"; \
	  SUDO=$$([[ $$(id -u) -eq 0 ]] || echo sudo); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
	@mkdir -p build && touch $@

deps: build/.deps-stamp

# The virtual environment with pinned tools; torch==2.13.0 is the CPU build on this disk.
$(VENV)/.stamp: requirements-dev.txt build/.deps-stamp
	@[[ -x $(PY) ]] || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -r requirements-dev.txt
	@touch $@

venv: $(VENV)/.stamp

# The package: C++ core, extension, dse-plan and the GoogleTest suite in one CMake build dir.
install: $(VENV)/.stamp
	CMAKE_BUILD_PARALLEL_LEVEL=$(JOBS) $(PIP) install -q --no-build-isolation --no-deps \
	  -C cmake.define.DSE_BUILD_TESTS=ON -C build-dir=$(BUILD) .

ctest: install
	ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS)

# pytest runs against the installed package (python/dse is not on sys.path).
pytest: install
	cd tests && ../$(PY) -m pytest -c ../pyproject.toml --rootdir=.. -q python

# CI runs this: the linters first (cheap), then both suites.
test: lint ctest pytest

demo: install
	$(VENV)/bin/dse demo --out $(DEMO_OUT)

# Real driving (issue 6): import ../shared/data/ngsim-commonroad, one buffer over every imported
# vehicle, train + evaluate every method, the real-data report section -> runs/real/report.md.
REAL_DATA ?= ../shared/data/ngsim-commonroad
REAL_OUT ?= runs/real
real: install
	$(VENV)/bin/dse real --data $(REAL_DATA) --out $(REAL_OUT)

lint: $(VENV)/.stamp
	$(VENV)/bin/ruff check python tests/python benchmarks
	$(VENV)/bin/ruff format --check python tests/python benchmarks
	$(VENV)/bin/mypy
	cd python && ../$(VENV)/bin/lint-imports ../pyproject.toml --no-cache
	clang-format --dry-run --Werror cpp/include/dse/*.hpp cpp/src/*.hpp cpp/src/*.cpp cpp/apps/*.cpp bindings/*.cpp bindings/*.hpp tests/cpp/*.cpp tests/cpp/*.hpp

format: $(VENV)/.stamp
	$(VENV)/bin/ruff format python tests/python benchmarks
	$(VENV)/bin/ruff check --fix python tests/python benchmarks
	clang-format -i cpp/include/dse/*.hpp cpp/src/*.hpp cpp/src/*.cpp cpp/apps/*.cpp bindings/*.cpp bindings/*.hpp tests/cpp/*.cpp tests/cpp/*.hpp

# Regenerates python/dse/_core.pyi from the built extension.
stubs: install
	$(VENV)/bin/pybind11-stubgen dse._core -o build/stubs --numpy-array-use-type-var
	cp build/stubs/dse/_core.pyi python/dse/_core.pyi
	$(VENV)/bin/ruff format python/dse/_core.pyi

benchmark: install
	$(PY) benchmarks/planner_throughput.py

clean:
	rm -rf build runs
