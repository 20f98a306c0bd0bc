# itascc: `make demo` and `make test` work on a fresh machine (they run `setup` first).
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
SPECS  := task_specs/contour_following.yaml task_specs/laser_tracing.yaml
# Debian libraries for MuJoCo's off-screen rendering (EGL through Mesa) and the C toolchain;
# graphviz for itascc graph, chromium for the viewer's browser tests (Playwright drives it)
DEBS   := gcc g++ binutils libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 graphviz chromium

.PHONY: setup system-deps test demo bench experiments golden lint asan c-example clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@$(MAKE) --no-print-directory system-deps
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	$(PY) -c "from itascc.build import warm_cache; warm_cache()"  # the runtime's task-independent objects
	@touch $(STAMP)

system-deps:
	@missing=""; for p in $(DEBS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then echo "installing:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  else echo "missing Debian packages:$$missing (run: sudo apt-get install$$missing)"; exit 1; fi; \
	fi

test: setup
	$(VENV)/bin/ruff check itascc tests
	$(PY) -m pytest -q

demo: setup
	@for s in $(SPECS); do echo "== itascc compile $$s"; $(VENV)/bin/itascc compile $$s || exit 1; done
	@echo "== itascc simulate task_specs/contour_following.yaml --scenario experiment1 (122 s of the paper's experiment 1)"
	@MUJOCO_GL=egl $(VENV)/bin/itascc simulate task_specs/contour_following.yaml --scenario experiment1 --out out/experiment1
	@echo "== plots, log and summary: $$(pwd)/out/experiment1/ (fig6_contour.png fig7_persons.png fig8_outputs.png run.gif log.csv summary.json)"

# The runtime fuzz, control and estimator tests against extensions built with AddressSanitizer
# (a separate build key). CPython leaks by design: leak detection off.
ASAN_TESTS := tests/test_fuzz_runtime.py tests/test_control.py tests/test_estimate.py tests/test_qp_dense.py tests/test_levels.py tests/test_c_api.py
asan: setup
	ITASCC_SANITIZE=address LD_PRELOAD=$$(gcc -print-file-name=libasan.so) \
	  ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 MUJOCO_GL=egl $(PY) -m pytest -q -p no:cacheprovider $(ASAN_TESTS)

# The paper task's kinematic closed loop in plain C (examples/c_loop): no Python at run time.
# The library is built from the committed sources (generated/contour_following) if needed.
CF := generated/contour_following
c-example: setup
	@$(PY) -c "import itascc; itascc.load('$(CF)')"
	@mkdir -p out
	cc -std=c99 -O2 -Wall -Wextra -Werror -pedantic -I$(CF) examples/c_loop/main.c \
	  $(CF)/build/libcontour_following.a -lm -o out/c_loop
	./out/c_loop 1000000

# The benchmark's peers (placo, mink + daqp: pyproject's "bench" extra) in a venv of their own,
# since placo pins an older Pinocchio than itascc's.
BENCH_VENV := .venv-bench
BENCH_STAMP := $(BENCH_VENV)/.installed
$(BENCH_STAMP): pyproject.toml
	python3 -m venv $(BENCH_VENV)
	$(BENCH_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(BENCH_VENV)/bin/python -m pip install --quiet $$($(PY) -c "import tomllib; \
	  print(' '.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['optional-dependencies']['bench']))")
	@touch $(BENCH_STAMP)

# TSID (pyproject's "bench-tsid" extra, run as itascc/bench_tsid.py) links a third Pinocchio (3.4):
# a third venv, wheels only.
TSID_VENV := .venv-tsid
TSID_STAMP := $(TSID_VENV)/.installed
$(TSID_STAMP): pyproject.toml
	python3 -m venv $(TSID_VENV)
	$(TSID_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(TSID_VENV)/bin/python -m pip install --quiet --only-binary=:all: $$($(PY) -c "import tomllib; \
	  print(' '.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['optional-dependencies']['bench-tsid']))")
	@touch $(TSID_STAMP)

bench: setup $(BENCH_STAMP) $(TSID_STAMP)
	OPENBLAS_NUM_THREADS=1 ITASCC_BENCH_PEERS=$(BENCH_VENV)/bin/python \
	  ITASCC_BENCH_TSID=$(TSID_VENV)/bin/python $(PY) -m itascc.bench

# the paper's experiments and their variants, full laps side by side (about 10 minutes)
experiments: setup
	MUJOCO_GL=egl $(PY) -m itascc.sim.experiments --out out

golden: setup
	$(PY) tests/golden/update.py
	@git --no-pager diff --stat -- generated tests/golden; git --no-pager diff -- tests/golden | head -200

lint: setup
	$(VENV)/bin/ruff check itascc tests

clean:
	rm -rf $(VENV) $(BENCH_VENV) $(TSID_VENV) generated/*/build .pytest_cache
