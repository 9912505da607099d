"""Neighbour storage (`Backend.neighbor_storage`, `Backend.boundary_storage`): chosen once, here.

Each storage says what it allocates (into `Data`), what limits its particle count, how its lists are built each
step, and how to report a list that overflowed; the kernels read it through `neighbors.make_nb_funcs`.
"""

from __future__ import annotations

import warp as wp

from .launch import launch

# a list is one Warp 2-D array (slot k, particle i): its row stride, n·4 bytes, is an int32 in Warp's array
# descriptor, while the offset k·stride + 4i is computed in 64 bits (warp/native/array.h)
MAX_ROW_BYTES = 2**31 - 1
ENTRY_BYTES = 4
# lists of fewer entries than this reach the kernels as one row, indexed k·n + i in 32 bits (`neighbors.list_entry`)
FLAT_ENTRIES = 2**31


def list_capacity_limit() -> int:
    """The most particles a stored list can index (its row stride must fit an int32)."""
    return MAX_ROW_BYTES // ENTRY_BYTES


class NeighborStorage:
    """No stored lists: every pass walks the 27 cells (1 × 1 placeholders keep the kernels' signature)."""

    fluid_slots = 0
    boundary_slots = 0
    boundary_listed = False  # boundary neighbours stored (own lists or shared), not walked

    def __init__(self, backend):
        self.backend = backend

    def index_limit(self, fluid: int) -> str | None:
        return None

    def flat(self, n: int) -> bool:
        """Whether the kernels read the lists of `n` slots as one row (`neighbors.make_nb_funcs`' `flat`)."""
        return False

    def kernel_view(self, lists, n: int):
        """`lists` as the kernels read them: one row (a view, 1 × slots·n) where `flat(n)`, else itself."""
        return lists.reshape((1, lists.size)) if self.flat(n) else lists

    def allocate(self, n: int, device: str) -> dict:
        """The list arrays for `n` slots: `nbr` (slot k of particle i at [k, i]: consecutive threads read
        consecutive words), `nbr_count`, `bnbr`, `bnbr_count` (the boundary's count, also with shared lists)."""
        return {"nbr": wp.zeros((1, 1), dtype=wp.int32, device=device), "nbr_count": wp.zeros(1, dtype=wp.int32, device=device),
                "bnbr": wp.zeros((1, 1), dtype=wp.int32, device=device), "bnbr_count": wp.zeros(1, dtype=wp.int32, device=device)}

    def build(self, nk, model, state, data, device: str, block_dim: int) -> None:
        """This step's lists over the sorted particles (nothing to build here)."""

    def overflow_message(self, fluid_overflow: int, boundary_overflow: int) -> str | None:
        return None


class StoredLists(NeighborStorage):
    """Interleaved fluid lists; boundary neighbours in lists of their own, after the fluid ones (shared), or walked."""

    def __init__(self, backend):
        super().__init__(backend)
        self.mode = backend.boundary_storage
        self.fluid_slots = backend.max_fluid_neighbors
        self.boundary_listed = self.mode != "cells"
        self.shared = self.mode == "shared"
        self.boundary_slots = backend.max_boundary_neighbors if self.mode == "lists" else 0

    def index_limit(self, fluid: int) -> str | None:
        most = list_capacity_limit()
        if fluid <= most:
            return None
        return (f"{fluid:,} fluid particles exceed the {most:,} one stored neighbour list can index (its row of "
                f"{fluid:,} × {ENTRY_BYTES} bytes must stay below 2^31); use neighbor_storage='cells'")

    def flat(self, n: int) -> bool:
        return max(self.fluid_slots, self.boundary_slots) * n < FLAT_ENTRIES

    def allocate(self, n: int, device: str) -> dict:
        b = self.boundary_slots
        return {"nbr": wp.zeros((self.fluid_slots, n), dtype=wp.int32, device=device),
                "nbr_count": wp.zeros(n, dtype=wp.int32, device=device),
                "bnbr": wp.zeros((b, n) if b else (1, 1), dtype=wp.int32, device=device),
                "bnbr_count": wp.zeros(n if self.boundary_listed else 1, dtype=wp.int32, device=device)}

    def build(self, nk, model, state, data, device: str, block_dim: int) -> None:
        n, d = state.capacity, data
        launch(nk["build_fluid"], n, device, block_dim,
               x=state.x, n_active=state.n_active, nb=d.nb, src=state.x, cell_start=d.cell_start, cell_count=d.cell_count,
               exclude_self=1, max_nbr=self.fluid_slots, after=d.nbr_count, shared=0,
               nbr=d.nbr, nbr_count=d.nbr_count, overflow=d.overflow[0:1])
        if model.has_boundary and self.boundary_listed:
            launch(nk["build_boundary"], n, device, block_dim,
                   x=state.x, n_active=state.n_active, nb=d.nb, src=model.bx, cell_start=model.b_start, cell_count=model.b_count,
                   exclude_self=0, max_nbr=self.fluid_slots if self.shared else self.boundary_slots,
                   after=d.nbr_count, shared=int(self.shared),
                   nbr=d.nbr if self.shared else d.bnbr, nbr_count=d.bnbr_count, overflow=d.overflow[1:2])

    def overflow_message(self, fluid_overflow: int, boundary_overflow: int) -> str | None:
        b = self.backend
        if fluid_overflow > 0:
            return f"{fluid_overflow} fluid neighbours exceed max_fluid_neighbors={b.max_fluid_neighbors}"
        if boundary_overflow > 0 and self.shared:
            return (f"{boundary_overflow} fluid and boundary neighbours together exceed max_fluid_neighbors={b.max_fluid_neighbors} "
                    "(boundary_storage=shared)")
        if boundary_overflow > 0:
            return f"{boundary_overflow} boundary neighbours exceed max_boundary_neighbors={b.max_boundary_neighbors}"
        return None


def storage_for(backend) -> NeighborStorage:
    return StoredLists(backend) if backend.neighbor_storage == "lists" else NeighborStorage(backend)
