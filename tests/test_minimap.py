"""The minimap: the court upright in a margin, a camera's field of view, points and trails,
and the annotator's inset and per-id state."""

from __future__ import annotations

import numpy as np
import pytest

from kalicalib.camera import Camera
from kalicalib.court import FIBA
from kalicalib.errors import InputError
from kalicalib.registration.result import Registration
from kalicalib.viz import MinimapAnnotator, MinimapStyle, court_to_minimap, draw_minimap
from kalicalib.viz.minimap import field_of_view_cm, id_color, minimap_size

SIZE = (960, 540)
LEFT_CAMERA = Camera.look_at([1400, 3000, -1000], [700, 750, 0], focal_px=1200, image_size=SIZE)
STYLE = MinimapStyle()  # 600 px wide, margin 200 cm: 0.1875 px per cm


class StubRegistration:
    """The least a registration needs: a camera and image_to_court."""

    def __init__(self, camera: Camera, status: str = "ok"):
        self.camera, self.status = camera, status

    def image_to_court(self, points_px):
        xy, valid = self.camera.image_to_floor(points_px)
        xy[~valid] = np.nan
        return xy


def registration(camera: Camera, status: str = "ok") -> Registration:
    eye = np.eye(3)
    return Registration(status=status, reason="test", camera=camera,
                        homography_court_to_image=eye, homography_image_to_court=eye,
                        image_size=SIZE, keypoints_px=np.zeros((0, 2)), scores=np.zeros(0),
                        used=np.zeros(0, bool), inliers=np.zeros(0, bool),
                        reprojection_error_px=float("nan"), confidence=0.0)


def pixel(image: np.ndarray, x_cm: float, y_cm: float) -> np.ndarray:
    u, v = court_to_minimap([[x_cm, y_cm]])[0]
    return image[int(round(v)), int(round(u))].astype(int)


def test_the_court_corners_map_upright_with_the_margin():
    L, W = FIBA.length_cm, FIBA.width_cm
    got = court_to_minimap([[0, 0], [L, 0], [L, W], [0, W]])
    s = 600 / (L + 400)
    want = (np.array([[0, 0], [L, 0], [L, W], [0, W]]) + 200) * s - 0.5
    np.testing.assert_allclose(got, want)
    np.testing.assert_allclose(got[0], [37.0, 37.0])  # far-left corner at the top left
    assert got[2, 0] > got[0, 0] and got[2, 1] > got[0, 1]  # near side at the bottom
    assert minimap_size() == (600, round((W + 400) * s))
    assert court_to_minimap([[0, 0]], style=MinimapStyle(px_per_m=10, margin_cm=0))[0, 0] == -0.5


def test_the_court_lines_are_drawn_on_the_floor():
    image = draw_minimap()
    assert image.shape == (*minimap_size()[::-1], 3) and image.dtype == np.uint8
    for x, y in [(1000, 0), (2000, 0), (1000, FIBA.width_cm), (0, 300), (FIBA.length_cm / 2, 200)]:
        u, v = np.round(court_to_minimap([[x, y]])[0]).astype(int)
        window = image[v - 1:v + 2, u - 1:u + 2].reshape(-1, 3).astype(int)
        assert (np.abs(window - STYLE.line_bgr).max(axis=1) < 40).any(), (x, y)
    np.testing.assert_array_equal(pixel(image, 1000, 400), STYLE.floor_bgr)
    np.testing.assert_array_equal(pixel(image, -100, 400), STYLE.margin_bgr)


def test_the_field_of_view_covers_the_left_half_only():
    image, base = draw_minimap(camera=LEFT_CAMERA), draw_minimap()
    blend = STYLE.fov_alpha * np.array(STYLE.fov_bgr) + (1 - STYLE.fov_alpha) * np.array(
        STYLE.floor_bgr)
    for x, y in [(300, 1250), (1000, 400), (700, 200)]:
        assert np.abs(pixel(image, x, y) - blend).max() <= 2, (x, y)
    for x, y in [(2750, 45), (2750, 1455)]:  # the right corners are not seen
        np.testing.assert_array_equal(pixel(image, x, y), pixel(base, x, y))
    # the camera (y = 3000 cm) is below the drawing: an arrow at the bottom edge, middle
    bottom = image[-12:, 280:320].reshape(-1, 3).astype(int)
    assert (np.abs(bottom - STYLE.camera_bgr).max(axis=1) < 30).any()


