"""No function of ``ffframework/`` is longer than :data:`MAX_LINES` lines.

A function's length is its span in the source, from the ``def`` line to its last line
(docstring, comments and blank lines included; decorators not). Methods and nested
functions count on their own and as part of the function holding them. A function
over the limit is split by job into named helpers, never by an arbitrary line count.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
PACKAGE = ROOT / "ffframework"
MAX_LINES = 100


def function_lengths(source: str) -> list[tuple[str, int, int]]:
    """``(qualified name, first line, length in lines)`` of every function in ``source``.

    Nested names are dotted: ``Class.method``, ``outer.inner``.
    """
    found: list[tuple[str, int, int]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    found.append((name, child.lineno, child.end_lineno - child.lineno + 1))
                visit(child, f"{name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return found


def long_functions(package: Path = PACKAGE, limit: int = MAX_LINES) -> list[str]:
    """``"path:line name (N lines)"`` for every function of ``package`` over ``limit`` lines."""
    out = []
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package.parent).as_posix()
        for name, line, length in function_lengths(path.read_text(encoding="utf-8")):
            if length > limit:
                out.append(f"{rel}:{line} {name} ({length} lines)")
    return out


def test_no_function_is_longer_than_the_limit():
    assert PACKAGE.is_dir()
    too_long = long_functions()
    assert not too_long, (
        f"functions over {MAX_LINES} lines (split each by job into named helpers):\n"
        + "\n".join(too_long)
    )


def test_the_check_names_a_long_method_and_a_long_nested_function(tmp_path):
    body = "\n".join(f"        x{i} = {i}" for i in range(MAX_LINES))
    nested = "\n".join(f"            y{i} = {i}" for i in range(MAX_LINES))
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "mod.py").write_text(
        "class A:\n"
        "    def long(self):\n" + body + "\n"
        "    def short(self):\n"
        "        return 1\n"
        "\n"
        "async def outer():\n"
        "    def inner():\n" + nested + "\n"
        "    return inner\n",
        encoding="utf-8",
    )
    found = long_functions(tmp_path / "pkg")
    assert found == [
        f"pkg/mod.py:2 A.long ({MAX_LINES + 1} lines)",
        f"pkg/mod.py:106 outer ({MAX_LINES + 3} lines)",
        f"pkg/mod.py:107 outer.inner ({MAX_LINES + 1} lines)",
    ]
    assert long_functions(tmp_path / "pkg", limit=MAX_LINES + 3) == []
