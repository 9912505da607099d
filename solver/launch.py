"""Kernel launches by argument name: `launch(kernel, n, x=..., v=...)` instead of 12–16 positional inputs.

The names are the kernel's own parameter names, put in the kernel's order here (a missing or unknown one is an
error at the first launch), so a launch says what it reads and writes and the kernels keep their signatures.
"""

from __future__ import annotations

import warp as wp

_ORDER: dict = {}


def _order(kernel) -> tuple[str, ...]:
    key = id(kernel)
    names = _ORDER.get(key)
    if names is None:
        names = _ORDER[key] = tuple(a.label for a in kernel.adj.args)
    return names


def _ordered(kernel, args: dict) -> list:
    names = _order(kernel)
    if len(args) != len(names) or any(n not in args for n in names):
        missing = [n for n in names if n not in args]
        unknown = [n for n in args if n not in names]
        raise TypeError(f"{kernel.key}: missing {missing}, unknown {unknown}")
    return [args[n] for n in names]


def launch(kernel, dim, device: str, block_dim: int = 256, **args) -> None:
    wp.launch(kernel, dim, inputs=_ordered(kernel, args), device=device, block_dim=block_dim)


def launch_tiled(kernel, dim, device: str, block_dim: int, **args) -> None:
    wp.launch_tiled(kernel, dim=dim, inputs=_ordered(kernel, args), device=device, block_dim=block_dim)


class BuiltOnUse(dict):
    """Kernels by name, each made by its builder at its first lookup: a run builds (and Warp hashes and loads) only
    the kernels it launches."""

    def __init__(self, **builders):
        super().__init__()
        self._builders = builders

    def __missing__(self, name: str):
        kernel = self[name] = self._builders[name]()
        return kernel

    def build_all(self) -> list:
        return [self[name] for name in self._builders]
