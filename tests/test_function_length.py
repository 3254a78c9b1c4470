"""Short functions: no function of ``ptp_drake`` has a body longer than MAX_BODY_LINES.

The body is counted from its first statement after the docstring to its last statement; a class defined
inside a function (the ``TemplateSystem`` factories) is not part of that function: its methods are
counted one by one.
"""

from __future__ import annotations

import ast
from pathlib import Path

import ptp_drake

#: The project's "about 60 lines"; docstrings excluded.
MAX_BODY_LINES = 60


def body_lines(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines from the first to the last statement of ``fn``, docstring and nested classes left out."""
    stmts = [s for s in fn.body if not isinstance(s, ast.ClassDef)]
    if stmts and isinstance(stmts[0], ast.Expr) and isinstance(stmts[0].value, ast.Constant):
        stmts = stmts[1:]
    return 0 if not stmts else stmts[-1].end_lineno - stmts[0].lineno + 1


def test_body_lines_counts_statements_only():
    tree = ast.parse('def f():\n    """Doc.\n\n    More.\n    """\n    a = 1\n\n    return a\n')
    assert body_lines(tree.body[0]) == 3


def test_no_function_is_longer_than_the_limit():
    root = Path(ptp_drake.__file__).parent
    long = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and body_lines(node) > MAX_BODY_LINES:
                long.append(f"{path.relative_to(root)}:{node.lineno} {node.name} ({body_lines(node)} lines)")
    assert not long, "functions longer than the limit:\n" + "\n".join(long)
