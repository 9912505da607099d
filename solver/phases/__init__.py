"""The kernels of one DFSPH step, one module per phase (docs/solver.md, "The kernel layer").

Every kernel is made by a function of a `basis.KernelSpec` (precision, compile-time switches, scene features),
cached on it, so a feature set compiles once and a scene pays nothing for what it lacks:

- `density`: ρ and α/ρ of every particle (and the divergence warm start's mask, fused);
- `pressure`: the two pressure solves (warm start, source and error, pressure apply, the stop test, the store);
- `forces`: gravity, XSPH viscosity and the hydrostatic boundary push;
- `motion`: the position update;
- `sort`: the gather of the travelling arrays along the index pass's permutation;
- `report`: the step's statistics and the pressure read-out.

Every neighbour loop goes through `neighbor_sum` (one helper for the fluid neighbours, one for the boundary's),
over either storage. Kernel arguments come in groups, marked as in mujoco_warp: ``# Model:`` (built once),
``# State in:`` (what a checkpoint saves, read), ``# Data in:`` (the step's scratch, read), ``# In:`` (this
launch's scalars) and ``# Out:`` (everything the kernel writes, read too when it updates in place);
tests/test_kernel_groups.py checks that no kernel writes to an argument outside ``# Out:``.
"""
