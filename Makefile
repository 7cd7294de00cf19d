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

.PHONY: all deps venv install test ctest pytest sanitize fuzz demo real docs lint format stubs benchmark clean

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
	@# The distribution was called `dse` before it took a name that is free on PyPI.
	@if $(PIP) show -q dse > /dev/null 2>&1; then $(PIP) uninstall -y -q dse; fi
	CMAKE_BUILD_PARALLEL_LEVEL=$(JOBS) $(PIP) install -q --no-build-isolation --no-deps \
	  -C cmake.define.DSE_BUILD_TESTS=ON -C cmake.define.DSE_WITH_TORCH=ON -C build-dir=$(BUILD) .

CTEST = ctest --test-dir $(BUILD) --output-on-failure -j $(JOBS)
# pytest runs against the installed package (python/dse is not on sys.path).
PYTEST = cd tests && ../$(PY) -m pytest -c ../pyproject.toml --rootdir=.. -q -n $(JOBS) \
  --dist loadfile --durations=15 python

ctest: install
	$(CTEST)

pytest: install
	$(PYTEST)

# CI runs this: the wheel round trip's isolated build (tests/python/package/wheel_build.py) in
# the background beside the .venv's pip install, which is mostly one core's work; the linters
# beside the build (they need only the venv; each one's output is printed whole when it ends);
# then both suites (the wheel test waits for its wheel, or builds its own if there is none).
WHEEL_TEST := build/wheel-test
test: build/.deps-stamp
	@mkdir -p $(WHEEL_TEST)
	@echo "wheel round trip: building the isolated wheel in the background ($(WHEEL_TEST)/build.log)"
	@setsid $(PYTHON) tests/python/package/wheel_build.py $(WHEEL_TEST) > $(WHEEL_TEST)/build.log 2>&1 < /dev/null &
	$(MAKE) --no-print-directory venv
	$(MAKE) --no-print-directory -j 2 -O lint install
	$(CTEST)
	$(PYTEST)

# ASan + UBSan (issue 14): the whole C++ build in build/sanitize, its ctest suite, then the
# pytest binding tests (tests/python/core) against the sanitized extension, loaded into the
# venv's Python with libasan preloaded (leak checks off there: CPython keeps its objects alive).
# alloc_dealloc_mismatch=0: an AOTInductor package's own kernels library (compiled by inductor,
# without sanitizers) frees a libstdc++ temporary buffer of std::stable_partition with free()
# that ASan saw allocated by operator new; the report is inside that library, not in dse.
SAN_BUILD := build/sanitize
# tests/sanitize/lsan.supp: leaks inside libtorch (its AOTInductor runner on a throwing run).
SAN_ENV := ASAN_OPTIONS=detect_leaks=1:abort_on_error=0:strict_string_checks=1:alloc_dealloc_mismatch=0 \
  LSAN_OPTIONS=suppressions=$(abspath tests/sanitize/lsan.supp) \
  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
sanitize: $(VENV)/.stamp
	cmake -S . -B $(SAN_BUILD) -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DDSE_SANITIZE=ON \
	  -DDSE_BUILD_TESTS=ON -DDSE_WITH_TORCH=ON -DDSE_BUILD_PYTHON=ON -DPython_EXECUTABLE=$(abspath $(PY)) \
	  -Dpybind11_DIR=$$($(PY) -m pybind11 --cmakedir) > $(SAN_BUILD).configure.log
	cmake --build $(SAN_BUILD) -j $(JOBS)
	$(SAN_ENV) ctest --test-dir $(SAN_BUILD) --output-on-failure -j $(JOBS)
	rm -rf $(SAN_BUILD)/pkg && mkdir -p $(SAN_BUILD)/pkg && cp -r python/dse $(SAN_BUILD)/pkg/
	cp $(SAN_BUILD)/_core*.so $(SAN_BUILD)/pkg/dse/
	cd tests && ASAN_OPTIONS=detect_leaks=0 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
	  LD_PRELOAD=$$(gcc -print-file-name=libasan.so):$$(gcc -print-file-name=libubsan.so) \
	  PYTHONPATH=$(abspath $(SAN_BUILD))/pkg ../$(PY) -m pytest -c ../pyproject.toml \
	  --rootdir=.. -q -p no:cacheprovider python/core

