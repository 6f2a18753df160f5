#!/usr/bin/env bash
# `make lock`: compile requirements/lock.in into the lock file the set-up installs from:
# exact versions and sha256 hashes of every package, transitive ones included, for
# Linux x86_64 and CPython 3.11 (docs/testing.md, "The lock file").
set -euo pipefail
cd "$(dirname "$0")/.."
UV=${UV:-.venv/bin/uv}
[ -x "$UV" ] || UV=$(command -v uv) || { echo "lock: uv not found (make setup installs it)" >&2; exit 1; }
# /opt/wheels holds the torch CPU build on this machine kind; the lock hashes that file.
"$UV" pip compile requirements/lock.in \
  --python-version 3.11 --python-platform x86_64-manylinux_2_36 \
  --find-links /opt/wheels --generate-hashes \
  --no-emit-package ffframework --no-emit-package ffusion-example-frontend \
  --custom-compile-command "make lock" \
  -o requirements/lock-py311-linux-x86_64.txt "$@"
