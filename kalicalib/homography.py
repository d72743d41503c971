"""Court↔image homographies and the camera they imply.

``H`` maps court floor points ``(x, y, 1)`` in cm to image pixels ``(u, v, 1)``: it is the
floor part ``P[:, [0, 1, 3]]`` of a camera, the only part the official metric reads.
"""

from __future__ import annotations

import cv2
import numpy as np

from .camera import Camera
from .errors import DegenerateGeometryError, as_array


def _check_spread(points: np.ndarray, name: str) -> None:
    """Raise unless ``points`` (N, 2) span a 2-D region (not all on one line)."""
    centred = points - points.mean(axis=0)
    (sxx, sxy), (_, syy) = centred.T @ centred
    # the scatter's eigenvalues are the squared singular values: λmin·λmax = det, λmax ≈ trace
    trace, det = sxx + syy, sxx * syy - sxy * sxy
    if trace == 0 or det < 1e-12 * trace * trace:  # singular-value ratio below ~1e-6
        raise DegenerateGeometryError(f"{name}: the {len(points)} points are collinear")


def estimate_homography(court_cm, image_px, threshold_px: float = 35.0, ransac: bool = True,
                        max_iters: int = 2000, confidence: float = 0.995,
                        seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Robust DLT homography from point pairs (H&Z §4.1 and §4.7).

    Args:
        court_cm: (N, 2) floor points in court cm, N ≥ 4.
        image_px: (N, 2) their pixels.
        threshold_px: RANSAC reprojection threshold (the paper's 35 px at 960×540).
        ransac: False fits all points by least squares.
        seed: OpenCV's RNG seed, so that RANSAC is deterministic.
    Returns:
        ``(H, inliers)``: (3, 3) court→image homography with ``H[2, 2] = 1`` and an (N,) bool
        mask. ``cv2.RANSAC`` is used on purpose: the ``USAC_*`` methods fail silently on the
        negative-determinant homographies of this z-down world.
    """
    src = as_array(court_cm, (None, 2), "court_cm")
    dst = as_array(image_px, (len(src), 2), "image_px")
    if len(src) < 4:
        raise DegenerateGeometryError(f"a homography needs at least 4 points, got {len(src)}")
    _check_spread(src, "court_cm")
    _check_spread(dst, "image_px")
    cv2.setRNGSeed(seed)
    method = cv2.RANSAC if ransac else 0
    H, mask = cv2.findHomography(src, dst, method, threshold_px, maxIters=max_iters,
                                 confidence=confidence)
    if H is None or not np.all(np.isfinite(H)) or abs(np.linalg.det(H)) < 1e-12:
        raise DegenerateGeometryError(f"no homography fits the {len(src)} points")
    inliers = mask.ravel().astype(bool) if mask is not None else np.ones(len(src), bool)
    return H / H[2, 2], inliers


def apply_homography(H, points) -> np.ndarray:
    """Map (N, 2) points through a (3, 3) homography; points sent to infinity give inf."""
    H = as_array(H, (3, 3), "H")
    pts = as_array(points, (None, 2), "points")
    homogeneous = np.column_stack([pts, np.ones(len(pts))]) @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return homogeneous[:, :2] / homogeneous[:, 2:3]


def normalized_homography(H: np.ndarray) -> np.ndarray:
    """``H`` scaled to ``H[2, 2] = 1`` (to its largest entry when that is ~0)."""
    return H / (H[2, 2] if abs(H[2, 2]) > 1e-12 else np.abs(H).max())


def _pixel_normalizer(centre_px, scale_px: float) -> np.ndarray:
    """(3, 3) pixels → coordinates centred on ``centre_px`` (2,) in units of ``scale_px``."""
    cx, cy = centre_px
    s = float(scale_px)
    return np.array([[1 / s, 0, -cx / s], [0, 1 / s, -cy / s], [0, 0, 1.0]])


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a × b of two (T, 3) arrays (np.cross costs several times more at small T)."""
    return np.column_stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                            a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                            a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two (3,) vectors (np.cross costs ~12× more on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _iac_line(Hn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solutions (a, b, c) = p0 + t d of the two orthonormality constraints on ω.

    With square pixels and zero skew, ω = K⁻ᵀK⁻¹ ∝ [[1, 0, a], [0, 1, b], [a, b, c]] with
    a = −cx, b = −cy, c = cx² + cy² + f². The plane's axes h1, h2 must satisfy
    h1ᵀωh2 = 0 and h1ᵀωh1 = h2ᵀωh2 (H&Z §8.8.1): two linear equations in (a, b, c).
    """
    h1, h2 = Hn[:, 0], Hn[:, 1]
    A = np.array([
        [h1[0] * h2[2] + h1[2] * h2[0], h1[1] * h2[2] + h1[2] * h2[1], h1[2] * h2[2]],
        [2 * (h1[0] * h1[2] - h2[0] * h2[2]), 2 * (h1[1] * h1[2] - h2[1] * h2[2]),
         h1[2] ** 2 - h2[2] ** 2],
    ])
    r = np.array([h1[0] * h2[0] + h1[1] * h2[1], h1[0] ** 2 + h1[1] ** 2 - h2[0] ** 2 - h2[1] ** 2])
    direction = _cross(A[0], A[1])
    if np.linalg.norm(direction) < 1e-12 * max(np.abs(A).max() ** 2, 1e-300):
        raise DegenerateGeometryError("homography: the floor is seen fronto-parallel or edge-on")
    d = direction / np.linalg.norm(direction)
    # the least-norm solution: the one orthogonal to the null direction d (pinv's, cheaper)
    p0 = -np.linalg.solve(np.vstack([A, np.abs(A).max() * d]), np.append(r, 0.0))
    return p0, d


class PlanarCameras:
    """The cameras whose floor part equals a homography ``H`` up to scale (H&Z §8.8.1).

    A square-pixel, zero-skew camera has 9 parameters and a floor homography fixes 8: the
    principal point slides along a line of the image, the focal length and pose following.
    ``camera(t)`` is the member at line parameter ``t`` (valid for ``lo < t < hi``, where
    f² > 0); every member is metric-exact on the floor, so choosing among them — by a prior
    principal point, or by points off the floor such as the rims — never moves the floor.

    Args:
        H: (3, 3) court cm → image px homography of the floor.
        image_size: (width, height) px.
        visible_px: (N, 2) pixels known to show the floor in front of the camera (e.g. the
            RANSAC inliers); default: the bottom centre of the image.
    Raises:
        DegenerateGeometryError: H is singular, or the floor is seen fronto-parallel or
            edge-on, or no camera with a real focal length fits it.
    """

    def __init__(self, H, image_size: tuple[int, int], visible_px=None):
        H = as_array(H, (3, 3), "H")
        if abs(np.linalg.det(H)) < 1e-12 * np.abs(H).max() ** 3:
            raise DegenerateGeometryError("homography: H is singular")
        self.H, self.image_size = H, (int(image_size[0]), int(image_size[1]))
        w, h = self.image_size
        self.visible_px = np.array([[w / 2, h]], float) if visible_px is None else as_array(
            visible_px, (None, 2), "visible_px")
        self._N = _pixel_normalizer(((w - 1) / 2, (h - 1) / 2), max(w, h))
        self._N_inv = np.linalg.inv(self._N)
        Hn = self._N @ H
        Hn = Hn / max(np.linalg.norm(Hn[:, 0]), np.linalg.norm(Hn[:, 1]))
        self._p0, self._d = _iac_line(Hn)
        self.lo, self.hi = _focal_interval(self._p0, self._d)
        self._sign = _front_sign(H, self.visible_px)
        self._last_columns = None

    def principal_point(self, t: float) -> np.ndarray:
        """(2,) principal point px of the member at ``t``."""
        a, b, _ = self._p0 + t * self._d
        return (self._N_inv @ [-a, -b, 1.0])[:2]

    def nearest(self, principal_point=None) -> float:
        """``t`` of the member whose principal point is nearest ``principal_point`` (px,
        default the image centre), kept 5 % inside the valid interval."""
        w, h = self.image_size
        prior = np.array([(w - 1) / 2, (h - 1) / 2] if principal_point is None
                         else as_array(principal_point, (2,), "principal_point"))
        q = (self._N @ np.append(prior, 1.0))[:2]  # prior in normalised coordinates
        dab = self._d[:2]
        t = float(np.dot(-q - self._p0[:2], dab) / np.dot(dab, dab))
        margin = 0.05 * (self.hi - self.lo)
        return float(np.clip(t, self.lo + margin, self.hi - margin)) if not self.lo < t < self.hi \
            else t

    def intrinsics(self, ts) -> np.ndarray:
        """(T, 3, 3) K of the members at ``ts`` (T,), vectorised."""
        return self._intrinsics(np.asarray(ts, float))[0]

    def _intrinsics(self, ts: np.ndarray):
        """(K (T, 3, 3), f (T,), principal points (T, 2)), written out element by element: a
        scan asks for a handful of members at a time, where numpy's per-call cost dominates."""
        p0, d, Ni = self._p0, self._d, self._N_inv
        a, b, c = p0[0] + ts * d[0], p0[1] + ts * d[1], p0[2] + ts * d[2]
        fn = np.sqrt(np.maximum(c - a * a - b * b, 0.0))
        # K = N⁻¹ [[fn, 0, −a], [0, fn, −b], [0, 0, 1]]; N⁻¹ = [[s, 0, cx], [0, s, cy], [0, 0, 1]]
        f, u, v = Ni[0, 0] * fn, Ni[0, 2] - Ni[0, 0] * a, Ni[1, 2] - Ni[1, 1] * b
        K = np.zeros((len(ts), 3, 3))
        K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = f, Ni[1, 1] * fn, u, v, 1.0
        return K, f, np.column_stack([u, v])

    def _columns(self, ts) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K (T, 3, 3), K⁻¹H scaled to [r1 r2 T] (T, 3, 3), μ (T,)) of the members at ``ts``;
        the last answer is kept, since a scan asks for the z columns and the centres of one
        ``ts``."""
        ts = np.asarray(ts, float)
        if self._last_columns is not None and np.array_equal(self._last_columns[0], ts):
            return self._last_columns[1]
        K, f, c = self._intrinsics(ts)
        H = self.H
        M = np.empty((len(ts), 3, 3))
        M[:, 0] = (H[0][None] - c[:, :1] * H[2][None]) / f[:, None]  # K⁻¹ H, row by row
        M[:, 1] = (H[1][None] - c[:, 1:] * H[2][None]) / f[:, None]
        M[:, 2] = H[2][None]
        norms = np.sqrt(np.einsum("tij,tij->tj", M[:, :, :2], M[:, :, :2]))
        mu = 0.5 * (norms[:, 0] + norms[:, 1])
        M *= (self._sign / mu)[:, None, None]
        out = K, M, mu
        self._last_columns = (ts.copy(), out)
        return out

    def z_columns(self, ts) -> np.ndarray:
        """(T, 3) the z column q(t) of each member's P in the scale of ``H``, vectorised:
        world (x, y, z) projects to ``H (x, y, 1)ᵀ + z q(t)`` (homogeneous).

        ``H = μ K [r1 r2 T]`` (μ's sign puts the visible floor in front of the camera), so
        ``q = μ K r3`` with ``r3 = r1 × r2``.
        """
        K, M, mu = self._columns(ts)
        r3 = _cross_rows(M[:, :, 0], M[:, :, 1])
        Kr3 = np.column_stack([K[:, 0, 0] * r3[:, 0] + K[:, 0, 2] * r3[:, 2],
                               K[:, 1, 1] * r3[:, 1] + K[:, 1, 2] * r3[:, 2], r3[:, 2]])
        return (self._sign * mu)[:, None] * Kr3

    def centres(self, ts) -> np.ndarray:
        """(T, 3) camera centres cm of the members at ``ts``, vectorised (C = −Rᵀ T)."""
        _, M, _ = self._columns(ts)
        r3 = _cross_rows(M[:, :, 0], M[:, :, 1])
        T = M[:, :, 2]
        return -np.stack([np.sum(M[:, :, 0] * T, 1), np.sum(M[:, :, 1] * T, 1),
                          np.sum(r3 * T, 1)], axis=1)

    def camera(self, t: float) -> Camera:
        """The member at ``t``; raises DegenerateGeometryError outside (lo, hi) or when the
        camera would not be above the floor."""
        if not self.lo < t < self.hi:
            raise DegenerateGeometryError(f"homography: t = {t:g} gives no real focal length")
        a, b, c = self._p0 + t * self._d
        focal_n = np.sqrt(c - a * a - b * b)
        Kn = np.array([[focal_n, 0, -a], [0, focal_n, -b], [0, 0, 1.0]])
        K = self._N_inv @ Kn
        return _pose(self.H, K / K[2, 2], self.image_size, self._sign)


def homography_to_camera(H, image_size: tuple[int, int], principal_point=None,
                         visible_px=None) -> Camera:
    """A physical camera whose floor part equals ``H`` up to scale (metric-exact).

    Among the :class:`PlanarCameras` of ``H`` this returns, in closed form, the one whose
    principal point is nearest to ``principal_point`` (default: the image centre). It is what
    ``cv2.calibrateCamera`` with a fixed aspect ratio and a free principal point converges to
    from a centred start, but exact: ``P[:, [0, 1, 3]] ∝ H``.

    Args:
        H: (3, 3) court cm → image px homography of the floor.
        image_size: (width, height) px.
        principal_point: (cx, cy) prior, px.
        visible_px: (N, 2) pixels known to show the floor (default: the bottom centre).
    Raises:
        DegenerateGeometryError: no camera with positive focal length, in front of the floor
            points and above the floor, produces ``H``.
    """
    family = PlanarCameras(H, image_size, visible_px)
    return family.camera(family.nearest(principal_point))


def focal_from_homography(H, principal_point) -> float:
    """Focal length px of a square-pixel camera with a known principal point (H&Z §8.8.1).

    With the principal point at the origin, ω = K⁻ᵀK⁻¹ ∝ diag(1, 1, f⁻²·s²) and the two
    orthonormality constraints on the floor's axes h1, h2 are linear in c = f²; this solves
    them in least squares (Zhang 2000, closed form for one view).

    Args:
        H: (3, 3) court cm → image px homography.
        principal_point: (2,) px.
    Raises:
        DegenerateGeometryError: the constraints give no positive f² (a fronto-parallel floor,
            or a principal point inconsistent with H).
    """
    H = as_array(H, (3, 3), "H")
    cx, cy = as_array(principal_point, (2,), "principal_point")
    s = float(max(np.abs(H[:2, :2]).max(), 1.0))  # keeps the constraints near unit scale
    Hn = _pixel_normalizer((cx, cy), s) @ H
    h1, h2 = Hn[:, 0] / np.linalg.norm(Hn[:, 0]), Hn[:, 1] / np.linalg.norm(Hn[:, 0])
    # ω ∝ [[1, 0, 0], [0, 1, 0], [0, 0, c]]: h1ᵀωh2 = 0 and h1ᵀωh1 = h2ᵀωh2, linear in c
    a = np.array([h1[2] * h2[2], h1[2] ** 2 - h2[2] ** 2])
    r = np.array([h1[0] * h2[0] + h1[1] * h2[1], h1[0] ** 2 + h1[1] ** 2 - h2[0] ** 2 - h2[1] ** 2])
    if a @ a < 1e-24:
        raise DegenerateGeometryError("homography: the floor is seen fronto-parallel; the focal "
                                      "length is not determined")
    c = -(a @ r) / (a @ a)
    if c <= 0:
        raise DegenerateGeometryError(f"homography: no positive focal length fits the principal "
                                      f"point ({cx:.1f}, {cy:.1f})")
    return float(s * np.sqrt(c))


def pose_from_homography(H, K, image_size, visible_px=None) -> Camera:
    """R, T of the camera with intrinsics ``K`` (3, 3) whose floor part is nearest ``H``.

    ``K⁻¹H ∝ [r1 r2 T]`` (H&Z §8.8.1, Zhang 2000): the scale is the mean length of the two
    columns, its sign puts the ``visible_px`` floor points in front, and [r1 r2 r1×r2] is
    projected onto the nearest rotation. Exact when K is one of :class:`PlanarCameras`.
    Raises DegenerateGeometryError when the camera is not above the floor.
    """
    H, K = as_array(H, (3, 3), "H"), as_array(K, (3, 3), "K")
    w, h = image_size
    probe = np.array([[w / 2, h]], float) if visible_px is None else as_array(
        visible_px, (None, 2), "visible_px")
    return _pose(H, K, image_size, _front_sign(H, probe), checked=True)


def _front_sign(H: np.ndarray, visible_px: np.ndarray) -> float:
    """±1: the sign of the scale of ``K⁻¹H`` that puts the floor seen at ``visible_px``
    (N, 2) in front of the camera (the majority of them)."""
    # depth of floor point X_h / X_h[2] is scale * H[2]·X / X_h[2] = scale / X_h[2]
    g = np.linalg.inv(H)[2]
    w = g[0] * visible_px[:, 0] + g[1] * visible_px[:, 1] + g[2]
    return -1.0 if np.count_nonzero(w < 0) > np.count_nonzero(w > 0) else 1.0


def _pose(H: np.ndarray, K: np.ndarray, image_size, sign: float,
          checked: bool = False) -> Camera:
    """:func:`pose_from_homography` with the front ``sign`` known; ``checked`` validates K
    (a caller's), else K is one this module built."""
    M = np.linalg.solve(K, H)
    scale = sign * 2.0 / (np.linalg.norm(M[:, 0]) + np.linalg.norm(M[:, 1]))
    r1, r2 = scale * M[:, 0], scale * M[:, 1]
    R = _nearest_rotation(np.column_stack([r1, r2, _cross(r1, r2)]))
    camera = Camera(K=K, R=R, T=scale * M[:, 2], image_size=tuple(image_size)) if checked \
        else Camera.built(K, R, scale * M[:, 2], image_size)
    if camera.C[2] >= 0:
        raise DegenerateGeometryError(
            f"homography: the implied camera is not above the floor (C_z = {camera.C[2]:.1f} cm)")
    return camera


def _focal_interval(p0: np.ndarray, d: np.ndarray) -> tuple[float, float]:
    """(lo, hi): the line parameters where f² = c − a² − b² > 0 (a downward parabola)."""
    dab = d[:2]
    if np.dot(dab, dab) < 1e-18:
        raise DegenerateGeometryError("homography: the focal length is not determined")
    q2 = -np.dot(dab, dab)
    q1 = d[2] - 2 * np.dot(p0[:2], dab)
    q0 = p0[2] - np.dot(p0[:2], p0[:2])
    disc = q1 * q1 - 4 * q2 * q0
    if disc <= 0:
        raise DegenerateGeometryError("homography: no camera with a real focal length fits it")
    lo, hi = sorted(((-q1 - np.sqrt(disc)) / (2 * q2), (-q1 + np.sqrt(disc)) / (2 * q2)))
    return float(lo), float(hi)


def _nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation(s) nearest (Frobenius) to (..., 3, 3) ``M``: U Vᵀ, its last axis flipped
    where that would be a reflection."""
    U, _, Vt = np.linalg.svd(M)
    U[..., :, 2] *= np.where(np.linalg.det(U @ Vt) < 0, -1.0, 1.0)[..., None]
    return U @ Vt


def camera_from_correspondences(court_cm, image_px, image_size, **ransac_kwargs):
    """Convenience: RANSAC homography from floor correspondences, then its camera."""
    H, inliers = estimate_homography(court_cm, image_px, **ransac_kwargs)
    pts = as_array(image_px, (None, 2), "image_px")[inliers]
    return homography_to_camera(H, image_size, visible_px=pts), H, inliers


__all__ = ["estimate_homography", "apply_homography", "homography_to_camera",
           "camera_from_correspondences", "PlanarCameras", "focal_from_homography",
           "pose_from_homography"]