def test_a_camera_inside_the_drawing_is_marked_at_its_foot():
    camera = Camera.look_at([1400, 750, -800], [2000, 750, 0], focal_px=600, image_size=SIZE)
    image = draw_minimap(camera=camera)
    np.testing.assert_array_equal(pixel(image, 1400, 750), STYLE.camera_bgr)


def test_a_top_border_above_the_horizon_keeps_the_polygon_finite():
    shallow = Camera.look_at([1400, 3000, -500], [1400, -50000, 0], focal_px=1200,
                             image_size=SIZE)
    assert not shallow.image_to_floor([[480, 0]])[1][0]  # the top edge sees the sky
    polygon = field_of_view_cm(shallow, far_cm=8000)
    assert polygon.shape == (80, 2) and np.isfinite(polygon).all()
    assert np.linalg.norm(polygon - shallow.C[:2], axis=1).max() <= 8000 + 1e-6
    image = draw_minimap(camera=shallow)
    blend = STYLE.fov_alpha * np.array(STYLE.fov_bgr) + (1 - STYLE.fov_alpha) * np.array(
        STYLE.floor_bgr)
    assert np.abs(pixel(image, 1000, 400) - blend).max() <= 2  # seen up to the far side
    sky = Camera.look_at([1400, 3000, -500], [1400, -5000, -3000], focal_px=1200,
                         image_size=SIZE)
    assert field_of_view_cm(sky).shape == (0, 2)
    np.testing.assert_array_equal(pixel(draw_minimap(camera=sky), 1000, 400), STYLE.floor_bgr)
    out = MinimapAnnotator().annotate(np.zeros((540, 960, 3), np.uint8),
                                      StubRegistration(shallow), [[480, 0], [480, 539]], [1, 2])
    assert out.shape == (540, 960, 3)


def test_a_point_appears_at_its_court_position_in_its_ids_colour():
    image = draw_minimap(points_cm=[[1000, 400], [np.nan, np.nan]], ids=[7, 8])
    np.testing.assert_array_equal(pixel(image, 1000, 400), id_color(7))
    assert id_color(7) != id_color(8)
    image = draw_minimap(points_cm=[[1000, 400]])
    np.testing.assert_array_equal(pixel(image, 1000, 400), STYLE.point_bgr)
    # through a Registration: the image point of the court point lands there too
    feet_px = LEFT_CAMERA.court_to_image([[1000, 400], [2000, 1000]])[0]
    image = MinimapAnnotator().render(registration(LEFT_CAMERA), feet_px, [3, 4])
    np.testing.assert_array_equal(pixel(image, 1000, 400), id_color(3))
    np.testing.assert_array_equal(pixel(image, 2000, 1000), id_color(4))


def test_five_annotate_calls_leave_a_trail_along_the_path():
    annotator = MinimapAnnotator(scale=0.6)  # 0.6 × 1000 px: the default 600 px minimap
    scene = np.zeros((560, 1000, 3), np.uint8)
    path = np.array([[800 + 100 * k, 200] for k in range(5)], float)
    feet_px = LEFT_CAMERA.court_to_image(path)[0]
    for k in range(5):
        out = annotator.annotate(scene, StubRegistration(LEFT_CAMERA), feet_px[k:k + 1], [1])
    inset = out[10:10 + 356, 1000 - 10 - 600:1000 - 10]  # top-right, pad 1 % of the width
    base = draw_minimap(camera=LEFT_CAMERA)
    assert annotator.tracked_ids == [1]
    for x in (850, 950, 1050, 1150):
        assert np.abs(pixel(inset, x, 200) - pixel(base, x, 200)).max() > 20, x
    np.testing.assert_array_equal(pixel(inset, 1200, 200), id_color(1))
    np.testing.assert_array_equal(pixel(inset, 1000, 600), pixel(base, 1000, 600))


