# Two entry points do all the set-up on a fresh machine:
#   make demo   — create .venv, install terramesh, run `terramesh demo`
#   make test   — (system libraries if missing) + .venv with test extras + ruff + pytest
# make test-slow runs the heavy cases kept out of the default suite; .ci/run runs both.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
# gcc for the compiled kernels (built at install: src/terramesh/_kernels.c); shared
# libraries the gmsh wheel links against, CalculiX for the FE cross-check,
# petsc4py (PETSc 3.18, the system Python) for the DMPlex reader PyLith uses and dolfinx 0.5
# for FEniCSx's XDMF reader (test/bench only; Debian names).
BUILDDEPS := gcc
SYSDEPS := $(BUILDDEPS) libglu1-mesa libxcursor1 libxinerama1 libxft2 libgl1 calculix-ccx python3-petsc4py python3-dolfinx

.PHONY: demo test test-slow lint bench sysdeps builddeps clean

demo: $(VENV)/.installed
	$(BIN)/terramesh demo --overwrite

test: sysdeps lint
	$(BIN)/python -m pytest

test-slow: sysdeps $(VENV)/.installed-test
	$(BIN)/python -m pytest -m slow

# The habits, enforced (also as a pre-commit hook: .pre-commit-config.yaml).
lint: $(VENV)/.installed-test
	$(BIN)/ruff check src tests bench
	$(BIN)/ruff format --check src tests bench

bench: sysdeps $(VENV)/.installed-bench
	$(BIN)/python bench/bench_core.py

$(VENV)/.installed: pyproject.toml setup.py src/terramesh/_kernels.c src/terramesh/_kernels_idx.h
	@$(MAKE) --no-print-directory builddeps
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml $(VENV)/.installed
	$(BIN)/pip install -q -e '.[test]'
	touch $@

$(VENV)/.installed-bench: pyproject.toml $(VENV)/.installed-test
	$(BIN)/pip install -q -e '.[test,bench]'
	touch $@

sysdeps builddeps:
	@pkgs="$(if $(filter builddeps,$@),$(BUILDDEPS),$(SYSDEPS))"; \
	if command -v dpkg >/dev/null 2>&1; then \
	  missing=""; for p in $$pkgs; do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	  if [ -n "$$missing" ]; then echo "installing system packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; fi; \
	fi

clean:
	rm -rf $(VENV) terramesh-demo .pytest_cache
