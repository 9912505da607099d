"""The math expressions of animation fields: tinyexpr's grammar (what SPlisHSPlasH reads them with), parsed without
`eval` into a Python `ast` tree that only a whitelist of nodes, names and functions may appear in, and written out as
Warp source (`warp_source`) or evaluated with numpy (`evaluate`, for checks).

    expr   = term {("+" | "-") term}
    term   = factor {("*" | "/" | "%") factor}
    factor = unary {("^" | "**") unary}          left to right, as tinyexpr: 2^3^2 = 64
    unary  = {"+" | "-"} base                    the sign binds tighter than ^, as tinyexpr: -2^2 = 4
    base   = number | variable | constant ["(" ")"] | function "(" expr {"," expr} ")" | "(" expr ")"

docs/scenes.md ("Animation fields") lists the variables and functions.
"""

from __future__ import annotations

import ast
import math
import re

import numpy as np

# the variables SPlisHSPlasH defines (AnimationField::step): the step's start time and size, the particle's position
# and velocity after the step's integration, and the animated quantity's current value
VARIABLES = ("t", "dt", "x", "y", "z", "vx", "vy", "vz", "valuex", "valuey", "valuez")
# tinyexpr's functions as SPlisHSPlasH builds it (log is log10; ceil and floor are left out there): (arity, warp, numpy)
FUNCTIONS = {
    "abs": (1, "wp.abs", np.abs), "acos": (1, "wp.acos", np.arccos), "asin": (1, "wp.asin", np.arcsin),
    "atan": (1, "wp.atan", np.arctan), "atan2": (2, "wp.atan2", np.arctan2), "cos": (1, "wp.cos", np.cos),
    "cosh": (1, "wp.cosh", np.cosh), "exp": (1, "wp.exp", np.exp), "ln": (1, "wp.log", np.log),
    "log": (1, "wp.log10", np.log10), "log10": (1, "wp.log10", np.log10), "pow": (2, "wp.pow", np.power),
    "sin": (1, "wp.sin", np.sin), "sinh": (1, "wp.sinh", np.sinh), "sqrt": (1, "wp.sqrt", np.sqrt),
    "tan": (1, "wp.tan", np.tan), "tanh": (1, "wp.tanh", np.tanh),
}
CONSTANTS = {"pi": math.pi, "e": math.e}
# tinyexpr's, not offered here: factorials and binomials of real numbers have no Warp built-in
NOT_OFFERED = ("fac", "ncr", "npr")
MAX_LENGTH = 2000

_TOKEN = re.compile(r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)|(?P<op>\*\*|[-+*/%^(),]))")
_BINOPS = {"+": ast.Add, "-": ast.Sub, "*": ast.Mult, "/": ast.Div, "%": ast.Mod, "^": ast.Pow, "**": ast.Pow}
_SYMBOL = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}


class ExpressionError(ValueError):
    pass


def _tokens(text: str) -> list[tuple[str, str, int]]:
    out, i = [], 0
    while i < len(text):
        if text[i:].strip() == "":
            break
        m = _TOKEN.match(text, i)
        if m is None:
            j = i + len(text[i:]) - len(text[i:].lstrip())
            raise ExpressionError(f"unexpected character {text[j]!r} at position {j + 1}")
        kind = m.lastgroup
        out.append((kind, m.group(kind), m.start(kind)))
        i = m.end()
    out.append(("end", "", len(text)))
    return out


class _Parser:
    def __init__(self, text: str):
        self.toks, self.k = _tokens(text), 0

    def peek(self):
        return self.toks[self.k]

    def take(self):
        tok = self.toks[self.k]
        self.k += 1
        return tok

    def expect(self, op: str):
        kind, val, pos = self.take()
        if (kind, val) != ("op", op):
            raise ExpressionError(f"expected {op!r} at position {pos + 1}, found {val!r}" if val else f"expected {op!r}, found the end")

    def binary(self, ops: tuple[str, ...], operand):
        left = operand()
        while self.peek()[0] == "op" and self.peek()[1] in ops:
            op = self.take()[1]
            left = ast.BinOp(left=left, op=_BINOPS[op](), right=operand())
        return left

    def expr(self):
        return self.binary(("+", "-"), self.term)

    def term(self):
        return self.binary(("*", "/", "%"), self.factor)

    def factor(self):
        return self.binary(("^", "**"), self.unary)

    def unary(self):
        negative = False
        while self.peek()[0] == "op" and self.peek()[1] in ("+", "-"):
            negative ^= self.take()[1] == "-"
        node = self.base()
        return ast.UnaryOp(op=ast.USub(), operand=node) if negative else node

    def base(self):
        kind, val, pos = self.take()
        if kind == "num":
            value = float(val)
            if not math.isfinite(value):
                raise ExpressionError(f"the number {val} is out of range")
            return ast.Constant(value=value)
        if kind == "name":
            if self.peek()[:2] == ("op", "("):
                self.take()
                args = [] if self.peek()[:2] == ("op", ")") else [self.expr()]
                while self.peek()[:2] == ("op", ","):
                    self.take()
                    args.append(self.expr())
                self.expect(")")
                return ast.Call(func=ast.Name(id=val, ctx=ast.Load()), args=args, keywords=[])
            return ast.Name(id=val, ctx=ast.Load())
        if (kind, val) == ("op", "("):
            node = self.expr()
            self.expect(")")
            return node
        raise ExpressionError(f"unexpected {val!r} at position {pos + 1}" if val else "the expression ends too early")


