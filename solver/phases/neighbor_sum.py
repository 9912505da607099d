"""The one neighbour loop: a sum of a pair term over the fluid (resp. boundary) neighbours of particle i.

``acc = term(acc, ctx, i, j, x_j, d)`` for every fluid neighbour j (``d = x_i − x_j``, |d| < h), and
``acc = term(acc, ctx, i, b, d)`` for every boundary neighbour b, in the storage's order (stored lists, or the
27 cells on the fly through the permutation between sorts: `neighbors.make_nb_funcs`). ``acc`` is whatever the
term sums (a scalar, a vector, a struct of several), ``ctx`` a struct of what the term reads; both are generic,
so a new term is a `wp.func` and a struct, and the loop stays written once. ``skip(ctx, i, j)`` may drop a pair
before x_j is loaded (the pressure apply's zero-pressure pairs).
"""

from typing import Any

import warp as wp

from .basis import Basis

_FLUID: dict = {}
_BOUNDARY: dict = {}


@wp.func
def keep_every_pair(ctx: Any, i: int, j: int):
    return True


def fluid_sum(b: Basis, term, skip=None):
    """The sum of `term` over i's fluid neighbours: ``acc = sum(i, p_i, cell_i, nb, x, ctx, acc)``."""
    key = (id(b), term, skip)
    if key in _FLUID:
        return _FLUID[key]
    NR, fluid_range, fluid_index, fluid_ok, load, pos = b.NR, b.fluid_range, b.fluid_index, b.fluid_ok, b.load, b.pos
    keep = keep_every_pair if skip is None else skip
    dropping = skip is not None

    @wp.func
    def over_fluid(i: int, p: Any, ci: wp.vec3i, nb: Any, x: Any, ctx: Any, acc0: Any):
        acc = acc0
        for c in range(NR):
            rg = fluid_range(nb, i, ci, c)
            for k in range(rg[0], rg[1]):
                j = fluid_index(nb, i, k)
                if wp.static(dropping):
                    if not keep(ctx, i, j):
                        continue
                xj = load(x, j)
                d = p - pos(xj)
                if fluid_ok(nb, i, j, wp.dot(d, d)):
                    acc = term(acc, ctx, i, j, xj, d)
        return acc

    unroll = b.list_unroll if (skip is None and NR == 1) else 1
    if unroll == 2:
        over_fluid = _fluid_sum_by_two(b, term)
    if b.masked_walk:
        over_fluid = _fluid_sum_masked(b, term, skip)
    _FLUID[key] = over_fluid
    return over_fluid


# Stored lists (`CodeGen.list_unroll = 2`): two neighbours a step, both index and position loads issued before the
# first term, so that their latencies overlap instead of following one another (the list's order is kept).


def _fluid_sum_by_two(b: Basis, term):
    fluid_range, fluid_index, load, pos = b.fluid_range, b.fluid_index, b.load, b.pos

    @wp.func
    def over_fluid_by_two(i: int, p: Any, ci: wp.vec3i, nb: Any, x: Any, ctx: Any, acc0: Any):
        acc = acc0
        rg = fluid_range(nb, i, ci, 0)
        k = rg[0]
        while k + 1 < rg[1]:
            j0 = fluid_index(nb, i, k)
            j1 = fluid_index(nb, i, k + 1)
            x0 = load(x, j0)
            x1 = load(x, j1)
            acc = term(acc, ctx, i, j0, x0, p - pos(x0))
            acc = term(acc, ctx, i, j1, x1, p - pos(x1))
            k += 2
        if k < rg[1]:
            j = fluid_index(nb, i, k)
            xj = load(x, j)
            acc = term(acc, ctx, i, j, xj, p - pos(xj))
        return acc

    return over_fluid_by_two


# The cell walk (`neighbor_storage = cells`, no permutation) in two phases per run of at most MASK_BITS candidates: the
# candidates' distance tests set bits of a 64-bit mask, then the term runs once per set bit. The pair term, the costly
# part, then runs about as often as a list's entries, instead of at every candidate where any thread of the warp has a
# neighbour; the candidates come in the same order, so the sums are the one-phase walk's bit for bit.
MASK_BITS = 64
ONE_BIT = wp.uint64(1)


@wp.func
def lowest_bit(m: wp.uint64):
    """The index of the lowest set bit of a non-zero mask."""
    return wp.bit_count((m & (~m + ONE_BIT)) - ONE_BIT)


