#!/usr/bin/env bash
# `make test-latest`: build a separate environment (.venv-latest) from pyproject.toml's
# ranges with today's newest releases, list what differs from the lock, run the suite.
# Finds an upstream release that breaks us on a day we choose (docs/testing.md).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${LATEST_VENV:-.venv-latest}
LOCK=requirements/lock-py311-linux-x86_64.txt
rm -rf "$VENV"
VENV="$VENV" FFUSION_DEPS=latest bash scripts/setup.sh
"$VENV/bin/python" scripts/lock_diff.py "$LOCK"
"$VENV/bin/python" -m pytest -q -n "${TEST_WORKERS:-2}" --dist loadfile "$@"
