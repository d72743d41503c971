"""The point-to-line least squares: closed-form Jacobians, and the soft-L1 solver through
MINPACK minimising the same robust cost as scipy's trf."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from kalicalib.registration import linefit


def _terms(rng, m=50, weight=3.0):
    X, q = rng.normal(size=(m, 2)), rng.normal(size=(m, 2))
    n = rng.normal(size=(m, 2))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return X, q, n, linefit.LineTerms(X, q, n, weight)


def test_the_line_terms_jacobian_matches_finite_differences():
    X, q, n, terms = _terms(np.random.default_rng(4))
    h = np.array([1.0, 0.1, 0.2, -0.05, 0.9, -0.1, 0.02, -0.03])
    u, v, _ = linefit.project(h, X)
    np.testing.assert_allclose(terms.residuals(h), 3.0 * np.sum((np.column_stack([u, v]) - q)
                                                                * n, axis=1), atol=1e-12)
    numeric = np.column_stack([(terms.residuals(h + d) - terms.residuals(h - d)) / 2e-6
                               for d in 1e-6 * np.eye(8)])
    np.testing.assert_allclose(terms.jacobian(h), numeric, atol=1e-6)
    sub = terms.subset(np.arange(50) % 2 == 0)
    np.testing.assert_allclose(sub.residuals(h), terms.residuals(h)[::2])


def test_joined_terms_keep_their_weights_and_the_cache_follows_h():
    rng = np.random.default_rng(5)
    _, _, _, a = _terms(rng, 30, 3.0)
    _, _, _, b = _terms(rng, 20, 0.5)
    h = np.array([1.0, 0.1, 0.2, -0.05, 0.9, -0.1, 0.02, -0.03])
    both = a + b
    np.testing.assert_allclose(both.residuals(h), np.r_[a.residuals(h), b.residuals(h)])
    # the same array changed in place (as a solver may do) is not served from the cache
    first = both.residuals(h).copy()
    h[2] += 0.5
    assert not np.allclose(both.residuals(h), first)
    np.testing.assert_allclose(both.jacobian(h), np.r_[a.jacobian(h), b.jacobian(h)])


def test_soft_l1_fit_reaches_the_minimum_of_scipys_robust_cost():
    # a homography fitted to line terms with a fifth of them gross outliers
    rng = np.random.default_rng(6)
    X, _, n, _ = _terms(rng, 200)
    h_true = np.array([1.0, 0.1, 0.2, -0.05, 0.9, -0.1, 0.02, -0.03])
    u, v, _ = linefit.project(h_true, X)
    q = np.column_stack([u, v]) + 0.01 * rng.normal(size=(200, 2))
    q[:40] += rng.normal(scale=0.5, size=(40, 2))
    terms = linefit.LineTerms(X, q, n, 1.0)
    h0 = h_true + 0.05 * rng.normal(size=8)
    mine = linefit.soft_l1_fit(terms.residuals, terms.jacobian, h0, 0.02)
    trf = least_squares(terms.residuals, h0, jac=terms.jacobian, loss="soft_l1", f_scale=0.02,
                        method="trf", ftol=1e-12, xtol=1e-12).x
    np.testing.assert_allclose(mine, trf, atol=1e-5)
    assert np.abs(mine - h_true).max() < 5e-3  # the outliers do not pull it
    plain = least_squares(terms.residuals, h0, jac=terms.jacobian, method="lm").x
    assert np.abs(plain - h_true).max() > 3 * np.abs(mine - h_true).max()


def test_the_soft_l1_transform_is_the_loss_and_its_slope_the_chain_rule():
    r = np.linspace(-5, 5, 101)
    scale = 0.7
    root, slope = linefit._soft_l1(r, scale)
    z = (r / scale) ** 2
    np.testing.assert_allclose(0.5 * root ** 2, 0.5 * scale ** 2 * 2 * (np.sqrt(1 + z) - 1),
                               atol=1e-12)
    d = 1e-6
    numeric = (linefit._soft_l1(r + d, scale)[0] - linefit._soft_l1(r - d, scale)[0]) / (2 * d)
    np.testing.assert_allclose(slope, numeric, atol=1e-5)
    assert slope[50] == pytest.approx(1.0)  # r = 0


def test_the_compiled_line_fit_is_the_numpy_one():
    """LineTerms.soft_l1_fit (one compiled kernel) minimises exactly what soft_l1_fit over the
    numpy residuals and Jacobian does: the same solution, bit for bit."""
    rng = np.random.default_rng(3)
    X, q, n, terms = _terms(rng)
    h0 = np.array([1.0, 0.1, 0.0, -0.05, 1.0, 0.0, 0.01, -0.02]) + rng.normal(0, 0.01, 8)
    np.testing.assert_array_equal(terms.soft_l1_fit(h0, 0.05, 30),
                                  linefit.soft_l1_fit(terms.residuals, terms.jacobian, h0, 0.05, 30))


def test_kernels_compile_without_a_writable_cache(monkeypatch):
    """Where numba finds no folder to cache in, the kernels are compiled in the process."""
    from kalicalib.registration import compiled as module

    calls = []

    def njit(**options):
        calls.append(options)
        if options.get("cache"):
            raise RuntimeError("cannot cache function: no locator available for file")
        return lambda fn: fn

    monkeypatch.setattr(module, "njit", njit)
    square = module.compiled(lambda x: x * x)
    assert square(3) == 9 and calls == [{"cache": True, "nogil": True}, {"nogil": True}]


def test_numba_loads_only_when_a_kernel_first_runs():
    """Importing the package (any command that registers nothing) never imports numba."""
    import subprocess
    import sys

    code = ("import sys, kalicalib, kalicalib.registration, kalicalib.cli; "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
