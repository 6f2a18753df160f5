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
normalise() { tr 'A-Z_.' 'a-z--' | sort; }
locked=$(grep -oE '^[A-Za-z0-9_.-]+==[^ ]+' "$LOCK" | normalise)
latest=$("$VENV/bin/python" -m pip freeze --exclude-editable 2>/dev/null | grep '==' | normalise)
echo "test-latest: packages whose version differs from the lock (lock -> latest):"
join -t= -j1 <(sed 's/==/=/' <<<"$locked") <(sed 's/==/=/' <<<"$latest") \
  | awk -F= '$2 != $3 { printf "  %s %s -> %s\n", $1, $2, $3; n++ } END { if (!n) print "  none" }'
"$VENV/bin/python" -m pytest -q -n "${TEST_WORKERS:-2}" --dist loadfile "$@"
