# glaredet: the README's commands. Everything installs into a local .venv.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
IMAGE  ?=
OUT    ?= demo_out

.PHONY: demo test lint typecheck pytest bench clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt -e '.[train,onnx,export,dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/glaredet demo $(if $(IMAGE),--image "$(IMAGE)") --out $(OUT)

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

typecheck: $(STAMP)
	$(BIN)/mypy

pytest: $(STAMP)
	$(BIN)/pytest

test: lint typecheck pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_representations.py
	$(BIN)/python benchmarks/bench_speed.py
	$(BIN)/python benchmarks/bench_layout.py
	$(BIN)/python benchmarks/bench_video.py
	$(BIN)/python benchmarks/bench_feature_mask.py
	$(BIN)/python benchmarks/bench_false_alarms.py
	$(BIN)/python benchmarks/bench_headlights.py
	$(BIN)/python benchmarks/bench_camera_range.py

clean:
	rm -rf $(VENV) demo_out .pytest_cache .ruff_cache .mypy_cache
