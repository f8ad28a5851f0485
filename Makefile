# laiflow: the two commands of the README, and a few more.
VENV := .venv
BIN := $(VENV)/bin
export VTK_DEFAULT_OPENGL_WINDOW ?= vtkOSOpenGLRenderWindow

.PHONY: demo test bootstrap bench accuracy lab clean

bootstrap:
	@bash scripts/bootstrap.sh

## demo: synthesise a 6-plant scene, run the paper flow on it, print the results
demo: bootstrap
	@$(BIN)/laiflow demo --out laiflow-out/demo

## test: the test suite (under 10 minutes on 2 cores)
test: bootstrap
	@$(BIN)/python -m pytest -q -n 2 --dist loadfile -m "not bench and not serial"
	@$(BIN)/python -m pytest -q -m serial

## accuracy: rewrite docs/accuracy.md (slow)
accuracy: bootstrap
	@$(BIN)/python benchmarks/accuracy.py

## bench: rewrite docs/performance.md (slow)
bench: bootstrap
	@$(BIN)/python benchmarks/bench.py

lab: bootstrap
	@$(BIN)/jupyter lab notebooks/

clean:
	rm -rf laiflow-out .pytest_cache
