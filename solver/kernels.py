"""SPH smoothing kernel: the cubic spline with support radius h (SPlisHSPlasH convention, h = 4r).

``W(r) = σ (6q³ − 6q² + 1)`` for q = |r|/h ≤ ½, ``σ 2(1 − q)³`` for ½ < q ≤ 1, 0 beyond, with
σ = 8/(π h³) in 3D. The Warp functions are generated per precision; `reference_*` are NumPy
float64 versions used by tests and by the set-up code (boundary volumes, mass calibration).
"""


import functools
import math

import numpy as np
import warp as wp

CUBIC, WENDLAND = "cubic_spline", "wendland_c2"  # `physics.kernel`


def sigma(h: float, kernel: str = CUBIC) -> float:
    return 8.0 / (math.pi * h**3) if kernel == CUBIC else 21.0 / (2.0 * math.pi * h**3)


def reference_w(r: np.ndarray, h: float, kernel: str = CUBIC) -> np.ndarray:
    q = np.asarray(r, dtype=np.float64) / h
    if kernel == WENDLAND:  # Wendland's C2 in 3D: σ (1 − q)⁴ (1 + 4q), σ = 21/(2π h³)
        f = np.clip(1.0 - q, 0.0, None)
        return sigma(h, kernel) * f**4 * (1.0 + 4.0 * q)
    out = np.where(q <= 0.5, 6.0 * q**3 - 6.0 * q**2 + 1.0, 2.0 * np.clip(1.0 - q, 0.0, None) ** 3)
    return sigma(h) * np.where(q <= 1.0, out, 0.0)


def reference_grad_w(x: np.ndarray, h: float, kernel: str = CUBIC) -> np.ndarray:
    """∇W at offsets x (…, 3)."""
    x = np.asarray(x, dtype=np.float64)
    r = np.linalg.norm(x, axis=-1)
    q = r / h
    if kernel == WENDLAND:  # ∇W = x σ/h² · (−20 (1 − q)³)
        return (sigma(h, kernel) / h**2 * -20.0 * np.clip(1.0 - q, 0.0, None) ** 3)[..., None] * x
    dw_dq = np.where(q <= 0.5, 18.0 * q**2 - 12.0 * q, -6.0 * np.clip(1.0 - q, 0.0, None) ** 2)
    dw_dq = np.where((q <= 1.0) & (r > 1e-12), dw_dq, 0.0)
    safe_r = np.where(r > 1e-12, r, 1.0)
    return (sigma(h) * dw_dq / (h * safe_r))[..., None] * x


_CACHE: dict = {}


@functools.cache
def reciprocal_sqrt(dtype):
    """1/√x as one special-function instruction on the GPU (Warp has no rsqrt; nvcc does not fuse 1/sqrt(x))."""
    gpu = "rsqrtf(x)" if dtype == wp.float32 else "rsqrt(x)"
    cpu = "1.0f / sqrtf(x)" if dtype == wp.float32 else "1.0 / sqrt(x)"

    @wp.func_native(f"#if defined(__CUDA_ARCH__)\nreturn {gpu};\n#else\nreturn {cpu};\n#endif\n")
    def inv_sqrt(x: dtype) -> dtype: ...

    return inv_sqrt


def make_kernel_funcs(dtype, kernel: str = CUBIC):
    """Warp functions `W(r, h)` and `grad_W(x, r, h)` for one scalar type (float32 or float64) and `physics.kernel`."""
    if kernel == WENDLAND:
        return _wendland_funcs(dtype)
    if dtype in _CACHE:
        return _CACHE[dtype]
    vec3 = wp.types.vector(3, dtype)
    inv_pi8 = dtype(8.0 / math.pi)

    @wp.func
    def kernel_w(r: dtype, h: dtype):
        q = r / h
        s = inv_pi8 / (h * h * h)
        w = dtype(0.0)
        if q <= dtype(0.5):
            w = s * (dtype(6.0) * q * q * q - dtype(6.0) * q * q + dtype(1.0))
        elif q <= dtype(1.0):
            f = dtype(1.0) - q
            w = s * dtype(2.0) * f * f * f
        return w

    inv_sqrt = reciprocal_sqrt(dtype)

    @wp.func
    def kernel_grad_w(x: vec3, r: dtype, h: dtype):
        # ∇W = x · σ/h² · w'(q)/q, w'(q)/q = 18q − 12 (q ≤ ½) or −6(1 − q)² h/|x| (zero beyond the support; at the
        # origin x = 0 makes it zero). |x| and 1/|x| come from one reciprocal square root of |x|², so `r` is not read
        # (the callers' |x| becomes dead code), and both sides are computed and selected: no branch in the pair loop
        inv_h = dtype(1.0) / h
        c = inv_pi8 * inv_h * inv_h * inv_h * inv_h * inv_h  # σ/h²; this and the products below are the loop's invariants
        c18, c12, c6h = c * dtype(18.0), c * dtype(12.0), c * dtype(-6.0) * h
        r2 = wp.max(wp.dot(x, x), dtype(1.0e-30))
        inv_r = inv_sqrt(r2)
        q = r2 * inv_r * inv_h
        f = wp.max(dtype(1.0) - q, dtype(0.0))
        g = wp.where(q <= dtype(0.5), c18 * q - c12, c6h * f * f * inv_r)
        return x * g

    _CACHE[dtype] = (kernel_w, kernel_grad_w)
    return _CACHE[dtype]


