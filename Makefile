PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench install clean image

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,plot]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/wallsim demo --map maps/dd.yaml

# the compose demo's image, wallsim:latest (a Docker daemon: docker/dockerd.sh start)
image: $(STAMP)
	bash docker/build.sh

test: $(STAMP)
	$(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/wallsim bench engine --json docs/performance/engine.json
	$(BIN)/wallsim bench loop --json docs/performance/loop.json
	$(BIN)/wallsim bench eval --json docs/performance/eval.json
	@if $(BIN)/python -c "import irsim" 2>/dev/null; then \
	    $(BIN)/wallsim bench peer --json docs/performance/peer.json; \
	else echo "bench peer: skipped (IR-SIM is a bench extra: $(BIN)/pip install -e '.[bench]')"; fi

clean:
	rm -rf $(VENV) build *.egg-info
