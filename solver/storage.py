"""Neighbour storage (`Backend.neighbor_storage`, `Backend.boundary_storage`): chosen once, here.

Each storage says what it allocates and costs per particle, what limits its particle count, how its lists are
built each step, and how to report a list that overflowed; the kernels read it through `neighbors.make_nb_funcs`.
"""

from __future__ import annotations

import warp as wp

from .launch import launch


class NeighborStorage:
    """No stored lists: every pass walks the 27 cells (length-1 placeholders keep the kernels' signature)."""

    fluid_slots = 0
    boundary_slots = 0
    boundary_listed = False  # boundary neighbours stored (own lists or shared), not walked

    def __init__(self, backend):
        self.backend = backend

    def bytes_per_particle(self) -> int:
        return 0

    def index_limit(self, fluid: int) -> str | None:
        return None

    def allocate(self, n: int, device: str) -> None:
        """The list arrays for `n` slots: `nbr` (interleaved: entry k of particle i at k·n + i), `nbr_count`,
        `bnbr`, `bnbr_count` (the boundary's count, also with shared lists)."""
        self.nbr = wp.zeros(1, dtype=wp.int32, device=device)
        self.nbr_count = wp.zeros(1, dtype=wp.int32, device=device)
        self.bnbr = wp.zeros(1, dtype=wp.int32, device=device)
        self.bnbr_count = wp.zeros(1, dtype=wp.int32, device=device)

    def build(self, nk, model, state, nb, overflow, device: str, block_dim: int) -> None:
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

    def bytes_per_particle(self) -> int:
        boundary = {"lists": (self.boundary_slots + 1) * 4, "shared": 4, "cells": 0}[self.mode]
        return (self.fluid_slots + 1) * 4 + boundary

    def index_limit(self, fluid: int) -> str | None:
        # list entry k of particle i sits at k·n + i in one Warp array, whose length (and the kernels' int32 index)
        # must stay below 2^31: a limit on the particle count that no amount of memory lifts
        slots = max(self.fluid_slots, self.boundary_slots)
        if fluid * slots < 2**31:
            return None
        return (f"{fluid:,} fluid particles × {slots} neighbour slots exceed the 2^31 entries one list can index: at most "
                f"{(2**31 - 1) // slots:,} particles with these slots; lower max_fluid_neighbors (the dam break's fullest list "
                f"holds 32) or use neighbor_storage='cells'")

    def allocate(self, n: int, device: str) -> None:
        self.nbr = wp.zeros(n * self.fluid_slots, dtype=wp.int32, device=device)
        self.nbr_count = wp.zeros(n, dtype=wp.int32, device=device)
        self.bnbr = wp.zeros(n * self.boundary_slots if self.boundary_slots else 1, dtype=wp.int32, device=device)
        self.bnbr_count = wp.zeros(n if self.boundary_listed else 1, dtype=wp.int32, device=device)

    def build(self, nk, model, state, nb, overflow, device: str, block_dim: int) -> None:
        n = state.capacity
        launch(nk["build_fluid"], n, device, block_dim,
               x=state.x, n_active=state.n_active, nb=nb, src=state.x, cell_start=state.cell_start, cell_count=state.cell_count,
               exclude_self=1, max_nbr=self.fluid_slots, after=self.nbr_count, shared=0,
               nbr=self.nbr, nbr_count=self.nbr_count, overflow=overflow[0:1])
        if model.has_boundary and self.boundary_listed:
            launch(nk["build_boundary"], n, device, block_dim,
                   x=state.x, n_active=state.n_active, nb=nb, src=model.bx, cell_start=model.b_start, cell_count=model.b_count,
                   exclude_self=0, max_nbr=self.fluid_slots if self.shared else self.boundary_slots,
                   after=self.nbr_count, shared=int(self.shared),
                   nbr=self.nbr if self.shared else self.bnbr, nbr_count=self.bnbr_count, overflow=overflow[1:2])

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
