"""The step's statistics: one `wp.struct` written by the step's last kernel and read by the host once a step.

Device-side run counters (`Counters`): named slots of one int32 array that several kernels add to atomically.
"""

# no `from __future__ import annotations`: Warp evaluates the struct's annotations from the closure
import warp as wp


class Counters:
    """Slots of the step's int32 counter array (atomics need a plain array, so the slots are named here)."""

    NONFINITE_X = 0  # a non-finite position seen by the index pass (this step)
    NONFINITE_V = 1  # a non-finite velocity seen by the integration (this step)
    EJECTED = 2  # particles thrown out for exceeding max_speed, so far in the run (a checkpoint carries it)
    RETURNED = 3  # put-backs of fluid out of a solid's declared surface, so far in the run (a checkpoint carries it)
    SIZE = 4


_STRUCTS: dict = {}


def make_stats_struct(n_force: int):
    """`StepStats` with room for `n_force` probed solids' forces and torques (at least one row)."""
    n_force = max(1, n_force)
    if n_force in _STRUCTS:
        return _STRUCTS[n_force]
    forces_t = wp.types.matrix(shape=(n_force, 3), dtype=wp.float64)

    @wp.struct
    class StepStats:
        inside: wp.int32  # fluid particles inside the domain
        nonfinite: wp.int32  # > 0: a non-finite position or velocity
        fluid_overflow: wp.int32  # largest fluid-list count beyond its slots (0: none)
        boundary_overflow: wp.int32  # largest boundary-list count beyond its slots (0: none)
        max_speed: wp.float64  # largest |v| [m/s] after the step
        front_x: wp.float64  # largest x of the fluid [m] (the dam break's surge front)
        density_iterations: wp.int32
        divergence_iterations: wp.int32
        density_error: wp.float64  # mean compression left, fraction of ρ0
        divergence_error: wp.float64  # mean density change rate × Δt left, fraction of ρ0
        viscosity_iterations: wp.int32  # the implicit viscosity's CG (0 without it)
        viscosity_error: wp.float64  # its relative residual ‖b − Av‖/‖b‖ at the end
        ejected: wp.int32  # so far in the run
        returned: wp.int32  # so far in the run
        past_walls: wp.int32  # fluid particles put back inside the container's declared surface this step (solver/containment.py)
        inside_solids: wp.int32  # fluid particles put back out of a solid's declared surface this step
        penetration: wp.float64  # the deepest of them beyond the surface before the put-back [m]
        forces: forces_t  # [N] on each probed solid, row = its force slot
        torques: forces_t  # [N·m] about the origin, on each probed solid

    _STRUCTS[n_force] = StepStats
    return StepStats


class HostStats:
    """Host buffers for the step's stats, each with its numpy view made once: numpy builds a structured view's dtype
    with `ast.literal_eval`, which is not safe beside another thread's `ast` in CPython 3.11 (gh-106905), and the
    server steps in a thread while its requests parse .npy headers."""

    def __init__(self, stats, count: int = 1):
        self.dtype = stats.dtype
        pinned = stats.device.is_cuda
        self.buffers = [wp.empty(stats.shape, dtype=stats.dtype, device="cpu", pinned=pinned) for _ in range(count)]
        self.views = [b.numpy() for b in self.buffers]

    def fits(self, stats, count: int) -> bool:
        return stats.dtype is self.dtype and len(self.buffers) >= count

    def read(self, stats, k: int = 0):
        """Row 0 of `stats` now, copied: the copy into buffer `k` waits for the device."""
        wp.copy(self.buffers[k], stats)
        if stats.device.is_cuda:
            wp.synchronize_stream(wp.get_stream(stats.device))
        return self.views[k][0].copy()
