"""SPH smoothing kernel: the cubic spline with support radius h (SPlisHSPlasH convention, h = 4r).

``W(r) = σ (6q³ − 6q² + 1)`` for q = |r|/h ≤ ½, ``σ 2(1 − q)³`` for ½ < q ≤ 1, 0 beyond, with
σ = 8/(π h³) in 3D. The Warp functions are generated per precision; `reference_*` are NumPy
float64 versions used by tests and by the set-up code (boundary volumes, mass calibration).
"""


import math

import numpy as np
import warp as wp


def sigma(h: float) -> float:
    return 8.0 / (math.pi * h**3)


def reference_w(r: np.ndarray, h: float) -> np.ndarray:
    q = np.asarray(r, dtype=np.float64) / h
    out = np.where(q <= 0.5, 6.0 * q**3 - 6.0 * q**2 + 1.0, 2.0 * np.clip(1.0 - q, 0.0, None) ** 3)
    return sigma(h) * np.where(q <= 1.0, out, 0.0)


def reference_grad_w(x: np.ndarray, h: float) -> np.ndarray:
    """∇W at offsets x (…, 3)."""
    x = np.asarray(x, dtype=np.float64)
    r = np.linalg.norm(x, axis=-1)
    q = r / h
    dw_dq = np.where(q <= 0.5, 18.0 * q**2 - 12.0 * q, -6.0 * np.clip(1.0 - q, 0.0, None) ** 2)
    dw_dq = np.where((q <= 1.0) & (r > 1e-12), dw_dq, 0.0)
    safe_r = np.where(r > 1e-12, r, 1.0)
    return (sigma(h) * dw_dq / (h * safe_r))[..., None] * x


_CACHE: dict = {}


def make_kernel_funcs(dtype):
    """Warp functions `W(r, h)` and `grad_W(x, r, h)` for one scalar type (float32 or float64)."""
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

    @wp.func
    def kernel_grad_w(x: vec3, r: dtype, h: dtype):
        # ∇W = dW/dq · (1/h) · x/|x|; zero at the origin and outside the support
        q = r / h
        s = inv_pi8 / (h * h * h)
        g = dtype(0.0)
        if r > dtype(1.0e-9) and q <= dtype(1.0):
            if q <= dtype(0.5):
                g = s * (dtype(18.0) * q * q - dtype(12.0) * q)
            else:
                f = dtype(1.0) - q
                g = -s * dtype(6.0) * f * f
            g = g / (h * r)
        return x * g

    _CACHE[dtype] = (kernel_w, kernel_grad_w)
    return _CACHE[dtype]
