"""The basketball court model: markings, rims and keypoint grids in court coordinates.

Conventions (DeepSportRadar / calib3d): unit cm; origin at the far-left inner corner of the
court; +x along the far sideline (the court length), +y toward the main cameras, +z points
**down** (the rims are at z = -305). A court type is data — a :class:`CourtSpec` — so NBA or
NCAA courts need new numbers, not new code.

Keypoint indexing (used by heatmaps, targets and flip augmentation): the grid has ``rows``
rows of ``cols`` points; keypoint ``k = row * cols + col`` where ``row`` 0 lies on the far
sideline (y = 0) and ``col`` 0 on the left baseline (x = 0). The two rims follow the grid
(keypoints 91 and 92 on the 13 × 7 grid: left rim, then right rim); the network adds one
more channel for the background.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .errors import InputError, from_mapping

FEET_CM = 30.48


@dataclass(frozen=True)
class CourtSpec:
    """Dimensions of a basketball court, all in cm, measured to the inner edges of lines."""

    name: str
    length_cm: float
    width_cm: float
    centre_circle_radius_cm: float
    key_length_cm: float  # from the baseline to the free-throw line
    key_width_cm: float
    free_throw_circle_radius_cm: float
    three_point_radius_cm: float
    three_point_side_cm: float  # distance of the straight three-point lines to the sideline
    basket_from_baseline_cm: float  # rim centre, seen from above
    no_charge_radius_cm: float
    rim_height_cm: float = 305.0
    rim_radius_cm: float = 22.5
    backboard_from_baseline_cm: float = 120.0  # front face of the board
    backboard_width_cm: float = 180.0
    backboard_height_cm: float = 105.0
    backboard_bottom_cm: float = 290.0  # height of its lower edge above the floor
    line_width_cm: float = 5.0
    inner_circle_radius_cm: float | None = None  # NBA's 2-ft jump circle inside the centre one
    sideline_marks_from_baseline_cm: float | None = None  # coaching-box marks on the sidelines
    sideline_mark_length_cm: float = 0.0  # how far those marks reach onto the court


def court_named(name: str) -> "CourtSpec":
    """The court of that name (``fiba``, ``nba``, ``ncaa``); an unknown name is an InputError
    listing the known ones."""
    if name not in COURTS:
        raise InputError(f"court: unknown court {name!r} (known: {', '.join(sorted(COURTS))})")
    return COURTS[name]


# FIBA Official Basketball Rules 2022, Art. 2 and the Basketball Equipment appendix: 28 × 15 m,
# lines 5 cm; restricted area 4.9 × 5.8 m; three-point arc 6.75 m from the basket's centre,
# straight 0.9 m from the sidelines; no-charge semicircle 1.25 m; basket centre 1.575 m from
# the end line, board 1.2 m (1.8 × 1.05 m, lower edge 2.9 m); centre circle 1.8 m.
FIBA = CourtSpec(
    name="fiba",
    length_cm=2800.0,
    width_cm=1500.0,
    centre_circle_radius_cm=180.0,
    key_length_cm=580.0,
    key_width_cm=490.0,
    free_throw_circle_radius_cm=180.0,
    three_point_radius_cm=675.0,
    three_point_side_cm=90.0,
    basket_from_baseline_cm=157.5,
    no_charge_radius_cm=125.0,
)

# NBA Official Rules 2023-24, Rule No. 1 (Court Dimensions — Equipment): 94 × 50 ft, lines
# 2 in; lane 16 ft wide, free-throw line 15 ft from the board's face (19 ft from the
# baseline); three-point arc 23 ft 9 in from the basket, 22 ft in the corners (3 ft from the
# sidelines); restricted area 4 ft; centre circles 6 ft and 2 ft; board 4 ft inside the
# baseline, 6 × 3.5 ft; basket centre 63 in from the baseline; hash marks 28 ft from each
# baseline, 3 ft onto the court from the sidelines (the coaching boxes).
NBA = CourtSpec(
    name="nba",
    length_cm=94 * FEET_CM,
    width_cm=50 * FEET_CM,
    centre_circle_radius_cm=6 * FEET_CM,
    key_length_cm=19 * FEET_CM,
    key_width_cm=16 * FEET_CM,
    free_throw_circle_radius_cm=6 * FEET_CM,
    three_point_radius_cm=23.75 * FEET_CM,
    three_point_side_cm=3 * FEET_CM,
    basket_from_baseline_cm=5.25 * FEET_CM,
    no_charge_radius_cm=4 * FEET_CM,
    backboard_from_baseline_cm=4 * FEET_CM,
    backboard_width_cm=6 * FEET_CM,
    backboard_height_cm=3.5 * FEET_CM,
    line_width_cm=2 * 2.54,
    inner_circle_radius_cm=2 * FEET_CM,
    sideline_marks_from_baseline_cm=28 * FEET_CM,
    sideline_mark_length_cm=3 * FEET_CM,
)

# NCAA Men's and Women's Basketball Rules 2023-24, Rule 1: the NBA's court and board, but
# a 12-ft lane, the three-point arc at 22 ft 1.75 in (6.75 m, men since 2019-20, women
# since 2021-22) and 21 ft 8 in in the corners, one 6-ft centre circle, coaching-box lines
# 28 ft from each end line (drawn here like the NBA's, 3 ft onto the court).
NCAA = dataclasses.replace(
    NBA,
    name="ncaa",
    key_width_cm=12 * FEET_CM,
    three_point_radius_cm=675.0,
    three_point_side_cm=25 * FEET_CM - (21 + 8 / 12) * FEET_CM,
    inner_circle_radius_cm=None,
)

COURTS = {spec.name: spec for spec in (FIBA, NBA, NCAA)}


def perspective_aware_rows(width_cm: float, n_rows: int, first_gap_cm: float) -> np.ndarray:
    """Row positions y (cm) of the paper's perspective-aware grid, far sideline first.

    The gaps from the camera side grow as ``w_i = w0 + i r`` with
    ``r = 2 / (N - 2) * (W / (N - 1) - w0)`` (paper §3.5), so they sum to the width.
    For FIBA with w0 = 175 cm: y = 0, 325, 620, 885, 1120, 1325, 1500.
    """
    if n_rows < 3:
        raise InputError(f"perspective-aware grid needs at least 3 rows, got {n_rows}")
    step = 2.0 / (n_rows - 2) * (width_cm / (n_rows - 1) - first_gap_cm)
    gaps = first_gap_cm + step * np.arange(n_rows - 1)
    if np.any(gaps <= 0):
        raise InputError(f"first_gap_cm={first_gap_cm} gives non-positive row gaps {gaps}")
    from_camera_side = width_cm - np.concatenate([[0.0], np.cumsum(gaps)])
    return np.sort(np.clip(from_camera_side, 0.0, width_cm))


@dataclass(frozen=True)
class KeypointGrid:
    """The court keypoints the network detects: a ``rows`` × ``cols`` floor grid + rims.

    ``sampling`` is ``"perspective"`` (the paper's, with ``first_gap_cm`` = w0) or
    ``"uniform"`` (Nie et al.). ``with_rims`` adds the two rim centres as keypoints.
    """

    court: CourtSpec = FIBA
    cols: int = 13
    rows: int = 7
    sampling: str = "perspective"
    first_gap_cm: float = 175.0
    with_rims: bool = True

    def __post_init__(self):
        if self.sampling not in ("perspective", "uniform"):
            raise InputError(f"sampling must be 'perspective' or 'uniform', got {self.sampling!r}")

    def as_dict(self) -> dict:
        """The grid's fields with the court by name: what configs and checkpoints hold."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["court"] = self.court.name
        return out

    @classmethod
    def from_dict(cls, values: dict | None, where: str = "grid") -> "KeypointGrid":
        """The inverse of :meth:`as_dict`; ``court`` may be a name (default ``"fiba"``) or a
        mapping of :class:`CourtSpec` fields. Unknown keys or values raise InputError."""
        values = dict(values or {})
        court = values.get("court", "fiba")
        if isinstance(court, str):
            try:
                values["court"] = court_named(court)
            except InputError as exc:
                raise InputError(f"{where}.{exc}") from None
        elif isinstance(court, dict):
            try:
                values["court"] = CourtSpec(**court)
            except TypeError as exc:
                raise InputError(f"{where}.court: {exc}") from None
        return from_mapping(cls, values, where)

    @property
    def n_grid(self) -> int:
        return self.rows * self.cols

    @property
    def n_keypoints(self) -> int:
        """Grid points plus rims (without the background channel)."""
        return self.n_grid + (2 if self.with_rims else 0)

    @property
    def n_channels(self) -> int:
        """Network output channels: keypoints + background."""
        return self.n_keypoints + 1

    @property
    def rim_indices(self) -> tuple[int, ...]:
        return (self.n_grid, self.n_grid + 1) if self.with_rims else ()

    @cached_property
    def row_y_cm(self) -> np.ndarray:
        if self.sampling == "uniform":
            return np.linspace(0.0, self.court.width_cm, self.rows)
        return perspective_aware_rows(self.court.width_cm, self.rows, self.first_gap_cm)

    @cached_property
    def col_x_cm(self) -> np.ndarray:
        return np.linspace(0.0, self.court.length_cm, self.cols)

    @cached_property
    def points_cm(self) -> np.ndarray:
        """(n_keypoints, 3) court coordinates: grid points on the floor, then the rims."""
        xx, yy = np.meshgrid(self.col_x_cm, self.row_y_cm)
        grid = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], axis=1)
        if not self.with_rims:
            return grid
        return np.concatenate([grid, rim_centres_cm(self.court)], axis=0)

    @cached_property
    def grid_points_cm(self) -> np.ndarray:
        """(n_grid, 2) floor coordinates (x, y) of the grid points."""
        return self.points_cm[: self.n_grid, :2]

    @cached_property
    def mirror_permutation(self) -> np.ndarray:
        """Index map of a left–right mirror (x → L − x): each row reversed, rims swapped.

        ``labels_mirrored[k] = labels[perm[k]]``; the permutation is its own inverse.
        """
        perm = np.arange(self.n_grid).reshape(self.rows, self.cols)[:, ::-1].ravel()
        if self.with_rims:
            perm = np.concatenate([perm, [self.n_grid + 1, self.n_grid]])
        return perm


