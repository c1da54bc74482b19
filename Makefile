# glaredet: the README's commands. Everything installs into a local .venv.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
IMAGE  ?=
OUT    ?= demo_out
# Local wheel folders (this machine's torch 2.13.0+cpu among them). With them, uv installs
# the whole set in seconds; without them uv would fetch a multi-GB CUDA torch, so pip does.
# Python's .pyc cache stays on for everything make runs: where PYTHONDONTWRITEBYTECODE
# is set, as on this machine, every process (test workers, CLI subprocesses, Ray's
# workers) would compile torch, Ray and pandas from source again, 7 s a process for torch
# alone (pytest: 345 s with it set, 247 s with the cache).
unexport PYTHONDONTWRITEBYTECODE
FIND_LINKS ?= $(PIP_FIND_LINKS)
EXTRAS := .[train,onnx,export,dev,ros,fleet,serve]
# two workers on a 2-core machine, one thread each (torch and onnxruntime would otherwise
# start two threads per worker and share the cores four ways)
PYTEST := OMP_NUM_THREADS=1 $(BIN)/pytest -n 2 --dist loadgroup --durations=15
# every folder of Python the checks read
CODE   := src lab tests benchmarks fuzz conftest.py

.PHONY: demo test test-fast lint typecheck browser pytest pytest-fast fuzz bench lab-report clean

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
ifneq ($(strip $(FIND_LINKS)),)
	$(BIN)/pip install -q -c constraints.txt uv
	$(BIN)/uv pip install -q --python $(BIN)/python $(foreach d,$(FIND_LINKS),--find-links $(d)) \
		-c constraints.txt -e '$(EXTRAS)'
else
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -c constraints.txt uv -e '$(EXTRAS)'
endif
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/glaredet demo $(if $(IMAGE),--image "$(IMAGE)") --out $(OUT)

lint: $(STAMP)
	$(BIN)/ruff check $(CODE)
	$(BIN)/ruff format --check $(CODE)

typecheck: $(STAMP)
	$(BIN)/mypy

# every test, the slow ones included (CI runs this)
pytest: $(STAMP)
	$(PYTEST)

# the edit loop: the tests not marked slow
pytest-fast: $(STAMP)
	$(PYTEST) -m "not slow"

test: lint typecheck browser pytest

# the browser test's Chromium: Debian's package, installed where apt can (as root, as in CI);
# elsewhere the test is skipped and says why
browser:
	@command -v chromium >/dev/null 2>&1 || { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null && \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } || \
	    echo "no Chromium here: the browser test of glaredet serve will be skipped"

test-fast: lint typecheck pytest-fast

# the fuzz targets with many more examples than make test runs (tests/test_fuzz.py)
fuzz: $(STAMP)
	GLAREDET_FUZZ_EXAMPLES=20000 $(BIN)/pytest -q -p no:cacheprovider tests/test_fuzz.py
	$(BIN)/uv pip install -q --python $(BIN)/python -c constraints.txt atheris
	mkdir -p runs/fuzz && cd runs/fuzz && PYTHONPATH=$(CURDIR) $(CURDIR)/$(BIN)/python \
	    $(CURDIR)/fuzz/atheris_targets.py image -max_total_time=300 && \
	    PYTHONPATH=$(CURDIR) $(CURDIR)/$(BIN)/python \
	    $(CURDIR)/fuzz/atheris_targets.py config -max_total_time=300

# the lab's report of the kept results (results/REPORT.md and results/figures)
lab-report: $(STAMP)
	$(BIN)/python -m lab report

bench: $(STAMP)
	PYTHONPATH=. $(BIN)/python benchmarks/bench_representations.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_speed.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_layout.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_video.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_feature_mask.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_false_alarms.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_headlights.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_camera_range.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_memory.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_bag.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_fleet.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_serve.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_efficiency.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_efficiency.py --frame 1920x1080 \
		--out results/bench_efficiency_1080p.json
	PYTHONPATH=. $(BIN)/python benchmarks/bench_efficiency.py --candidate student-w12 \
		--candidate student-in128 --candidate student-lite0-128 --candidate student-rgb8-192-release \
		--candidate student-lite0-192-release --candidate student-lite0-w8-release \
		--candidate student-rgb8-release --candidate student-rgb8-s2-208-release \
		--candidate student-rgb8-s2-x55-release --candidate student-rgb8-s2-b9-232-release \
		--candidate student-rgb8-s2-b9-256-release --out results/bench_candidates.json
	PYTHONPATH=. $(BIN)/python benchmarks/bench_lean.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_flops.py --recipe default --recipe fast \
		--recipe student-lite0-w8-release --recipe student-rgb8-192-release \
		--recipe student-rgb8-b7-s2-release --recipe student-rgb8-s2-208-release \
		--recipe student-rgb8-s2-x55-release --recipe student-rgb8-s2-b9-232-release \
		--recipe student-rgb8-s2-b9-256-release --sizes 128,192,208,224,232,256

clean:
	rm -rf $(VENV) demo_out .pytest_cache .ruff_cache .mypy_cache