def _fluid_sum_masked(b: Basis, term, skip):
    NR, fluid_range, load, pos = b.NR, b.fluid_range, b.load, b.pos
    keep = keep_every_pair if skip is None else skip
    dropping = skip is not None
    one = wp.uint64(1)

    @wp.func
    def over_fluid_masked(i: int, p: Any, ci: wp.vec3i, nb: Any, x: Any, ctx: Any, acc0: Any):
        acc = acc0
        for c in range(NR):
            rg = fluid_range(nb, i, ci, c)
            k0 = rg[0]
            while k0 < rg[1]:
                k1 = wp.min(k0 + MASK_BITS, rg[1])
                m = wp.uint64(0)
                for k in range(k0, k1):
                    d = p - pos(load(x, k))
                    if wp.dot(d, d) < nb.h2 and k != i:
                        m = m | (one << wp.uint64(k - k0))
                while m != wp.uint64(0):
                    j = k0 + lowest_bit(m)
                    m = m & (m - one)  # that bit cleared
                    if wp.static(dropping):
                        if not keep(ctx, i, j):
                            continue
                    xj = load(x, j)
                    acc = term(acc, ctx, i, j, xj, p - pos(xj))
                k0 = k1
        return acc

    return over_fluid_masked


def boundary_sum(b: Basis, term):
    """The sum of `term` over i's boundary neighbours: ``acc = sum(i, p_i, cell_i, nb, bx, ctx, acc)``."""
    key = (id(b), term)
    if key in _BOUNDARY:
        return _BOUNDARY[key]
    NRB, boundary_range, boundary_index, boundary_ok, at_vec3 = b.NRB, b.boundary_range, b.boundary_index, b.boundary_ok, b.at_vec3
    boundary_near = b.boundary_near

    @wp.func
    def over_boundary(i: int, p: Any, ci: wp.vec3i, nb: Any, bx: Any, ctx: Any, acc0: Any):
        acc = acc0
        if not boundary_near(nb, ci):  # (walking the boundary cells: none within reach)
            return acc
        for c in range(NRB):
            rg = boundary_range(nb, i, ci, c)
            for k in range(rg[0], rg[1]):
                bi = boundary_index(nb, i, k)
                d = p - at_vec3(bx, bi)
                if boundary_ok(nb, wp.dot(d, d)):
                    acc = term(acc, ctx, i, bi, d)
        return acc

    if b.masked_boundary_walk:
        over_boundary = _boundary_sum_masked(b, term)
    _BOUNDARY[key] = over_boundary
    return over_boundary


def _boundary_sum_masked(b: Basis, term):
    NRB, boundary_range, at_vec3, boundary_near = b.NRB, b.boundary_range, b.at_vec3, b.boundary_near
    one = wp.uint64(1)

    @wp.func
    def over_boundary_masked(i: int, p: Any, ci: wp.vec3i, nb: Any, bx: Any, ctx: Any, acc0: Any):
        acc = acc0
        if not boundary_near(nb, ci):
            return acc
        for c in range(NRB):
            rg = boundary_range(nb, i, ci, c)
            k0 = rg[0]
            while k0 < rg[1]:
                k1 = wp.min(k0 + MASK_BITS, rg[1])
                m = wp.uint64(0)
                for k in range(k0, k1):
                    d = p - at_vec3(bx, k)
                    if wp.dot(d, d) < nb.h2:
                        m = m | (one << wp.uint64(k - k0))
                while m != wp.uint64(0):
                    bi = k0 + lowest_bit(m)
                    m = m & (m - one)
                    acc = term(acc, ctx, i, bi, p - at_vec3(bx, bi))
                k0 = k1
        return acc

    return over_boundary_masked


_MAPS: dict = {}


def map_sum(b: Basis, term, n_maps: int):
    """The sum of `term` over i's volume maps (solver/volume_maps.py): ``acc = sum(i, p_i, bx, bpsi, cap, ctx, acc)``, each
    map one virtual boundary particle in the tail of the boundary arrays (``len(bx) − n_maps·cap + s·cap + i``), skipped
    where it carries no volume (the particle out of the map's reach)."""
    key = (id(b), term, n_maps)
    if key in _MAPS:
        return _MAPS[key]
    zero = b.zero

    @wp.func
    def over_maps(i: int, p: Any, bx: Any, bpsi: Any, cap: int, ctx: Any, acc0: Any):
        acc = acc0
        base = bx.shape[0] - n_maps * cap
        for s in range(n_maps):
            bi = base + s * cap + i
            if bpsi[bi] > zero:
                acc = term(acc, ctx, i, bi, p - bx[bi])
        return acc

    _MAPS[key] = over_maps
    return over_maps