PAPER_GRID = KeypointGrid()
UNIFORM_GRID = KeypointGrid(sampling="uniform")


def rim_centres_cm(court: CourtSpec = FIBA) -> np.ndarray:
    """(2, 3) rim centres: left, right. z is negative (up) in the court frame."""
    x = court.basket_from_baseline_cm
    y = court.width_cm / 2
    z = -court.rim_height_cm
    return np.array([[x, y, z], [court.length_cm - x, y, z]])


def _arc(cx, cy, radius, start_rad, end_rad, step_cm=10.0) -> np.ndarray:
    n = max(8, int(np.ceil(abs(end_rad - start_rad) * radius / step_cm)) + 1)
    t = np.linspace(start_rad, end_rad, n)
    return np.stack([cx + radius * np.cos(t), cy + radius * np.sin(t)], axis=1)


def _mirror_x(polyline: np.ndarray, length_cm: float) -> np.ndarray:
    out = polyline.copy()
    out[:, 0] = length_cm - out[:, 0]
    return out


def _half_court_markings(c: CourtSpec) -> dict[str, np.ndarray]:
    """Markings of the left half, as (N, 2) floor polylines."""
    mid_y = c.width_cm / 2
    bx = c.basket_from_baseline_cm
    half_key = c.key_width_cm / 2
    key = np.array(
        [[0, mid_y - half_key], [c.key_length_cm, mid_y - half_key],
         [c.key_length_cm, mid_y + half_key], [0, mid_y + half_key]]
    )
    free_throw_circle = _arc(c.key_length_cm, mid_y, c.free_throw_circle_radius_cm, 0, 2 * np.pi)
    # The arc meets the straight three-point lines where they are three_point_side from the sideline.
    side_offset = mid_y - c.three_point_side_cm
    meet = np.arcsin(np.clip(side_offset / c.three_point_radius_cm, -1.0, 1.0))
    arc = _arc(bx, mid_y, c.three_point_radius_cm, -meet, meet)
    three_point = np.concatenate([[[0.0, arc[0, 1]]], arc, [[0.0, arc[-1, 1]]]])
    board_x = c.backboard_from_baseline_cm
    r = c.no_charge_radius_cm
    no_charge = np.concatenate(
        [[[board_x, mid_y - r]], _arc(bx, mid_y, r, -np.pi / 2, np.pi / 2), [[board_x, mid_y + r]]]
    )
    return {
        "restricted_area": key,
        "free_throw_circle": free_throw_circle,
        "three_point_line": three_point,
        "no_charge_semicircle": no_charge,
    }