# libFuzzer (clang, ASan + UBSan) on the C++ readers, FUZZ_SECONDS each (CI: 60 s; a longer
# campaign: make fuzz FUZZ_SECONDS=3600), from the seed corpora of tests/fuzz and tests/data;
# inputs that add coverage collect in build/fuzz/corpus/<target>, a crash or sanitizer report
# stops the run and leaves its input in build/fuzz/. Then the hypothesis fuzz tests of the Python
# readers with FUZZ_EXAMPLES examples each.
FUZZ_BUILD := build/fuzz
FUZZ_SECONDS ?= 60
FUZZ_EXAMPLES ?= 5000
FUZZ_TARGETS := json_text scenario reward_json reward_meta
fuzz: install
	CC=clang CXX=clang++ cmake -S . -B $(FUZZ_BUILD) -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
	  -DDSE_FUZZ=ON -DDSE_WITH_TORCH=OFF -DDSE_BUILD_PYTHON=OFF > $(FUZZ_BUILD).configure.log
	cmake --build $(FUZZ_BUILD) -j $(JOBS) --target $(addprefix fuzz_,$(FUZZ_TARGETS))
	for t in $(FUZZ_TARGETS); do \
	  case $$t in scenario) seeds=tests/data;; json_text) seeds="tests/data tests/fuzz/corpus/reward";; \
	    *) seeds=tests/fuzz/corpus/reward;; esac; \
	  mkdir -p $(FUZZ_BUILD)/corpus/$$t; \
	  echo "fuzz_$$t: $(FUZZ_SECONDS) s"; \
	  (cd $(FUZZ_BUILD) && UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 ./fuzz_$$t \
	    -max_total_time=$(FUZZ_SECONDS) -max_len=8192 -timeout=10 -rss_limit_mb=2048 \
	    -dict=$(abspath tests/fuzz/json.dict) -print_final_stats=1 -print_coverage=0 \
	    corpus/$$t $$(for d in $$seeds; do echo $(abspath .)/$$d; done) \
	    > fuzz_$$t.log 2>&1) || { tail -40 $(FUZZ_BUILD)/fuzz_$$t.log; exit 1; }; \
	  grep -E "stat::number_of_executed_units|stat::new_units_added|cov:" $(FUZZ_BUILD)/fuzz_$$t.log | tail -3; \
	done
	cd tests && DSE_FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) ../$(PY) -m pytest -c ../pyproject.toml \
	  --rootdir=.. -q -p no:cacheprovider python/fuzz

demo: install
	$(VENV)/bin/dse demo --out $(DEMO_OUT)

# Real driving (issue 6): import ../shared/data/ngsim-commonroad, one buffer over every imported
# vehicle, train + evaluate every method, the real-data report section -> runs/real/report.md.
REAL_DATA ?= ../shared/data/ngsim-commonroad
REAL_OUT ?= runs/real
real: install
	$(VENV)/bin/dse real --data $(REAL_DATA) --out $(REAL_OUT)

# The API reference (issue 15): HTML pages of the installed package from its docstrings, the
# extension's from python/dse/_core.pyi (make stubs) -> build/docs/index.html.
DOCS_OUT ?= build/docs
docs: install
	rm -rf $(DOCS_OUT)
	$(VENV)/bin/python -m dse.util.api_docs $(DOCS_OUT)
	@echo "API reference: $(DOCS_OUT)/index.html"

lint: $(VENV)/.stamp
	$(VENV)/bin/ruff check python tests/python benchmarks
	$(VENV)/bin/ruff format --check python tests/python benchmarks
	$(VENV)/bin/mypy
	cd python && ../$(VENV)/bin/lint-imports ../pyproject.toml --no-cache
	clang-format --dry-run --Werror cpp/include/dse/*.hpp cpp/src/*.hpp cpp/src/*.cpp cpp/apps/*.cpp bindings/*.cpp bindings/*.hpp tests/cpp/*.cpp tests/cpp/*.hpp tests/fuzz/*.cpp tests/cmake_consumer/*.cpp

format: $(VENV)/.stamp
	$(VENV)/bin/ruff format python tests/python benchmarks
	$(VENV)/bin/ruff check --fix python tests/python benchmarks
	clang-format -i cpp/include/dse/*.hpp cpp/src/*.hpp cpp/src/*.cpp cpp/apps/*.cpp bindings/*.cpp bindings/*.hpp tests/cpp/*.cpp tests/cpp/*.hpp tests/fuzz/*.cpp tests/cmake_consumer/*.cpp

# Regenerates python/dse/_core.pyi from the built extension.
stubs: install
	$(VENV)/bin/pybind11-stubgen dse._core -o build/stubs --numpy-array-use-type-var
	cp build/stubs/dse/_core.pyi python/dse/_core.pyi
	$(VENV)/bin/ruff format python/dse/_core.pyi

benchmark: install
	$(PY) benchmarks/planner_throughput.py

clean:
	rm -rf build runs
