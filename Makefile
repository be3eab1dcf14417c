# PianoCG Workbench — `make run` opens the app, `make test` runs the whole suite.
# Both set up .venv (and, as root, the system packages Qt and FluidSynth need) first.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
APT_PACKAGES := xvfb xauth pulseaudio pulseaudio-utils libva-drm2 libva-x11-2 libxcb-icccm4 libxcb-image0 libxcb-keysyms1 libxcb-randr0 \
  libxcb-render-util0 libxcb-shape0 libxcb-xinerama0 libxcb-xkb1 libxkbcommon-x11-0 \
  libxcb-cursor0 libgl1 libegl1 libglx-mesa0 libosmesa6 libfontconfig1 libdbus-1-3 \
  fluidsynth fluid-soundfont-gm timgm6mb-soundfont

.PHONY: run test bench system venv clean sample-sessions lock

system:
	@missing=""; for p in $(APT_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = "0" ]; then \
	    echo "installing system packages:$$missing"; \
	    DEBIAN_FRONTEND=noninteractive apt-get update -qq && \
	    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing >/dev/null; \
	  else echo "missing system packages (install them as root):$$missing"; fi; \
	fi

# The venv holds exactly the versions in requirements.lock (hash-checked); the package itself
# goes in editable with no dependencies of its own, so nothing outside the lock is resolved.
$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --require-hashes --no-deps -r requirements.lock
	$(BIN)/python -m pip install -q --no-deps -e .
	$(BIN)/python tools/check_lock.py requirements.lock
	$(BIN)/pianocg warmup
	touch $(STAMP)

# Refresh the lock from pyproject's ranges (the newest versions they admit today).
lock:
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q pip-tools
	$(BIN)/pip-compile -q --generate-hashes --strip-extras --allow-unsafe --no-emit-index-url \
	  --no-emit-find-links --extra test -o requirements.lock pyproject.toml
	sed -i 's|^#    pip-compile .*|#    make lock|' requirements.lock


venv: $(STAMP)

run: system venv
	$(BIN)/pianocg open

test: system venv
	$(BIN)/python -m pytest -q

bench: system venv
	$(BIN)/python -m pip install -q -e '.[test,bench]'
	$(BIN)/python -m pip install -q --no-deps synctoolbox libfmp
	for b in benchmarks/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

sample-sessions: system venv
	$(BIN)/python tools/make_sample_sessions.py

clean:
	rm -rf $(VENV) build *.egg-info