def _wendland_funcs(dtype):
    """Wendland's C2 kernel (Wendland 1995; Dehnen & Aly 2012 for SPH: free of the pairing instability at any number
    of neighbours): W = σ (1 − q)⁴ (1 + 4q), ∇W = x σ/h² · (−20 (1 − q)³), σ = 21/(2π h³), zero beyond q = 1."""
    key = (dtype, WENDLAND)
    if key in _CACHE:
        return _CACHE[key]
    vec3 = wp.types.vector(3, dtype)
    c21 = dtype(21.0 / (2.0 * math.pi))

    @wp.func
    def kernel_w(r: dtype, h: dtype):
        q = r / h
        f = wp.max(dtype(1.0) - q, dtype(0.0))
        return c21 / (h * h * h) * f * f * f * f * (dtype(1.0) + dtype(4.0) * q)

    @wp.func
    def kernel_grad_w(x: vec3, r: dtype, h: dtype):
        inv_h = dtype(1.0) / h
        q = wp.sqrt(wp.dot(x, x)) * inv_h
        f = wp.max(dtype(1.0) - q, dtype(0.0))
        return x * (c21 * inv_h * inv_h * inv_h * inv_h * inv_h * dtype(-20.0) * f * f * f)

    _CACHE[key] = (kernel_w, kernel_grad_w)
    return _CACHE[key]


# ---------------------------------------------------------------- lookup tables (Numerics.kernel_eval)
TABLE_SAMPLES = 1000


def reference_tables(n: int = TABLE_SAMPLES) -> np.ndarray:
    """The h-independent tables, float64, (2n,): w(q) at q_k = k/(n−1), then g(q) = w'(q)/q.

    ``W(r) = σ(h) w(r/h)`` and ``∇W(x) = x σ(h)/h² g(|x|/h)`` (σ = 8/(π h³)), so one table serves
    every scene. g is finite at 0 (−12): the table needs no special case there, and ∇W(0) = 0·g = 0.
    """
    q = np.arange(n, dtype=np.float64) / (n - 1)
    w = np.where(q <= 0.5, 6.0 * q**3 - 6.0 * q**2 + 1.0, 2.0 * (1.0 - q) ** 3)
    safe = np.where(q > 0, q, 1.0)
    g = np.where(q <= 0.5, 18.0 * q - 12.0, -6.0 * (1.0 - q) ** 2 / safe)
    return np.concatenate([w, g])


def table_error_bound(n: int = TABLE_SAMPLES) -> float:
    """Bound of the linear-interpolation error relative to each table's largest value.

    |f − f_lin| ≤ max|f''| Δ²/8, Δ = 1/(n−1). w: max|w''| = 12 (at q = 0), max|w| = 1; g = w'/q:
    g'' = 0 on [0, ½], −12/q³ on (½, 1], so max|g''| = 96 (at q = ½⁺), max|g| = 12; w and g are C¹
    at q = ½ (no kink). Both give ≈ 1e-6 (n = 1000): ~10× the fp32 rounding of one evaluation.
    Measured (fp64, 20 000 radii): 1.5e-6 of max W, 3.0e-6 of max |∇W| (∇W = x·g: relative to its own max).
    """
    d = 1.0 / (n - 1)
    return max(12.0 * d * d / 8.0 / 1.0, 96.0 * d * d / 8.0 / 12.0)


_NATIVE_CACHE: dict = {}


