# The two commands of the README: `make demo` and `make test`.
VENV ?= .venv
# pytest-xdist workers of `make test` (one torch thread each: docs/testing.md)
TEST_WORKERS ?= 2
BIN := $(VENV)/bin

.PHONY: setup demo test lint bench clean
setup:
	@bash scripts/setup.sh

demo: setup
	$(BIN)/ffusion run hydra.run.dir=outputs/demo
	@echo "demo: SLAM + feature fusion + one click per class on the default synthetic scene"
	@echo "demo: outputs/demo/metrics.json (miou, per_class_iou, feature_knn_2d, ATE),"
	@echo "      outputs/demo/segmentation/*.png, outputs/demo/recording.rrd (rerun), map.pt"

test: setup
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

lint: setup
	$(BIN)/ruff check ffframework plugins tests
	$(BIN)/ruff format --check ffframework plugins tests

bench: setup
	$(BIN)/ffusion bench render --out docs/bench/render.json
	$(BIN)/ffusion bench frontend --out docs/bench/frontend.json
	$(BIN)/ffusion bench viz --out docs/bench/viz.json
	$(BIN)/ffusion bench slam --out docs/bench/slam.json

clean:
	rm -rf outputs .pytest_cache
