"""Maintained benchmarks are modules of the `benchmarks` package, run with `python -m benchmarks.NAME`: none edits
`sys.path` to find the solver (the frozen `benchmarks/studies/` keep theirs)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "benchmarks"


def _edits_sys_path(tree: ast.AST) -> bool:
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            target = node.func.value
            if (isinstance(target, ast.Attribute) and target.attr == "path" and isinstance(target.value, ast.Name)
                    and target.value.id == "sys"):
                return True
    return False


def test_no_maintained_benchmark_edits_sys_path():
    offenders = [p.name for p in sorted(ROOT.glob("*.py")) if _edits_sys_path(ast.parse(p.read_text()))]
    assert offenders == []


def test_the_check_sees_a_sys_path_insert():
    assert _edits_sys_path(ast.parse("import sys\nsys.path.insert(0, 'x')\n"))
    assert not _edits_sys_path(ast.parse("import sys\nprint(sys.argv)\n"))