def test_ids_absent_for_more_than_the_trail_length_are_dropped():
    annotator = MinimapAnnotator(style=MinimapStyle(trail_frames=3))
    reg = StubRegistration(LEFT_CAMERA)
    feet = LEFT_CAMERA.court_to_image([[800, 200], [900, 300]])[0]
    annotator.render(reg, feet, [1, 2])
    for _ in range(3):
        annotator.render(reg, feet[:1], [1])
    assert annotator.tracked_ids == [1, 2]
    annotator.render(reg, feet[:1], [1])
    assert annotator.tracked_ids == [1]
    assert len(annotator._trails[1]) == 3  # at most trail_frames positions
    annotator.render(reg)  # no ids: nothing tracked, nothing new
    annotator.reset()
    assert annotator.tracked_ids == []


@pytest.mark.parametrize("position", ["top-left", "top-right", "bottom-left", "bottom-right"])
def test_annotate_insets_at_the_corner_and_leaves_the_scene_alone(position):
    rng = np.random.default_rng(0)
    scene = rng.integers(0, 255, (540, 960, 3), dtype=np.uint8)
    before = scene.copy()
    out = MinimapAnnotator(position=position, scale=0.3).annotate(
        scene, registration(LEFT_CAMERA))
    np.testing.assert_array_equal(scene, before)
    assert out.shape == scene.shape and out.dtype == np.uint8
    top, left = position.startswith("top"), position.endswith("left")
    rows = slice(20, 60) if top else slice(480, 520)
    cols = slice(20, 60) if left else slice(900, 940)
    assert (out[rows, cols] != scene[rows, cols]).any()
    far_rows = slice(480, 540) if top else slice(0, 60)
    far_cols = slice(900, 960) if left else slice(0, 60)
    np.testing.assert_array_equal(out[far_rows, far_cols], scene[far_rows, far_cols])
    changed = np.argwhere((out != scene).any(axis=2))
    assert changed[:, 1].max() - changed[:, 1].min() + 1 == round(0.3 * 960)


def test_a_fallback_draws_the_court_only_with_a_caption():
    annotator = MinimapAnnotator()
    feet_px = LEFT_CAMERA.court_to_image([[1000, 400]])[0]
    image = annotator.render(registration(LEFT_CAMERA, status="fallback"), feet_px, [1])
    np.testing.assert_array_equal(image, draw_minimap(caption="no camera"))
    assert not (image == draw_minimap()).all()  # the caption shows
    assert annotator.tracked_ids == []


def test_bad_shapes_raise_input_errors_naming_the_argument():
    with pytest.raises(InputError, match=r"points_cm.*\(3, 3\)"):
        court_to_minimap(np.zeros((3, 3)))
    with pytest.raises(InputError, match=r"ids.*\(1,\)"):
        draw_minimap(points_cm=np.zeros((2, 2)), ids=[1])
    annotator = MinimapAnnotator()
    scene = np.zeros((540, 960, 3), np.uint8)
    with pytest.raises(InputError, match=r"points_px.*\(4,\)"):
        annotator.annotate(scene, StubRegistration(LEFT_CAMERA), np.zeros(4))
    with pytest.raises(InputError, match=r"ids.*\(3,\)"):
        annotator.annotate(scene, StubRegistration(LEFT_CAMERA), np.zeros((2, 2)), [1, 2, 3])
    with pytest.raises(InputError, match=r"scene.*\(540, 960\)"):
        annotator.annotate(scene[..., 0], StubRegistration(LEFT_CAMERA))
    with pytest.raises(InputError, match="position"):
        MinimapAnnotator(position="middle")
    with pytest.raises(InputError, match="trail_frames"):
        MinimapStyle(trail_frames=0)
