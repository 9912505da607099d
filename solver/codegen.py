"""How the solver's Warp kernels are compiled: one place for the CUDA code-generation options.

`CODEGEN` is read when a kernel factory runs (and is part of its cache key), so a benchmark can
build the same kernels under other options side by side (`benchmarks/pass_micro.py`). The
defaults are the measured winners on the H100 (benchmarks/NOTES.md).
"""

from dataclasses import dataclass

import warp as wp


@dataclass(frozen=True)
class CodeGen:
    fast_math: bool = True  # approximate division and square root (nvcc --use_fast_math)
    grid_stride: bool = False  # False: one thread per launched index, no grid-stride loop
    max_registers: int = 0  # > 0: __maxnreg__, trading registers for occupancy
    block_dim: int = 128  # threads per block of every particle launch
    # True: the pressure apply skips pairs where both κ/ρ are zero; the test puts the load of κ_j/ρ_j
    # before that of x_j (one more dependent load per neighbour) and measured slower
    apply_skip_zero: bool = False
    # xyz curve: walk the 27 neighbour cells as 9 contiguous rows of three (False: cell by cell)
    row_ranges: bool = True
    # the splishsplash divergence warm start's mask (the sign of Dρ/Dt before the solve) computed by the density/α
    # pass instead of a pass of its own: one pass over the neighbours fewer a step (H100, 1.1 M pinned: 6.10 → 6.06 ms)
    fuse_divergence_mask: bool = True

    def kernel(self, f):
        """`@wp.kernel` with these options, in a module of its own (module options need one)."""
        kw = {}
        if self.max_registers > 0:
            kw["cuda_max_registers"] = self.max_registers
        return wp.kernel(f, module="unique", enable_backward=False, grid_stride=self.grid_stride,
                         module_options={"fast_math": self.fast_math}, **kw)


CODEGEN = CodeGen()


def current() -> CodeGen:
    return CODEGEN


def use(codegen: CodeGen) -> None:
    """Kernels built after this call use `codegen` (those already built keep their options)."""
    global CODEGEN
    CODEGEN = codegen
