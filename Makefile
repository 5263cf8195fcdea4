# Two commands on a fresh machine: `make demo` and `make test`. Both bootstrap .venv themselves.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PIP := $(BIN)/python -m pip
CONSTRAINTS := -c constraints.txt
PY_SOURCES := pcc simulator firmware_protocol gateway runtime models tests bench docker setup.py

.PHONY: demo test bench bench-board figures docker-test lint model experiments venv venv-dev system-deps ha-venv clean firmware

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip setuptools wheel

# The runtime install: what the gateway needs (no torch).
$(VENV)/.stamp-run: pyproject.toml constraints.txt | $(BIN)/python
	$(PIP) install --quiet $(CONSTRAINTS) -e .
	touch $@

# Everything: training (torch CPU 2.13.0), PDR (gaitmap) and the test tools.
$(VENV)/.stamp-dev: pyproject.toml constraints.txt | $(BIN)/python
	$(PIP) install --quiet $(CONSTRAINTS) -e '.[train,pdr,dev]'
	touch $@ $(VENV)/.stamp-run

venv: $(VENV)/.stamp-run
venv-dev: $(VENV)/.stamp-dev

# Debian packages the tests use: a real browser for the dashboard, a PostgreSQL server, an MQTT
# broker. Missing ones stop CI (PCC_REQUIRE set by .ci/run); locally their tests skip, saying so.
system-deps:
	@bash .ci/system-deps.sh || [ -z "$$PCC_REQUIRE" ]

# The node firmware (firmware/README.md): build/firmware/node-dwm1001.elf and .hex for the DWM1001
# (with its flash / RAM report, refused over 64 / 32 KB), build/firmware/node-host, the C tests
# and the fuzzer. The Debian toolchain is installed first when missing (as root).
FIRMWARE_DEPS := gcc-arm-none-eabi libnewlib-arm-none-eabi clang libclang-rt-14-dev
firmware:
	@bash .ci/system-deps.sh $(FIRMWARE_DEPS) || [ -z "$$PCC_REQUIRE" ]
	$(MAKE) -C firmware BUILD=$(CURDIR)/build/firmware all

# Home Assistant (Python 3.13, its own .venv-ha, pinned in .ci/ha-requirements.txt) for the test that
# runs one against the gateway; built once, then a hash check. Missing: that test skips locally.
ha-venv:
	@bash .ci/ha-venv.sh || [ -z "$$PCC_REQUIRE" ]

demo: $(VENV)/.stamp-run
	$(BIN)/pcc demo

# The suite in two passes: first every test that asserts no wall-clock rate or deadline, on
# TEST_WORKERS processes (pytest-xdist, a file's tests kept together on one worker), then the
# `realtime` ones (40 Hz streams, deadlines, a browser following a walk) alone, so that nothing
# competes with them for the CPU. The second pass runs even when the first fails.
TEST_WORKERS ?= 2
test: $(VENV)/.stamp-dev system-deps ha-venv
	$(BIN)/ruff check $(PY_SOURCES)
	@status=0; \
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m "not slow and not realtime" --durations=15 || status=$$?; \
	$(BIN)/python -m pytest -q -m "realtime and not slow" --durations=10 || status=$$?; \
	exit $$status

bench: $(VENV)/.stamp-dev
	$(BIN)/python -m pytest -q -m slow -s bench tests

# Issue 28: the whole gateway process at 40 Hz as a small board would run it (bench/board.py): CPU
# share, acquisition CPU a superframe, a 0.2-core cgroup quota, RSS after 10 minutes, replay, the
# paper network; one JSON line at the end (about 20 minutes; root for the cgroup, mosquitto).
bench-board: $(VENV)/.stamp-dev
	$(BIN)/python bench/board.py

# The container image built with podman and run here against `pcc emulate` (docker/test.py; root).
docker-test: $(VENV)/.stamp-run
	$(BIN)/python docker/test.py

# The fast stated figures (README, docs/results.md) rerun; fails when one moved past its tolerance (bench/check_figures.py).
figures: $(VENV)/.stamp-dev
	$(BIN)/python bench/check_figures.py

lint: $(VENV)/.stamp-dev
	$(BIN)/ruff check $(PY_SOURCES)

model: $(VENV)/.stamp-dev
	bash models/make_model.sh

# The paper's experiments and ours (docs/results.md, "Experiments"): each one resumes from its cache in
# EXPERIMENTS_OUT; a failing one (environment without simulator sessions) does not stop the others.
# ablation and pdr train only models of their own once windows has made the shared recordings and
# the standard models, so they then run side by side (one core each, logs in EXPERIMENTS_OUT).
EXPERIMENTS_FIRST := windows references smoothing environment
EXPERIMENTS_SIDE_BY_SIDE := ablation pdr
EXPERIMENTS_OUT ?= build/experiments
# the recipe: `--recipe shipped` (the shipped model's data and epochs on six windows: `windows` and
# `ablation` take hours on one core, resumed from the cache by the next `make experiments`);
# `--quick` for the short one (models/README.md "Experiments")
EXPERIMENTS_FLAGS ?= --recipe shipped
EXPERIMENT = OMP_NUM_THREADS=1 nice $(BIN)/pcc experiment
experiments: $(VENV)/.stamp-dev
	@mkdir -p $(EXPERIMENTS_OUT); failed=""; \
	for name in $(EXPERIMENTS_FIRST); do \
		$(EXPERIMENT) $$name --out $(EXPERIMENTS_OUT) $(EXPERIMENTS_FLAGS) || failed="$$failed $$name"; \
	done; \
	case "$$failed" in \
	*windows*) for name in $(EXPERIMENTS_SIDE_BY_SIDE); do \
		$(EXPERIMENT) $$name --out $(EXPERIMENTS_OUT) $(EXPERIMENTS_FLAGS) || failed="$$failed $$name"; done ;; \
	*) jobs=""; for name in $(EXPERIMENTS_SIDE_BY_SIDE); do \
		echo "experiment $$name: running, log in $(EXPERIMENTS_OUT)/$$name.log"; \
		$(EXPERIMENT) $$name --out $(EXPERIMENTS_OUT) $(EXPERIMENTS_FLAGS) > $(EXPERIMENTS_OUT)/$$name.log 2>&1 & \
		jobs="$$jobs $$!:$$name"; done; \
		for job in $$jobs; do wait $${job%%:*} || failed="$$failed $${job#*:}"; tail -n 1 $(EXPERIMENTS_OUT)/$${job#*:}.log; done ;; \
	esac; \
	if [ -n "$$failed" ]; then echo "experiments that did not finish:$$failed" >&2; exit 1; fi

clean:
	rm -rf $(VENV) .venv-ha .pytest_cache .ruff_cache .hypothesis
