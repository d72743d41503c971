import numpy as np
import pytest

from kalicalib.court import (
    FIBA,
    NBA,
    NCAA,
    PAPER_GRID,
    UNIFORM_GRID,
    CourtSpec,
    KeypointGrid,
    backboards_cm,
    court_markings_cm,
    densify,
    perspective_aware_rows,
    rim_centres_cm,
    rims_cm,
)
from kalicalib.errors import InputError


def test_paper_rows_follow_the_arithmetic_progression():
    assert np.allclose(PAPER_GRID.row_y_cm, [0, 325, 620, 885, 1120, 1325, 1500])
    gaps = np.diff(PAPER_GRID.row_y_cm[::-1]) * -1  # from the camera side
    assert np.allclose(np.diff(gaps), 30.0) and gaps[0] == pytest.approx(175.0)


def test_uniform_grid_rows_and_columns():
    assert np.allclose(UNIFORM_GRID.row_y_cm, np.linspace(0, 1500, 7))
    assert np.allclose(PAPER_GRID.col_x_cm, np.arange(13) * 2800 / 12)


def test_grid_layout_and_rims():
    g = PAPER_GRID
    assert (g.n_grid, g.n_keypoints, g.n_channels) == (91, 93, 94)
    assert g.rim_indices == (91, 92)
    pts = g.points_cm
    assert pts.shape == (93, 3)
    assert np.allclose(pts[14], [2800 / 12, 325, 0])  # row 1, col 1
    assert np.allclose(pts[91], [157.5, 750, -305]) and np.allclose(pts[92], [2642.5, 750, -305])
    no_rims = KeypointGrid(with_rims=False)
    assert no_rims.n_channels == 92 and no_rims.rim_indices == ()


@pytest.mark.parametrize("grid", [PAPER_GRID, UNIFORM_GRID, KeypointGrid(with_rims=False)])
def test_mirror_permutation_mirrors_the_court(grid):
    perm = grid.mirror_permutation
    assert np.array_equal(perm[perm], np.arange(grid.n_keypoints))  # an involution
    mirrored = grid.points_cm.copy()
    mirrored[:, 0] = FIBA.length_cm - mirrored[:, 0]
    assert np.allclose(grid.points_cm[perm], mirrored)
    if grid.with_rims:
        assert list(perm[-2:]) == [92, 91]


def test_bad_grid_parameters_raise():
    with pytest.raises(InputError, match="sampling"):
        KeypointGrid(sampling="random")
    with pytest.raises(InputError, match="non-positive"):
        perspective_aware_rows(1500, 7, 600)


def _radius(points, centre):
    return np.linalg.norm(points[:, :2] - np.asarray(centre), axis=1)


def test_fiba_markings():
    m = court_markings_cm(FIBA)
    assert {"boundary", "centre_line", "centre_circle", "three_point_line_left",
            "restricted_area_right", "free_throw_circle_left", "no_charge_semicircle_left"} <= set(m)
    assert all(np.all(p[:, 2] == 0) for p in m.values())
    b = m["boundary"][:, :2]
    assert b.min(0).tolist() == [0, 0] and b.max(0).tolist() == [2800, 1500]
    assert np.allclose(_radius(m["centre_circle"], (1400, 750)), 180)
    key = m["restricted_area_left"][:, :2]
    assert np.ptp(key[:, 0]) == 580 and np.ptp(key[:, 1]) == 490
    three = m["three_point_line_left"]
    arc = three[1:-1]
    assert np.allclose(_radius(arc, (157.5, 750)), 675)
    assert np.allclose(sorted(three[[0, -1], 1]), [90, 1410])  # straight parts 90 cm from sides
    assert np.allclose(three[[0, -1], 0], 0)
    right = m["three_point_line_right"]
    assert np.allclose(_radius(right[1:-1], (2642.5, 750)), 675)
    nc = m["no_charge_semicircle_left"][1:-1]
    assert np.allclose(_radius(nc, (157.5, 750)), 125)


def test_rims_and_backboards_are_3d():
    rims = rims_cm(FIBA)
    assert np.allclose(rims["rim_left"][:, 2], -305)
    assert np.allclose(_radius(rims["rim_right"], rim_centres_cm()[1, :2]), 22.5)
    boards = backboards_cm(FIBA)
    assert np.allclose(boards["backboard_left"][:, 0], 120)
    assert boards["backboard_left"][:, 2].max() == -290


def test_other_courts_are_data():
    assert isinstance(NBA, CourtSpec) and NBA.length_cm == pytest.approx(2865.12)
    m = court_markings_cm(NBA)
    assert m["boundary"][:, 0].max() == pytest.approx(2865.12)
    arc = m["three_point_line_left"][1:-1]
    assert np.allclose(_radius(arc, (NBA.basket_from_baseline_cm, NBA.width_cm / 2)), 723.9)
    assert NCAA.key_width_cm == pytest.approx(365.76)
    grid = KeypointGrid(court=NBA)
    assert grid.col_x_cm[-1] == pytest.approx(2865.12)


def test_densify_keeps_endpoints_and_step():
    line = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 35.0]])
    dense = densify(line, 10.0)
    assert np.allclose(dense[0], line[0]) and np.allclose(dense[-1], line[-1])
    assert np.linalg.norm(np.diff(dense, axis=0), axis=1).max() <= 10.0 + 1e-9