def court_markings_cm(court: CourtSpec = FIBA) -> dict[str, np.ndarray]:
    """Every floor marking as a named (N, 3) polyline at z = 0, in court cm.

    Lines are drawn at their inner edge as the court model is measured (the boundary is the
    ``length_cm × width_cm`` rectangle).
    """
    L, W = court.length_cm, court.width_cm
    lines: dict[str, np.ndarray] = {
        "boundary": np.array([[0, 0], [L, 0], [L, W], [0, W], [0, 0]], dtype=float),
        "centre_line": np.array([[L / 2, 0], [L / 2, W]], dtype=float),
        "centre_circle": _arc(L / 2, W / 2, court.centre_circle_radius_cm, 0, 2 * np.pi),
    }
    if court.inner_circle_radius_cm:
        lines["inner_circle"] = _arc(L / 2, W / 2, court.inner_circle_radius_cm, 0, 2 * np.pi)
    if court.sideline_marks_from_baseline_cm and court.sideline_mark_length_cm:
        x, reach = court.sideline_marks_from_baseline_cm, court.sideline_mark_length_cm
        for side, y0, y1 in (("far", 0.0, reach), ("near", W, W - reach)):
            mark = np.array([[x, y0], [x, y1]], dtype=float)
            lines[f"sideline_mark_{side}_left"] = mark
            lines[f"sideline_mark_{side}_right"] = _mirror_x(mark, L)
    for name, poly in _half_court_markings(court).items():
        lines[f"{name}_left"] = poly
        lines[f"{name}_right"] = _mirror_x(poly, L)
    return {k: np.column_stack([v, np.zeros(len(v))]) for k, v in lines.items()}


