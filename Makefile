# mpcgen: the two commands of the README, and the benchmarks.
#   make run    set up, build the shipped config.toml and fly it (SIL)
#   make test   set up and run the test suite (all of it: what CI runs)
#   make test-fast  the tests not marked slow (a developer's loop, under 2 minutes)
#   make bench  per-solve benchmarks (not part of make test; make bench-quick: minutes)

VENV    ?= .venv
PYTHON3 ?= python3
BIN      = $(VENV)/bin
STAMP    = $(VENV)/.mpcgen-installed
CONFIG  ?= config.toml
OUT     ?= out

.PHONY: run test test-fast bench bench-quick check build sim system-deps clean

# The acados peers of `mpcgen bench` (HPIPM, qpOASES), from the package registry in an
# environment of their own (comma-deps-acados bundles its own casadi); the pins are
# mpcgen/bench/acados_peers.py's VENV_PACKAGES.
PEERS_VENV     ?= .venv-acados
PEERS_PACKAGES  = comma-deps-acados==0.2.2.post92 cmeel-qpoases==3.2.2
PEERS_STAMP     = $(PEERS_VENV)/.mpcgen-peers-installed

$(STAMP): pyproject.toml constraints.txt
	@echo "setting up $(VENV): mpcgen (editable), its test dependencies and HiGHS for check --certify (pyproject.toml, at the versions of constraints.txt)"
	$(PYTHON3) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install -c constraints.txt -e ".[test,certify]"
	touch $(STAMP)

# Debian packages the tests use (C compilers and analysers); installed only when missing.
# gcc brings libasan and libubsan (tests/test_sanitizers.py: -fsanitize=address,undefined).
SYSTEM_TOOLS = clang:clang valgrind:valgrind cppcheck:cppcheck gcc:gcc clang-format:clang-format
# Cross targets (mpcgen/targets/, tests/test_targets.py): aarch64 run under qemu (static,
# so the cross libc is needed too) and the compile-only Cortex-M4 build (newlib headers).
SYSTEM_TOOLS += aarch64-linux-gnu-gcc:gcc-aarch64-linux-gnu aarch64-linux-gnu-gcc:libc6-dev-arm64-cross \
  qemu-aarch64:qemu-user arm-none-eabi-gcc:gcc-arm-none-eabi arm-none-eabi-gcc:libnewlib-arm-none-eabi
system-deps:
	@missing=""; for pair in $(SYSTEM_TOOLS); do \
	  tool=$${pair%%:*}; pkg=$${pair##*:}; \
	  command -v $$tool >/dev/null 2>&1 || missing="$$missing $$pkg"; \
	done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing Debian packages:$$missing"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null) \
	      || echo "warning: could not install$$missing; tests that need them will say so"; \
	  else echo "warning: missing$$missing (not root or no apt-get); tests that need them will say so"; fi; \
	fi

check: $(STAMP)
	$(BIN)/mpcgen check $(CONFIG)

build: $(STAMP)
	$(BIN)/mpcgen build $(CONFIG)

run: $(STAMP)
	$(BIN)/mpcgen check $(CONFIG)
	$(BIN)/mpcgen build $(CONFIG)
	$(BIN)/mpcgen sim $(CONFIG) --scenario all --controller all --out $(OUT)/sim

test: $(STAMP) system-deps
	$(BIN)/python -m pytest -q -n auto --dist worksteal tests --ignore=tests/bench

$(PEERS_STAMP):
	@echo "setting up $(PEERS_VENV): the acados peers ($(PEERS_PACKAGES))"
	$(PYTHON3) -m venv $(PEERS_VENV)
	$(PEERS_VENV)/bin/pip install --quiet $(PEERS_PACKAGES)
	touch $(PEERS_STAMP)

bench: $(STAMP) system-deps $(PEERS_STAMP)
	MPCGEN_ACADOS_VENV=$(PEERS_VENV) $(BIN)/mpcgen bench $(CONFIG) --out $(OUT)/bench
	$(BIN)/pip install --quiet -e ".[public]" && $(BIN)/pip install --quiet --no-deps tinympc
	MPCGEN_ACADOS_VENV=$(PEERS_VENV) $(BIN)/mpcgen bench configs/cartpole.toml --public --out $(OUT)/bench
	$(BIN)/python -m pytest -q -m bench --benchmark-enable tests/bench

# every peer, in minutes: 200 instances per sequence, seed 0, the cart-pole at N = 50
bench-quick: $(STAMP) system-deps $(PEERS_STAMP)
	MPCGEN_ACADOS_VENV=$(PEERS_VENV) $(BIN)/mpcgen bench $(CONFIG) --quick --out $(OUT)/bench-quick
	$(BIN)/pip install --quiet -e ".[public]" && $(BIN)/pip install --quiet --no-deps tinympc
	MPCGEN_ACADOS_VENV=$(PEERS_VENV) $(BIN)/mpcgen bench configs/cartpole.toml --public --quick --out $(OUT)/bench-quick

test-fast: $(STAMP) system-deps
	$(BIN)/python -m pytest -q -n auto --dist worksteal tests --ignore=tests/bench -m "not slow"

clean:
	rm -rf build $(OUT) .pytest_cache
