"""Every Warp kernel in solver/ groups its arguments, and writes only to those it lists under ``# Out:``.

The groups (docs/solver.md, "The kernel layer"): ``# Model:`` (built once), ``# State in:`` (what a checkpoint
saves), ``# Data in:`` (the step's scratch), ``# In:`` (the launch's scalars), ``# Out:`` (what the kernel writes).
A write is an assignment to an element or field of the argument, an atomic on it, or passing it to a `wp.func` that
writes that parameter (followed through every `wp.func` of solver/, by name).
"""

import ast
import pathlib
import re

SOLVER = pathlib.Path(__file__).resolve().parent.parent / "solver"
GROUP = re.compile(r"^\s*# (Model|State in|Data in|In|Out)( \(.*\))?:")
READ_ONLY = {"Model", "State in", "Data in", "In"}
WRITING_BUILTINS = re.compile(r"^(atomic_\w+|tile_store|tile_atomic_add|array_scan)$")


def _decorated(fn: ast.FunctionDef, word: str) -> bool:
    for d in fn.decorator_list:
        target = d.func if isinstance(d, ast.Call) else d
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name == word:
            return True
    return False


def _callee(call: ast.Call) -> str | None:
    f = call.func
    if isinstance(f, ast.Attribute):
        return f.attr
    if isinstance(f, ast.Name):
        return f.id
    return None


def _root(node) -> str | None:
    while isinstance(node, (ast.Subscript, ast.Attribute)):
        node = node.value
    return node.id if isinstance(node, ast.Name) else None


def _writes(fn: ast.FunctionDef, funcs: dict) -> set[str]:
    """Names `fn` writes through (see the module docstring); `funcs`: wp.func name → its written parameter positions and names."""
    out = set()
    for node in ast.walk(fn):
        targets = []
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
            targets = [node.target]
        for t in targets:
            for e in (t.elts if isinstance(t, ast.Tuple) else [t]):
                if isinstance(e, (ast.Subscript, ast.Attribute)):
                    out.add(_root(e))
        if isinstance(node, ast.Call):
            name = _callee(node)
            if name and WRITING_BUILTINS.match(name) and node.args:
                out.add(_root(node.args[0]))
            if name in funcs:
                positions, names = funcs[name]
                for k, a in enumerate(node.args):
                    if k in positions:
                        out.add(_root(a))
                for kw in node.keywords:
                    if kw.arg in names:
                        out.add(_root(kw.value))
    out.discard(None)
    return out


def _parse(sources: dict[str, str]):
    trees = {path: ast.parse(text) for path, text in sources.items()}
    kernels, funcs = [], {}
    for path, tree in trees.items():
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef):
                if _decorated(node, "kernel"):
                    kernels.append((path, node))
                elif _decorated(node, "func"):
                    funcs.setdefault(node.name, []).append(node)
    # which parameters each wp.func writes, to a fixed point (a func passing its parameter on to a writing one)
    written: dict = {name: (set(), set()) for name in funcs}
    changed = True
    while changed:
        changed = False
        for name, defs in funcs.items():
            for fn in defs:
                params = [a.arg for a in fn.args.args]
                w = _writes(fn, written)
                pos = {k for k, p in enumerate(params) if p in w}
                if not pos <= written[name][0]:
                    written[name][0].update(pos)
                    written[name][1].update(params[k] for k in pos)
                    changed = True
    return kernels, written


def violations(sources: dict[str, str]) -> list[str]:
    """Every ungrouped argument and every write to a read-only group, as 'file:kernel: message'."""
    kernels, written = _parse(sources)
    out = []
    for path, fn in kernels:
        lines = sources[path].splitlines()
        w = _writes(fn, written)
        for a in fn.args.args:
            group = None
            for ln in range(a.lineno - 1, fn.lineno - 2, -1):
                m = GROUP.match(lines[ln])
                if m:
                    group = m.group(1)
                    break
            if group is None:
                out.append(f"{path}:{fn.name}: argument {a.arg} is in no group")
            elif group in READ_ONLY and a.arg in w:
                out.append(f"{path}:{fn.name}: {a.arg} is listed under '# {group}:' but written")
    return out


def _solver_sources() -> dict[str, str]:
    return {str(p.relative_to(SOLVER.parent)): p.read_text() for p in sorted(SOLVER.rglob("*.py"))}


def test_every_solver_kernel_groups_its_arguments_and_writes_only_its_outputs():
    sources = _solver_sources()
    kernels, _ = _parse(sources)
    assert len(kernels) >= 23  # every phase's kernels, the index pass, the list builders, the put-back, the frames
    assert violations(sources) == []


BAD = '''
import warp as wp

@wp.func
def bump(a: wp.array(dtype=float), i: int):
    wp.atomic_add(a, i, 1.0)

@wp.func
def passes_on(b: wp.array(dtype=float), i: int):
    bump(b, i)

@wp.kernel
def k(
    # Model:
    m: wp.array(dtype=float),
    # State in:
    x: wp.array(dtype=float),
    # Data in:
    d: wp.array(dtype=float),
    loose: int,
    # Out:
    y: wp.array(dtype=float),
):
    i = wp.tid()
    m[i] = 1.0
    passes_on(x, i)
    y[i] = d[i]
'''


def test_the_check_finds_a_direct_write_a_write_through_two_funcs_and_an_ungrouped_argument():
    found = violations({"bad.py": BAD.replace("    loose: int,\n", "")})
    assert found == ["bad.py:k: m is listed under '# Model:' but written", "bad.py:k: x is listed under '# State in:' but written"]
    ungrouped = BAD.replace("    # Model:\n", "")
    assert "bad.py:k: argument m is in no group" in violations({"bad.py": ungrouped})