def parse(text: str) -> ast.expr:
    """The expression's tree, checked against the whitelist (`check`); raises ExpressionError saying what is wrong."""
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"longer than {MAX_LENGTH} characters")
    p = _Parser(text)
    if p.peek()[0] == "end":
        raise ExpressionError("empty")
    tree = p.expr()
    kind, val, pos = p.peek()
    if kind != "end":
        raise ExpressionError(f"unexpected {val!r} at position {pos + 1}")
    check(tree)
    return tree


def check(node: ast.AST) -> None:
    """Only numbers, the variables, the constants, + - * / % ^, unary minus and the functions, with their arity."""
    if isinstance(node, ast.Constant):
        if type(node.value) is not float or not math.isfinite(node.value):
            raise ExpressionError(f"not a finite number: {node.value!r}")
    elif isinstance(node, ast.Name):
        if node.id in FUNCTIONS:
            raise ExpressionError(f"{node.id} is a function: {node.id}(…)")
        if node.id not in VARIABLES and node.id not in CONSTANTS:
            why = "is not offered (no Warp built-in)" if node.id in NOT_OFFERED else "is not a variable"
            raise ExpressionError(f"unknown name {node.id!r}: {why}; the variables are {', '.join(VARIABLES)}")
    elif isinstance(node, ast.BinOp):
        if type(node.op) not in (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Mod, ast.Pow):
            raise ExpressionError(f"operator {type(node.op).__name__} is not allowed")
        check(node.left)
        check(node.right)
    elif isinstance(node, ast.UnaryOp):
        if not isinstance(node.op, ast.USub):
            raise ExpressionError(f"operator {type(node.op).__name__} is not allowed")
        check(node.operand)
    elif isinstance(node, ast.Call):
        name = node.func.id if isinstance(node.func, ast.Name) else None
        if name in CONSTANTS and not node.args:
            return
        if name not in FUNCTIONS:
            why = "is not offered (no Warp built-in)" if name in NOT_OFFERED else "is not a function"
            raise ExpressionError(f"unknown function {name!r}: {why}; the functions are {', '.join(FUNCTIONS)}")
        arity = FUNCTIONS[name][0]
        if len(node.args) != arity or node.keywords:
            raise ExpressionError(f"{name} takes {arity} argument{'s' if arity > 1 else ''}, got {len(node.args)}")
        for a in node.args:
            check(a)
    else:
        raise ExpressionError(f"{type(node).__name__} is not allowed")


def warp_source(node: ast.AST) -> str:
    """Warp source of a checked tree, in float64 (tinyexpr evaluates in double); the variables are the func's parameters."""
    if isinstance(node, ast.Constant):
        return f"wp.float64({float(node.value)!r})"
    if isinstance(node, ast.Name):
        return node.id if node.id in VARIABLES else f"wp.float64({CONSTANTS[node.id]!r})"
    if isinstance(node, ast.Call):
        name = node.func.id
        if name in CONSTANTS:
            return f"wp.float64({CONSTANTS[name]!r})"
        return f"{FUNCTIONS[name][1]}({', '.join(warp_source(a) for a in node.args)})"
    if isinstance(node, ast.UnaryOp):
        return f"(-{warp_source(node.operand)})"
    a, b = warp_source(node.left), warp_source(node.right)
    if isinstance(node.op, ast.Pow):
        return f"wp.pow({a}, {b})"
    if isinstance(node.op, ast.Mod):
        return f"wp.mod({a}, {b})"  # C's fmod, as tinyexpr's %
    return f"({a} {_SYMBOL[type(node.op)]} {b})"


def evaluate(node: ast.AST, env: dict) -> np.ndarray:
    """The checked tree's value with numpy in float64, the variables from `env` (arrays or numbers)."""
    if isinstance(node, ast.Constant):
        return np.float64(node.value)
    if isinstance(node, ast.Name):
        return np.asarray(env[node.id], dtype=np.float64) if node.id in VARIABLES else np.float64(CONSTANTS[node.id])
    if isinstance(node, ast.Call):
        if node.func.id in CONSTANTS:
            return np.float64(CONSTANTS[node.func.id])
        return FUNCTIONS[node.func.id][2](*(evaluate(a, env) for a in node.args))
    if isinstance(node, ast.UnaryOp):
        return -evaluate(node.operand, env)
    a, b = evaluate(node.left, env), evaluate(node.right, env)
    with np.errstate(all="ignore"):
        op = type(node.op)
        if op is ast.Pow:
            return np.power(a, b)
        if op is ast.Mod:
            return np.fmod(a, b)
        return {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.divide}[op](a, b)
