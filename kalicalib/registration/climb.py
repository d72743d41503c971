"""Local maximisation of the likelihood: Levenberg–Marquardt on the 8 homography entries.

:func:`climb` moves a court → normalised-image homography uphill on the pooled score of one or
more networks' maps (:class:`.likelihood.LikelihoodMaps`): the search's starts
(:mod:`.search`) and the chooser's fine fit (:mod:`.choose`) both climb with it.

The maximisation is a least-squares problem because each keypoint's map value is bounded
above: with ``C`` above every map value, ``Σ_k (C − L_k(p_k))`` is minimal where the score is
maximal, and its residuals ``sqrt(2 (C − L_k))`` are smooth wherever ``L_k`` is. MINPACK's
``lmder`` (``scipy.optimize.leastsq``) solves it; the residuals and their Jacobian, a few
hundred numbers an evaluation, come from one compiled kernel (:func:`_climb_terms`,
:mod:`.compiled`): per keypoint the projection, the bilinear read of its map and of the map's
slopes (central differences, one-sided at the edges, as ``np.gradient``), and the chain rule
to θ.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import leastsq

from ..court import KeypointGrid
from .compiled import compiled
from .likelihood import LikelihoodMaps


@compiled
def _slopes_at(m, x, y):
    """Central differences (one-sided at the edges) of the (h, w) map ``m`` at cell (y, x)."""
    h, w = m.shape
    if x == 0:
        gx = m[y, 1] - m[y, 0]
    elif x == w - 1:
        gx = m[y, w - 1] - m[y, w - 2]
    else:
        gx = 0.5 * (m[y, x + 1] - m[y, x - 1])
    if y == 0:
        gy = m[1, x] - m[0, x]
    elif y == h - 1:
        gy = m[h - 1, x] - m[h - 2, x]
    else:
        gy = 0.5 * (m[y + 1, x] - m[y - 1, x])
    return gx, gy


@compiled
def _climb_terms(theta, X, maps, scale_x, scale_y, ceiling, floor, r, J):
    """Residuals ``r`` (g,) and Jacobian ``J`` (g, 8) of one network's term of a climb.

    ``theta``: (8,) the homography H (court, normalised → image, normalised; H[2, 2] = 1) row
    by row; ``X``: (g, 3) homogeneous normalised court points of keypoints 0 … g−1; ``maps``:
    (K ≥ g, h, w) float32; ``scale_x``, ``scale_y``: heatmap cells per normalised image unit.
    A keypoint behind the camera or beyond half a cell outside the outer cell centres reads 0
    and pulls nowhere; one whose value is below ``floor`` reads ``floor`` and pulls nowhere.
    """
    h, w = maps.shape[1], maps.shape[2]
    for i in range(X.shape[0]):
        x, y, z = X[i, 0], X[i, 1], X[i, 2]
        qx = theta[0] * x + theta[1] * y + theta[2] * z
        qy = theta[3] * x + theta[4] * y + theta[5] * z
        qw = theta[6] * x + theta[7] * y + z
        front = qw > 1e-9
        if not front:
            qw = 1.0
        nx, ny = qx / qw, qy / qw
        xw0, xw1, xw2 = x / qw, y / qw, z / qw
        cx, cy = nx * scale_x - 0.5, ny * scale_y - 0.5
        value, sx, sy = 0.0, 0.0, 0.0
        if front and -0.5 <= cx < w - 0.5 and -0.5 <= cy < h - 0.5:
            cx = min(max(cx, 0.0), w - 1.0)  # clamped to the cell centres
            cy = min(max(cy, 0.0), h - 1.0)
            x0, y0 = min(int(cx), w - 2), min(int(cy), h - 2)
            fx, fy = cx - x0, cy - y0
            m = maps[i]
            w00, w01 = (1 - fx) * (1 - fy), fx * (1 - fy)
            w10, w11 = (1 - fx) * fy, fx * fy
            value = (w00 * m[y0, x0] + w01 * m[y0, x0 + 1]
                     + w10 * m[y0 + 1, x0] + w11 * m[y0 + 1, x0 + 1])
            if value >= floor:
                g00 = _slopes_at(m, x0, y0)
                g01 = _slopes_at(m, x0 + 1, y0)
                g10 = _slopes_at(m, x0, y0 + 1)
                g11 = _slopes_at(m, x0 + 1, y0 + 1)
                sx = (w00 * g00[0] + w01 * g01[0] + w10 * g10[0] + w11 * g11[0]) * scale_x
                sy = (w00 * g00[1] + w01 * g01[1] + w10 * g10[1] + w11 * g11[1]) * scale_y
            else:
                value = floor
        ri = np.sqrt(2.0 * max(ceiling - value, 0.5))
        r[i] = ri
        # d residual / d theta = −(d value / d nu)(d nu / d theta) / r
        a = -1.0 / ri
        J[i, 0], J[i, 1], J[i, 2] = a * sx * xw0, a * sx * xw1, a * sx * xw2
        J[i, 3], J[i, 4], J[i, 5] = a * sy * xw0, a * sy * xw1, a * sy * xw2
        along = -(sx * nx + sy * ny)
        J[i, 6], J[i, 7] = a * along * xw0, a * along * xw1


class ClimbProblem:
    """Residuals and Jacobian of one climb: the pooled score of ``H = H_nu(θ)`` over
    ``experts``, θ the 8 free entries of H in a well-conditioned court frame."""

    def __init__(self, experts: list[LikelihoodMaps], grid: KeypointGrid, H_nu: np.ndarray,
                 keypoint_floor: float = -np.inf):
        self.floor = float(keypoint_floor)
        L = grid.court.length_cm
        # court cm → about [-1, 1]: a well-conditioned parameterisation
        self.Tc = np.array([[2 / L, 0, -1], [0, 2 / L, -grid.court.width_cm / L], [0, 0, 1]])
        self.X = np.ascontiguousarray(np.c_[grid.grid_points_cm, np.ones(grid.n_grid)]
                                      @ self.Tc.T)
        g = grid.n_grid
        self.layers = []
        for e in experts:
            if e.maps.shape[0] < g or min(e.maps.shape[1:]) < 2:
                raise ValueError(f"maps of shape {e.maps.shape}: need ≥ {g} channels of "
                                 "at least 2 × 2 cells")
            scale = np.asarray(e.input_size, float) / e.stride
            self.layers.append((np.ascontiguousarray(e.maps, np.float32), float(scale[0]),
                                float(scale[1]), e.ceiling(g)))
        self.n = g * len(self.layers)
        Hn = H_nu @ np.linalg.inv(self.Tc)
        self.theta0 = (Hn / Hn[2, 2]).ravel()[:8]
        self._memo: tuple | None = None

    def homography_nu(self, theta: np.ndarray) -> np.ndarray:
        return np.append(theta, 1.0).reshape(3, 3) @ self.Tc

    def _evaluate(self, theta: np.ndarray):
        key = theta.tobytes()  # lmder asks for the Jacobian where it evaluated the residuals
        if self._memo is not None and self._memo[0] == key:
            return self._memo[1:]
        theta = np.ascontiguousarray(theta, np.float64)
        r, J = np.empty(self.n), np.empty((self.n, 8))
        g = len(self.X)
        for i, (maps, sx, sy, ceiling) in enumerate(self.layers):
            _climb_terms(theta, self.X, maps, sx, sy, ceiling, self.floor,
                         r[i * g:(i + 1) * g], J[i * g:(i + 1) * g])
        self._memo = (key, r, J)
        return r, J

    # copies: leastsq (scipy 1.17) works in place in the array its first evaluation returns,
    # which would overwrite the memo and a caller's copy of the start's residuals
    def residuals(self, theta):
        return self._evaluate(theta)[0].copy()

    def jacobian(self, theta):
        return self._evaluate(theta)[1].copy()


def climb(H_nu: np.ndarray, experts: list[LikelihoodMaps], grid: KeypointGrid,
          max_evaluations: int = 40, keypoint_floor: float = -np.inf) -> np.ndarray:
    """Maximise the pooled score locally from ``H_nu`` (court → normalised image) by
    Levenberg–Marquardt; the start is returned when the climb does not raise the score.
    ``keypoint_floor``: each keypoint's term is at least this (the likelihood's floor)."""
    problem = ClimbProblem(experts, grid, H_nu, keypoint_floor)
    start = problem.residuals(problem.theta0)
    # MINPACK's lmder with the settings of least_squares(method="lm") through its thinnest
    # wrapper (a climb is a few milliseconds; those wrappers were a quarter of them);
    # full_output keeps it from warning when maxfev ends the climb
    theta = leastsq(problem.residuals, problem.theta0, Dfun=problem.jacobian, full_output=True,
                    ftol=1e-8, xtol=1e-8, gtol=1e-8, maxfev=max_evaluations)[0]
    if not np.all(np.isfinite(theta)) or \
            np.sum(problem.residuals(theta) ** 2) >= np.sum(start ** 2):
        return H_nu
    H = problem.homography_nu(theta)
    return H / H[2, 2]
