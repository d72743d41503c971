"""Point-to-line least squares of a homography: residuals, Jacobians, the robust solver.

The line refinement (:mod:`.refine`), the lens fit (:mod:`.lens`) and the video line lock
fit an 8-parameter homography (h33 = 1) to court points and image lines, in the normalised
coordinates of H&Z §4.4.

``scipy.optimize.least_squares(method="trf", loss="soft_l1")`` spends about a millisecond
per evaluation in Python bookkeeping here, several times the residuals' own cost at the
sizes of line refinement. The same robust cost is minimised by ``method="lm"`` (MINPACK)
on the square roots of the loss, r̃ = s·sign(r)·√ρ((r/s)²) with ρ(z) = 2(√(1 + z) − 1):
½ Σ r̃² is exactly trf's robust cost, with the same gradient; the Jacobian is the chain
rule, dr̃/dr = ρ'(z)·|r| / (s·√ρ(z)) (→ 1 as r → 0), applied row-wise (:func:`_soft_l1`).
:meth:`LineTerms.soft_l1_fit` evaluates the robust residuals and Jacobian of its terms in one
compiled kernel (:mod:`.compiled`), the same arithmetic in the same order as the numpy forms.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.optimize import leastsq

from .compiled import compiled


def normalizer(points: np.ndarray) -> np.ndarray:
    """(3, 3) similarity taking ``points`` (N, 2) to zero mean and unit RMS radius (H&Z §4.4)."""
    centre = points.mean(axis=0)
    scale = np.sqrt(np.mean(np.sum((points - centre) ** 2, axis=1))) or 1.0
    return np.array([[1 / scale, 0, -centre[0] / scale], [0, 1 / scale, -centre[1] / scale],
                     [0, 0, 1.0]])


def normalized(H: np.ndarray, X: np.ndarray, q: np.ndarray):
    """A fit of ``H`` (3, 3) to court points X (M, 2) and image points q (M, 2) in the
    normalised coordinates of H&Z §4.4 → (Tc, Ti, Xn, qn, h0): the two (3, 3) normalisers,
    the normalised points and the 8 parameters (h33 = 1) of Ti H Tc⁻¹, or None for h0 when
    that homography sends the points to infinity (h33 ≈ 0)."""
    Tc, Ti = normalizer(X), normalizer(q)
    Xn = X @ Tc[:2, :2].T + Tc[:2, 2]
    qn = q @ Ti[:2, :2].T + Ti[:2, 2]
    Hn = Ti @ H @ np.linalg.inv(Tc)
    h0 = None if abs(Hn[2, 2]) < 1e-12 else (Hn / Hn[2, 2]).ravel()[:8]
    return Tc, Ti, Xn, qn, h0


def denormalized(h: np.ndarray, Tc: np.ndarray, Ti: np.ndarray) -> np.ndarray:
    """(3, 3) court → image homography of the 8 normalised parameters ``h``."""
    return np.linalg.inv(Ti) @ np.append(h, 1.0).reshape(3, 3) @ Tc


def project(h: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (N, 2) through the homography of 8 parameters (h33 = 1): (u, v, w)."""
    w = h[6] * X[:, 0] + h[7] * X[:, 1] + 1.0
    u = (h[0] * X[:, 0] + h[1] * X[:, 1] + h[2]) / w
    v = (h[3] * X[:, 0] + h[4] * X[:, 1] + h[5]) / w
    return u, v, w


def point_jacobians(h: np.ndarray, X: np.ndarray):
    """(N, 8) derivatives of u and of v with respect to the 8 parameters."""
    u, v, w = project(h, X)
    x, y = X[:, 0] / w, X[:, 1] / w
    zero, inv = np.zeros_like(x), 1.0 / w
    du = np.stack([x, y, inv, zero, zero, zero, -u * x, -u * y], axis=1)
    dv = np.stack([zero, zero, zero, x, y, inv, -v * x, -v * y], axis=1)
    return u, v, du, dv


