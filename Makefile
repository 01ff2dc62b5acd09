# Set-up and entry points.  `make run` and `make test` each install everything first.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install run test check-dist lint bench reproduce clean clean-cache

# Extra arguments of the main job, e.g. `make run RUN_ARGS=--smoke` (every part of the job on a budget of
# seconds, as CI runs it) or `make run RUN_ARGS="--task JamDragStroke-v0 --control velocity --timesteps 50000"`.
RUN_ARGS ?=

# Where step 3 gets PyTorch.  Empty (the default): pip's configured index, as for every other package.  On
# Linux the public index's torch==2.13.0 is the CUDA build (a wheel of about 0.5 GB that pulls well over 1 GB of
# CUDA libraries); on a machine without a GPU, set it to PyTorch's CPU wheel index, the --index-url that PyTorch's
# own installation instructions give for Linux, pip and CPU:  make run TORCH_INDEX_URL=<that URL>  (before the
# first install, or after `make clean`: the install runs once).
TORCH_INDEX_URL ?=

# One line per phase: pip itself stays quiet, and the whole install downloads about 2.2 GB.
$(STAMP): pyproject.toml
	@echo "== install 1/4: creating the virtual environment $(VENV) with $(PYTHON)"
	$(PYTHON) -m venv $(VENV)
	@echo "== install 2/4: upgrading pip"
	$(PY) -m pip install --quiet --upgrade pip
	@echo "== install 3/4: PyTorch 2.13.0 from $(or $(TORCH_INDEX_URL),pip's configured index) (first, so that" \
	      "the later steps keep this build; TORCH_INDEX_URL chooses the index)"
	$(PY) -m pip install --quiet torch==2.13.0 $(if $(TORCH_INDEX_URL),--index-url $(TORCH_INDEX_URL))
	@echo "== install 4/4: jam_env (editable) with every extra: stable-baselines3, Ray and RLlib's dependencies," \
	      "TorchRL, Dask, SciPy, matplotlib, pytest; the largest step, several minutes (about 2.2 GB in all)"
	$(PY) -m pip install --quiet -e '.[train,paper,render,dev,ray]'
	touch $(STAMP)
	@echo "== installed into $(VENV); the first use compiles the numba kernels once (about 8 s before the first" \
	      "env step, 13-14 s for all of them on an idle 2-core machine; all of them ahead: '$(PY) -m jam_env cache --warm')"

install: $(STAMP)

run: $(STAMP)
	$(PY) -m agents.main --out runs/main $(RUN_ARGS)

test: $(STAMP)
	$(PY) -m pytest -n 2 --dist loadgroup -q

# Build the wheel, check its contents, install it with the core dependencies only (latest, and the
# declared minimums of tests/constraints-min.txt) in fresh venvs, and run the env there.  Needs PyPI.
check-dist: $(STAMP)
	JAM_ENV_DIST_TESTS=1 $(PY) -m pytest -n 2 -q tests/test_dist.py

lint: $(STAMP)
	$(VENV)/bin/ruff check .

bench: $(STAMP)
	$(PY) benchmarks/engine_speed.py

# Exits 3 when a claim of the table fails that is not a known disagreement the docs explain (0 otherwise, 1 on an
# error; --strict counts the known ones too): README, "Paper reproduction".
reproduce: $(STAMP)
	$(PY) -m jam_env reproduce --out runs/reproduce

# Not needed for correctness: the kernel cache is keyed by the package version and a hash of all its
# sources.  This frees the space (per-user cache dir, see `python -m jam_env cache`) and deletes
# kernels that older versions cached inside the source tree.
clean-cache:
	if [ -x $(PY) ]; then $(PY) -m jam_env cache --clear; fi
	find jam_env -name '*.nbi' -delete -o -name '*.nbc' -delete

clean: clean-cache
	rm -rf $(VENV) runs
