# `make up` trains on the embedded default (router inside the learner, loopback, one machine);
# `make test` runs the test suite. Both create the virtual environment when it is missing.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
ARGS ?=
TORCH_INDEX_URL ?=

.PHONY: venv up test bench clean

$(BIN)/prior: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first, pinned (an unpinned torch may pull a multi-GB CUDA build); where the index serves
	# CUDA wheels, TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu picks the CPU build
	$(BIN)/pip install --quiet torch==2.13.0 $(if $(TORCH_INDEX_URL),--extra-index-url $(TORCH_INDEX_URL))
	$(BIN)/pip install --quiet -e '.[learner,viewer,test]'
	touch $(BIN)/prior

venv: $(BIN)/prior

up: venv
	$(BIN)/prior up $(ARGS)

test: venv
	bash scripts/test.sh $(ARGS)

bench: venv
	$(BIN)/prior bench sim --envs 64 --seconds 5 --json

clean:
	rm -rf $(VENV) runs

# The compose system for real (deploy/docker): needs root and minutes, so not part of `make test`.
# Starts a Docker engine if none runs (and stops only that one), builds the images offline, runs
# `docker-compose up --scale sim-server=3` and checks it from the host; prints one JSON line.
.PHONY: test-docker
test-docker: venv
	nice -n 19 $(BIN)/python tests/deploy/docker_system.py $(ARGS)
