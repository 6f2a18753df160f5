#!/usr/bin/env bash
# Run the README's test command while a CPU hog keeps every core busy.
#
#   bash scripts/test_under_load.sh [HOG_SECONDS]
#
# One busy loop per core (nproc), each bounded: it stops by itself after
# HOG_SECONDS (default 1800) and is also killed when the suite ends. The
# suite's deadlines must hold on a machine this loaded; the script prints the
# wall time and exits with the suite's exit code.
set -euo pipefail
cd "$(dirname "$0")/.."

HOG_SECONDS=${1:-1800}
CORES=$(nproc)
PY=${PYTHON:-python3}
hogs=()
cleanup() { for pid in "${hogs[@]}"; do kill "$pid" 2>/dev/null || true; done; }
trap cleanup EXIT

for _ in $(seq "$CORES"); do
  "$PY" -c "
import time
end = time.monotonic() + $HOG_SECONDS
x = 0
while time.monotonic() < end:
    for _ in range(100000):
        x += 1
" &
  hogs+=($!)
done
echo "[under load] ${CORES} busy loops for at most ${HOG_SECONDS} s: ${hogs[*]}"

start=$(date +%s)
set +e
make test
rc=$?
set -e
end=$(date +%s)
echo "[under load] make test exit ${rc}, wall $((end - start)) s with ${CORES} busy loops"
exit "$rc"