def _const_table_funcs(dtype):
    """`table_const`: the table as a CUDA ``__constant__`` array (``static const`` on the CPU).

    Warp has no constant-memory API. What it offers and what each compiles to (checked by generating
    the CUDA source and compiling it to PTX with NVRTC for sm_90 on a machine without a GPU:
    ``wp.compile_aot_module(kernel.module, arch=90, module_dir=..., use_ptx=True)``, then reading the
    ``.cu`` and ``.ptx``; and the CPU ``.cpp`` under ``~/.cache/warp/<version>/``):

    - a ``wp.constant`` vector of 1000 values (or a ``wp.static`` array literal) is emitted as a
      *local* ``const wp::vec_t<1000, float>`` initialised in the kernel body: PTX
      ``.local .b8 __local_depot[4000…16000]`` and 1000–2000 ``st.local`` per thread before any work,
      each lookup an ``ld.local``. That is per-thread stack memory, the opposite of constant memory.
    - a ``wp.func_native`` snippet holding ``static const float T[1000] = {…}`` becomes a ``.global``
      array read with ``ld.global.nc`` (the read-only data cache), i.e. a global table again.
    - what this function does: a native snippet that closes its own function and declares the table
      at namespace scope, ``__constant__`` under ``__CUDA_ARCH__`` (``static const`` on the CPU), so the
      PTX has ``.const .align 4 .b8 SPH_TAB_F32[8000] = {…}`` and every lookup is ``ld.const.f32``:
      real constant memory (cached, broadcast when a warp reads one address, serialised when the
      addresses differ, as they do here: each thread looks up its own distance). Checked on the
      solver's own kernels: every DFSPH kernel of a ``table_const`` build compiles for sm_90 and its
      PTX reads the table with ``ld.const`` (6–32 sites a kernel) and has no ``ld.local``.
    """
    if dtype in _NATIVE_CACHE:
        return _NATIVE_CACHE[dtype]
    ctype, name = ("float", "SPH_TAB_F32") if dtype == wp.float32 else ("double", "SPH_TAB_F64")
    vals = ", ".join(repr(float(v)) for v in reference_tables())
    decl = (
        "return 0;\n}\n#if defined(__CUDA_ARCH__)\n__constant__\n#else\nstatic const\n#endif\n"
        f"{ctype} {name}[{2 * TABLE_SAMPLES}] = {{{vals}}};\n"
        f"static inline CUDA_CALLABLE int {name.lower()}_tail() {{\nreturn 0;"
    )

    @wp.func_native(decl)
    def declare_table() -> int: ...

    @wp.func_native(f"return {name}[k];")
    def table_at(k: int) -> dtype: ...

    _NATIVE_CACHE[dtype] = (declare_table, table_at)
    return _NATIVE_CACHE[dtype]


_EVAL_CACHE: dict = {}


def make_kernel_eval(dtype, mode: str = "direct", kernel: str = CUBIC):
    """`W(r, h, tab)` and `grad_W(x, r, h, tab)` for a Numerics.kernel_eval mode.

    ``tab`` is the global-memory table (`reference_tables` in the precision, a length-1 dummy unless
    mode is ``table``). ``table``/``table_const`` interpolate linearly between the 1000 samples.
    """
    key = (dtype, mode, kernel)
    if key in _EVAL_CACHE:
        return _EVAL_CACHE[key]
    if kernel != CUBIC and mode != "direct":
        raise ValueError(f"kernel_eval {mode!r} tabulates the cubic spline only")
    if mode == "direct":
        W0, G0 = make_kernel_funcs(dtype, kernel)
        vec3 = wp.types.vector(3, dtype)

        @wp.func
        def kernel_w(r: dtype, h: dtype, tab: wp.array(dtype=dtype)):
            return W0(r, h)

        @wp.func
        def kernel_grad_w(x: vec3, r: dtype, h: dtype, tab: wp.array(dtype=dtype)):
            return G0(x, r, h)

        _EVAL_CACHE[key] = (kernel_w, kernel_grad_w)
        return _EVAL_CACHE[key]
    if mode not in ("table", "table_const"):
        raise ValueError(f"unknown kernel_eval {mode!r}")
    vec3 = wp.types.vector(3, dtype)
    inv_pi8 = dtype(8.0 / 3.141592653589793)
    last = TABLE_SAMPLES - 1
    scale = dtype(float(last))
    if mode == "table":

        @wp.func
        def lookup(k: int, tab: wp.array(dtype=dtype)):
            return tab[k]
    else:
        declare_table, table_at = _const_table_funcs(dtype)

        @wp.func
        def lookup(k: int, tab: wp.array(dtype=dtype)):
            return table_at(k + declare_table())

    @wp.func
    def kernel_w(r: dtype, h: dtype, tab: wp.array(dtype=dtype)):
        u = r / h * scale
        w = dtype(0.0)
        if u < scale:
            k = int(u)
            f = u - dtype(float(k))
            w = (lookup(k, tab) * (dtype(1.0) - f) + lookup(k + 1, tab) * f) * (inv_pi8 / (h * h * h))
        return w

    @wp.func
    def kernel_grad_w(x: vec3, r: dtype, h: dtype, tab: wp.array(dtype=dtype)):
        u = r / h * scale
        g = dtype(0.0)
        if r > dtype(1.0e-9) and u < scale:
            k = int(u)
            f = u - dtype(float(k))
            g = (lookup(TABLE_SAMPLES + k, tab) * (dtype(1.0) - f) + lookup(TABLE_SAMPLES + k + 1, tab) * f) * (
                inv_pi8 / (h * h * h * h * h))
        return x * g

    _EVAL_CACHE[key] = (kernel_w, kernel_grad_w)
    return _EVAL_CACHE[key]
