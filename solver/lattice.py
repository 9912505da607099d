"""A fluid block's lattice kept as its axes (`LatticeBlock`) and built into particles on the device, so that the set-up
holds no per-particle array on the host (issue 29: a billion particles set up on a 128 GiB host).

A box block in a box tank with no solid (the dam breaks, the tanks at rest) is separable: `scene_setup.carve`
keeps a lattice point when it lies inside the tank at least `gap` from every face, which is a condition on each
coordinate alone, and `lattice_points` orders the points x slowest, z fastest. So the carved block is the product of
the kept coordinates of each axis, computed on the host with the very float64 expressions of the host path (a few
thousand values), and the device fills `x[i] = (ax[i // (ny·nz)], ay[i // nz % ny], az[i % nz])` from them, each
rounded to the arrays' precision as the host path's upload rounds it: the same particles, order and bits
(tests/test_lattice.py). `np.asarray(block)` builds the host lattice, for a caller that asks for one.
"""


import math
from dataclasses import dataclass
from functools import cache

import numpy as np
import warp as wp


@dataclass(frozen=True)
class LatticeBlock:
    axes: tuple[np.ndarray, np.ndarray, np.ndarray]  # the kept coordinates of each axis [m], float64, ascending
    velocity: tuple[float, float, float] | None = None  # the block's initial velocity [m/s]; None: at rest

    def __len__(self) -> int:
        return math.prod(len(a) for a in self.axes)

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self), 3)

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        """The host lattice (n, 3), as `lattice_points` and the carve give it."""
        X, Y, Z = np.meshgrid(*self.axes, indexing="ij")
        out = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
        return out if dtype is None else out.astype(dtype)

    def host_velocity(self) -> np.ndarray | None:
        """The (n, 3) initial velocities on the host, or None at rest (as `scene_setup.initial_velocity` gives them)."""
        if self.velocity is None:
            return None
        return np.tile(np.asarray(self.velocity, dtype=np.float64), (len(self), 1))

    def fill(self, x: wp.array, v: wp.array, pid: wp.array, w: float) -> None:
        """Positions (`w` in x.w of a vec4 layout), velocities and ids of every slot of `x` (`x.shape[0]` ≥ len(self):
        the slots past the lattice, an emitter's reserve, get zeros and their own index as id)."""
        vec = x.dtype
        width, dtype = vec._length_, vec._wp_scalar_type_
        ax, ay, az = (wp.array(a.astype(wp.dtype_to_numpy(dtype)), dtype=dtype, device=x.device) for a in self.axes)
        u = (0.0, 0.0, 0.0) if self.velocity is None else self.velocity
        kernel = fill_kernel(dtype, width)
        wp.launch(kernel, x.shape[0], inputs=[ax, ay, az, len(self), len(self.axes[1]), len(self.axes[2]), dtype(w),
                                              vec(*u, *([0.0] * (width - 3))), x, v, pid], device=x.device)


@cache
def fill_kernel(dtype, width: int):
    vec = wp.types.vector(width, dtype)
    zero = dtype(0.0)

    @wp.kernel(module="unique", enable_backward=False)
    def fill_lattice(
        # In:
        ax: wp.array(dtype=dtype),
        ay: wp.array(dtype=dtype),
        az: wp.array(dtype=dtype),
        n: int,
        ny: int,
        nz: int,
        w: dtype,
        velocity: vec,
        # Out:
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        pid: wp.array(dtype=wp.int32),
    ):
        i = wp.tid()
        p = vec()
        u = vec()
        if i < n:
            iz = i % nz
            t = i // nz
            if wp.static(width == 4):
                p = vec(ax[t // ny], ay[t % ny], az[iz], w)
            else:
                p = vec(ax[t // ny], ay[t % ny], az[iz])
            u = velocity
        elif wp.static(width == 4):
            p = vec(zero, zero, zero, w)
        x[i] = p
        v[i] = u
        pid[i] = i

    return fill_lattice
