# Two entry points for a fresh machine: `make demo` (the main job) and `make test`.
# Both build .venv on first use (and install the EGL system libraries MuJoCo's
# offscreen renderer needs, when they are missing and we are allowed to).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: demo test setup sysdeps lint clean

$(BIN)/qpservo: pyproject.toml
	@$(MAKE) --no-print-directory sysdeps
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	@touch $@

setup: $(BIN)/qpservo

# libegl1 + libgl1-mesa-dri: EGL and Mesa's software rasteriser for MUJOCO_GL=egl.
sysdeps:
	@if ! ldconfig -p | grep -q 'libEGL.so.1' || ! ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then \
	  if command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libegl1 libgl1-mesa-dri; \
	  else echo "qpservo: install libegl1 and libgl1-mesa-dri (sudo apt-get install libegl1 libgl1-mesa-dri) for offscreen rendering" >&2; fi; \
	fi

demo: setup
	$(BIN)/qpservo run tasks/cylinder.yaml --out runs/demo

test: setup
	$(BIN)/python -m pytest -q

lint: setup
	$(BIN)/ruff check . && $(BIN)/ruff format --check . && $(BIN)/mypy relations qpservo sim

clean:
	rm -rf $(VENV) runs .pytest_cache
