"""The cubic spline and Wendland's C2: normalised, and the gradient is the derivative of W (reference and Warp versions)."""

import numpy as np
import pytest
import warp as wp

from solver.kernels import CUBIC, WENDLAND, make_kernel_funcs, reference_grad_w, reference_w

H = 0.1
KERNELS = pytest.mark.parametrize("kernel", [CUBIC, WENDLAND])


@KERNELS
def test_integral_of_w_is_one(kernel):
    n = 81
    s = np.linspace(-H, H, n)
    dx = s[1] - s[0]
    X, Y, Z = np.meshgrid(s, s, s, indexing="ij")
    r = np.sqrt(X**2 + Y**2 + Z**2)
    assert abs(reference_w(r, H, kernel).sum() * dx**3 - 1.0) < 2e-3


@KERNELS
def test_w_vanishes_outside_support_and_is_positive_inside(kernel):
    r = np.linspace(0, 1.5 * H, 400)
    w = reference_w(r, H, kernel)
    assert np.all(w[r >= H] == 0) and np.all(w[r < 0.999 * H] > 0)


@KERNELS
def test_gradient_matches_finite_differences(kernel):
    rng = np.random.default_rng(1)
    x = rng.uniform(-H, H, (200, 3))
    eps = 1e-7
    fd = np.stack([(reference_w(np.linalg.norm(x + eps * e, axis=1), H, kernel)
                    - reference_w(np.linalg.norm(x - eps * e, axis=1), H, kernel)) / (2 * eps) for e in np.eye(3)], axis=1)
    g = reference_grad_w(x, H, kernel)
    assert np.allclose(g, fd, rtol=1e-4, atol=1e-3 * np.abs(g).max())
    # odd: ∇W(−x) = −∇W(x)
    assert np.allclose(reference_grad_w(-x, H, kernel), -g)


@KERNELS
@pytest.mark.parametrize("dtype", [wp.float32, wp.float64])
def test_warp_kernel_equals_reference(dtype, kernel):
    W, gradW = make_kernel_funcs(dtype, kernel)
    vec3 = wp.types.vector(3, dtype)

    @wp.kernel(module="unique")
    def evaluate(x: wp.array(dtype=vec3), h: dtype, w: wp.array(dtype=dtype), g: wp.array(dtype=vec3)):
        i = wp.tid()
        r = wp.length(x[i])
        w[i] = W(r, h)
        g[i] = gradW(x[i], r, h)

    rng = np.random.default_rng(2)
    pts = rng.uniform(-1.2 * H, 1.2 * H, (500, 3))
    x = wp.array(pts, dtype=vec3, device="cpu")
    w = wp.zeros(500, dtype=dtype, device="cpu")
    g = wp.zeros(500, dtype=vec3, device="cpu")
    wp.launch(evaluate, 500, inputs=[x, dtype(H)], outputs=[w, g], device="cpu")
    tol = 1e-5 if dtype == wp.float32 else 1e-12
    ref_w = reference_w(np.linalg.norm(pts, axis=1), H, kernel)
    assert np.allclose(w.numpy(), ref_w, rtol=tol, atol=tol * ref_w.max())
    ref_g = reference_grad_w(pts, H, kernel)
    assert np.allclose(g.numpy(), ref_g, rtol=tol, atol=tol * np.abs(ref_g).max())
