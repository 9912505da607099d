"""Cell index curves: how a grid cell (cx, cy, cz) maps to the key particles are sorted by.

Only the XYZ (row-major, x fastest) curve exists so far; the neighbour search takes the curve
as a Warp function, so other curves plug in without touching it.
"""

from __future__ import annotations

import warp as wp


@wp.func
def xyz_key(cx: int, cy: int, cz: int, nx: int, ny: int, nz: int):
    return cx + nx * (cy + ny * cz)


def xyz_key_count(nx: int, ny: int, nz: int) -> int:
    return nx * ny * nz


CURVES = {"xyz": (xyz_key, xyz_key_count)}


def get_curve(name: str):
    """(key function, number of keys for a grid) of a curve."""
    try:
        return CURVES[name]
    except KeyError:
        raise ValueError(f"unknown curve {name!r}; known: {', '.join(CURVES)}") from None