def rims_cm(court: CourtSpec = FIBA) -> dict[str, np.ndarray]:
    """The two rims as closed 3-D circles (N, 3) at z = -rim_height."""
    out = {}
    for name, centre in zip(("rim_left", "rim_right"), rim_centres_cm(court)):
        ring = _arc(centre[0], centre[1], court.rim_radius_cm, 0, 2 * np.pi, step_cm=3.0)
        out[name] = np.column_stack([ring, np.full(len(ring), centre[2])])
    return out


def backboards_cm(court: CourtSpec = FIBA) -> dict[str, np.ndarray]:
    """The two backboards as closed 3-D rectangles (5, 3) in the planes x = const."""
    y0 = court.width_cm / 2 - court.backboard_width_cm / 2
    y1 = y0 + court.backboard_width_cm
    z0 = -court.backboard_bottom_cm
    z1 = z0 - court.backboard_height_cm
    out = {}
    for name, x in (("backboard_left", court.backboard_from_baseline_cm),
                    ("backboard_right", court.length_cm - court.backboard_from_baseline_cm)):
        out[name] = np.array([[x, y0, z0], [x, y1, z0], [x, y1, z1], [x, y0, z1], [x, y0, z0]])
    return out


def all_polylines_cm(court: CourtSpec = FIBA) -> dict[str, np.ndarray]:
    """Floor markings, rims and backboards: everything an overlay draws."""
    return {**court_markings_cm(court), **rims_cm(court), **backboards_cm(court)}


def densify(polyline: np.ndarray, step_cm: float = 10.0) -> np.ndarray:
    """Resample a polyline (N, D) so consecutive points are at most ``step_cm`` apart.

    Straight court lines stay curved after lens distortion, so they are drawn from many points.
    """
    pieces = [polyline[:1]]
    for a, b in zip(polyline[:-1], polyline[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step_cm)))
        t = np.linspace(0, 1, n + 1)[1:, None]
        pieces.append(a + t * (b - a))
    return np.concatenate(pieces)
