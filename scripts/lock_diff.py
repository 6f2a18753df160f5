"""Print the installed packages whose version differs from a lock file's pin.

Usage: ``python scripts/lock_diff.py LOCKFILE`` (run with the environment's Python);
``make test-latest`` prints it before running the suite.
"""

import re
import sys
from importlib import metadata
from pathlib import Path

from packaging.utils import canonicalize_name


def main(lock_path: str) -> int:
    """Print ``name lock -> installed`` for every difference; always exit 0."""
    text = Path(lock_path).read_text()
    locked = {
        canonicalize_name(n): v for n, v in re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)", text, re.M)
    }
    installed = {canonicalize_name(d.metadata["Name"]): d.version for d in metadata.distributions()}
    print(f"packages whose version differs from {Path(lock_path).name} (lock -> installed):")
    rows = [
        f"  {name} {locked.get(name, '-')} -> {installed.get(name, '-')}"
        for name in sorted(set(locked) | set(installed))
        if locked.get(name) != installed.get(name) and name in locked
    ]
    print("\n".join(rows) if rows else "  none")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