class LineTerms:
    """Point-to-line residuals ``weight · n · (H(X) − q)`` of court points X (M, 2), targets
    q (M, 2), unit normals n (M, 2) and weights (M,) through the 8-parameter homography
    (h33 = 1), and their (M, 8) Jacobian, in closed form. The projection at the last ``h``
    is kept: the solver asks for the residuals and the Jacobian at the same point."""

    def __init__(self, X, q, n, weight):
        self.X, self.q, self.n = X, q, n
        self.weight = np.broadcast_to(np.asarray(weight, float), (len(X),))
        self.x, self.y = np.ascontiguousarray(X[:, 0]), np.ascontiguousarray(X[:, 1])
        self.a0, self.a1 = self.weight * n[:, 0], self.weight * n[:, 1]
        self.along = self.weight * (q[:, 0] * n[:, 0] + q[:, 1] * n[:, 1])
        self._h, self._uvw = None, None

    def subset(self, mask: np.ndarray) -> "LineTerms":
        return LineTerms(self.X[mask], self.q[mask], self.n[mask], self.weight[mask])

    def __add__(self, other: "LineTerms") -> "LineTerms":
        return LineTerms(*(np.concatenate([a, b]) for a, b in zip(
            (self.X, self.q, self.n, self.weight), (other.X, other.q, other.n, other.weight))))

    def _projection(self, h):
        if self._h is None or not np.array_equal(h, self._h):
            self._uvw, self._h = project(h, self.X), np.array(h, float)
        return self._uvw

    def residuals(self, h) -> np.ndarray:
        u, v, _ = self._projection(h)
        return u * self.a0 + v * self.a1 - self.along

    def jacobian(self, h) -> np.ndarray:
        u, v, w = self._projection(h)
        a, b = self.a0 / w, self.a1 / w
        c = -(a * u + b * v)
        J = np.empty((len(u), 8))
        J[:, 0], J[:, 1], J[:, 2] = a * self.x, a * self.y, a
        J[:, 3], J[:, 4], J[:, 5] = b * self.x, b * self.y, b
        J[:, 6], J[:, 7] = c * self.x, c * self.y
        return J

    def soft_l1_fit(self, h0: np.ndarray, scale: float, max_nfev: int = 60) -> np.ndarray:
        """:func:`soft_l1_fit` of these terms from ``h0`` (8,): the same minimisation, its
        robust residuals and Jacobian from :func:`_robust_line_terms` in one call."""
        arrays = [np.ascontiguousarray(a, np.float64)
                  for a in (self.x, self.y, self.a0, self.a1, self.along)]
        last = [None, None, None]

        def evaluate(h):
            key = h.tobytes()
            if last[0] != key:
                r, J = np.empty(len(self.x)), np.empty((len(self.x), 8))
                _robust_line_terms(np.ascontiguousarray(h, np.float64), *arrays, float(scale),
                                   r, J)
                last[:] = key, r, J
            return last[1:]

        # copies: leastsq works in place in the array its first evaluation returns
        return _lmder(lambda h: evaluate(h)[0].copy(), lambda h: evaluate(h)[1].copy(), h0,
                      max_nfev)


@compiled
def _robust_line_terms(h, x, y, a0, a1, along, scale, r_out, J_out):
    """The soft-L1 residuals r̃ (M,) and Jacobian (M, 8) of :class:`LineTerms` at ``h``:
    :func:`project`, :meth:`LineTerms.residuals`, :func:`_soft_l1` and
    :meth:`LineTerms.jacobian` per term, in their order of operations."""
    for i in range(x.shape[0]):
        w = h[6] * x[i] + h[7] * y[i] + 1.0
        u = (h[0] * x[i] + h[1] * y[i] + h[2]) / w
        v = (h[3] * x[i] + h[4] * y[i] + h[5]) / w
        r = u * a0[i] + v * a1[i] - along[i]
        q = r / scale
        t = np.sqrt(1.0 + q * q)
        factor = np.sqrt(2.0 / (t + 1.0))
        r_out[i] = r * factor
        slope = 1.0 / (t * factor)
        a, b = a0[i] / w, a1[i] / w
        c = -(a * u + b * v)
        J_out[i, 0], J_out[i, 1], J_out[i, 2] = slope * (a * x[i]), slope * (a * y[i]), slope * a
        J_out[i, 3], J_out[i, 4], J_out[i, 5] = slope * (b * x[i]), slope * (b * y[i]), slope * b
        J_out[i, 6], J_out[i, 7] = slope * (c * x[i]), slope * (c * y[i])


def _soft_l1(r: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(r̃, dr̃/dr) of residuals ``r`` (M,) at loss scale ``scale``.

    With t = √(1 + z): ρ = 2z / (t + 1), so r̃ = r·√(2 / (t + 1)) and dr̃/dr = 1 / (t·√(2 /
    (t + 1))) — the forms without the cancellation of √(1 + z) − 1 at small z."""
    t = np.sqrt(1.0 + (r / scale) ** 2)
    factor = np.sqrt(2.0 / (t + 1.0))
    return r * factor, 1.0 / (t * factor)


def soft_l1_fit(residuals: Callable[[np.ndarray], np.ndarray],
                jacobian: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
                scale: float, max_nfev: int = 60) -> np.ndarray:
    """Minimise ½ Σ s² ρ((rᵢ(x)/s)²), soft-L1 ρ, from ``x0`` (P,); ``residuals`` → (M,),
    ``jacobian`` → (M, P), M ≥ P. Returns the solution x (P,)."""
    last = [None, None]  # MINPACK asks for the Jacobian where it just evaluated the residuals

    def robust(x):
        if last[0] is None or not np.array_equal(x, last[0]):
            last[:] = np.array(x), _soft_l1(residuals(x), scale)
        return last[1]

    def fun(x):
        return robust(x)[0]

    def jac(x):
        return robust(x)[1][:, None] * jacobian(x)

    return _lmder(fun, jac, x0, max_nfev)


def _lmder(fun, jac, x0, max_nfev: int) -> np.ndarray:
    # leastsq calls MINPACK's lmder with exactly the settings of least_squares(method="lm")
    # (diag None, factor 100, gtol 1e-8) without its per-evaluation wrappers (a fit ~¼
    # quicker here); full_output keeps it from warning when max_nfev ends the search
    return leastsq(fun, np.asarray(x0, float), Dfun=jac, full_output=True, ftol=1e-6,
                   xtol=1e-6, gtol=1e-8, maxfev=max_nfev)[0]
