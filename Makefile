# The two commands of the README: `make demo` and `make test`.
VENV ?= .venv
# pytest-xdist workers of `make test` (one torch thread each: docs/testing.md)
TEST_WORKERS ?= 2
BIN := $(VENV)/bin

.PHONY: setup demo test test-latest lock lint bench clean
setup:
	@bash scripts/setup.sh

demo: setup
	$(BIN)/ffusion run hydra.run.dir=outputs/demo
	@echo "demo: SLAM + feature fusion + one click per class on the default synthetic scene"
	@echo "demo: outputs/demo/metrics.json (miou, per_class_iou, feature_knn_2d, ATE),"
	@echo "      outputs/demo/segmentation/*.png, outputs/demo/recording.rrd (rerun), map.pt"

test: setup
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# The suite in a separate environment of today's newest releases (.venv-latest).
test-latest:
	@bash scripts/test_latest.sh

# Recompile the lock file from requirements/lock.in and pyproject.toml (docs/testing.md).
lock: setup
	@bash scripts/lock.sh

lint: setup
	$(BIN)/ruff check ffframework plugins tests
	$(BIN)/ruff format --check ffframework plugins tests

bench: setup
	$(BIN)/ffusion bench render --out docs/bench/render.json --table docs/benchmarks.md
	$(BIN)/ffusion bench frontend --out docs/bench/frontend.json --table docs/benchmarks.md
	$(BIN)/ffusion bench viz --out docs/bench/viz.json --table docs/benchmarks.md
	$(BIN)/ffusion bench slam --out docs/bench/slam.json --table docs/benchmarks.md
	$(BIN)/ffusion bench mapping --out docs/bench/mapping.json --table docs/benchmarks.md

clean:
	rm -rf outputs .pytest_cache .venv-latest
