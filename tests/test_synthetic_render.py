"""The synthetic renderer: line alignment with the ground truth, determinism, occlusion."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from kalicalib.court import court_markings_cm
from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer
from kalicalib.synthetic.render import render_frame
from kalicalib.viz.overlay import project_polyline

SIZE = (640, 360)


def _bilinear(image: np.ndarray, pts: np.ndarray) -> np.ndarray:
    x = pts[:, 0].astype(np.float32).reshape(1, -1)
    y = pts[:, 1].astype(np.float32).reshape(1, -1)
    return cv2.remap(image, x, y, cv2.INTER_LINEAR).reshape(-1, 3).astype(float)


def _line_width_px(camera, pixels: np.ndarray, width_cm: float) -> np.ndarray:
    """Upper bound of a floor line's image width at ``pixels``: ``width_cm`` times the largest
    stretch of the floor→image map there (1 cm steps in court x and y)."""
    floor, ok = camera.image_to_floor(pixels)
    floor[~ok] = 0.0
    steps = [camera.court_to_image(floor + d)[0] for d in ([1.0, 0.0], [0.0, 1.0])]
    jac = np.stack([s - camera.court_to_image(floor)[0] for s in steps], axis=2)  # (N, 2, 2)
    stretch = np.linalg.norm(jac, ord=2, axis=(1, 2))
    return np.where(ok & np.isfinite(stretch), stretch * width_cm, np.inf)


def line_alignment(result, threshold: float = 25.0):
    """(samples, differing): unoccluded points along the projected court lines whose colour
    differs (max channel difference > threshold) from the floor beside them on both sides.

    "Beside" is 3 px beyond the line's half width (an upper bound from the camera) plus the
    motion blur length, which widens the lines.
    """
    w, h = result.camera.image_size
    blur = result.info["blur_px"]
    # the point and both sides must see the floor (occluders dilated by the blur)
    hidden = cv2.dilate(result.occlusion.astype(np.uint8), np.ones((3, 3), np.uint8),
                        iterations=2 + blur) > 0
    n = differ = 0
    for polyline in court_markings_cm().values():
        for piece in project_polyline(result.camera, polyline, (w, h), step_cm=25.0):
            if len(piece) < 3:
                continue
            tangent = np.gradient(piece, axis=0)
            norm = np.linalg.norm(tangent, axis=1, keepdims=True)
            keep = norm[:, 0] > 1e-6
            keep &= np.all((piece >= 0) & (piece <= np.array([w - 1, h - 1])), axis=1)
            if not keep.any():
                continue
            p = piece[keep]
            normal = np.column_stack([-tangent[keep, 1], tangent[keep, 0]]) / norm[keep]
            offset = 0.5 * _line_width_px(result.camera, p, result.info["line_width_cm"])
            offset = (offset + 3.0 + blur)[:, None]
            a, b = p + offset * normal, p - offset * normal
            inside = np.all((np.minimum(a, b) >= 1) & (np.maximum(a, b) <= [w - 2, h - 2]),
                            axis=1)
            for q in (p, a, b):
                qi = np.clip(np.round(q).astype(int), 0, [w - 1, h - 1])
                inside &= ~hidden[qi[:, 1], qi[:, 0]]
            p, a, b = p[inside], a[inside], b[inside]
            if not len(p):
                continue
            on, left, right = (_bilinear(result.image, q) for q in (p, a, b))
            d = np.minimum(np.abs(on - left).max(axis=1), np.abs(on - right).max(axis=1))
            n += len(p)
            differ += int((d > threshold).sum())
    return n, differ


@pytest.fixture(scope="module")
def renderer():
    return SyntheticRenderer(seed=7, size=SIZE)


def test_rendered_lines_align_with_the_ground_truth_camera(renderer):
    """Acceptance 2: ≥ 95 % of unoccluded samples along the projected lines differ from the
    floor beside them; frames with lens distortion are included."""
    total = differing = 0
    distorted = 0
    for i in range(10):
        result = renderer.frame(i)
        distorted += result.camera.has_distortion
        n, d = line_alignment(result)
        total += n
        differing += d
    assert distorted >= 2, "the sample should include distorted frames"
    assert total > 500
    assert differing / total >= 0.95, f"{differing}/{total} line samples stand out"


def test_a_wrong_camera_fails_the_alignment_check(renderer):
    """The check can fail: shifting the camera by a few pixels breaks alignment."""
    total = differing = 0
    for i in range(4):
        result = renderer.frame(i)
        shifted = result.camera.cropped(-6.0, 0.0, result.camera.image_size)
        result.camera = shifted
        n, d = line_alignment(result)
        total, differing = total + n, differing + d
    assert differing / total < 0.8


def test_same_seed_gives_identical_bytes():
    a = SyntheticRenderer(seed=3, size=(320, 180))
    b = SyntheticRenderer(seed=3, size=(320, 180))
    for i in (0, 1, 5):
        fa, fb = a.frame(i), b.frame(i)
        assert fa.image.tobytes() == fb.image.tobytes()
        assert np.array_equal(fa.camera.P, fb.camera.P)
    # access order does not matter (pure function of the index), other seeds differ
    assert b.frame(0).image.tobytes() == a.frame(0).image.tobytes()
    c = SyntheticRenderer(seed=4, size=(320, 180))
    assert c.frame(0).image.tobytes() != a.frame(0).image.tobytes()


def test_frames_of_an_instant_share_the_scene():
    r = SyntheticRenderer(seed=1, size=(320, 180))
    v0, v1 = r.view(0), r.view(1)
    assert v0.instant == v1.instant == 0 and (v0.camera_index, v1.camera_index) == (0, 1)
    # both cameras look at opposite halves from (nearly) the same place
    assert np.linalg.norm(v0.raw.C - v1.raw.C) < 100
    assert v0.raw.R[2, 0] < 0 < v1.raw.R[2, 0]
    assert r.arena_key(0) == r.arena_key(1 // 2)


def test_plain_floor_is_occluded_only_off_the_floor():
    """With every group off, the occlusion mask is exactly where pixels miss the floor plane
    (above the horizon), so the mask the alignment test trusts is not over-generous."""
    r = SyntheticRenderer(seed=2, size=(320, 180), appearance=AppearanceConfig.plain())
    result = r.frame(0)
    w, h = result.camera.image_size
    xx, yy = np.meshgrid(np.arange(w), np.arange(h))
    _, on_floor = result.camera.image_to_floor(np.stack([xx.ravel(), yy.ravel()], 1).astype(float))
    on_floor = on_floor.reshape(h, w)
    far = cv2.dilate((on_floor != ~result.occlusion).astype(np.uint8), None)
    assert (on_floor == ~result.occlusion).mean() > 0.99
    assert not result.occlusion[on_floor].any() or far.mean() < 0.02


def test_players_occlude_the_floor():
    on = SyntheticRenderer(seed=5, size=(320, 180), appearance=AppearanceConfig(
        stands=False, boards=False, backboards=False, score_bar=False, lens_distortion=False))
    hidden = [on.frame(i).occlusion.mean() for i in range(6)]
    players = [len(on.players(on.arena(on.arena_key(i // 2)), i // 2)) for i in range(6)]
    assert any(p > 0 for p in players)
    off = SyntheticRenderer(seed=5, size=(320, 180), appearance=AppearanceConfig.plain())
    base = [off.frame(i).occlusion.mean() for i in range(6)]
    assert sum(hidden) > sum(base)


def test_render_frame_needs_an_image_size(renderer):
    from kalicalib.errors import DegenerateGeometryError

    view = renderer.view(0)
    camera = view.camera
    bare = type(camera)(K=camera.K, R=camera.R, T=camera.T)
    arena = renderer.arena(renderer.arena_key(0))
    with pytest.raises(DegenerateGeometryError, match="image_size"):
        render_frame(bare, arena, [], np.random.default_rng(0), AppearanceConfig())


@pytest.mark.parametrize("group", [f.name for f in dataclasses.fields(AppearanceConfig)
                                   if f.type in ("bool", bool)])
def test_each_appearance_group_can_be_switched_off(group):
    r = SyntheticRenderer(seed=1, size=(160, 96), appearance=AppearanceConfig(**{group: False}))
    on = SyntheticRenderer(seed=1, size=(160, 96))
    frames = [r.frame(i) for i in range(2)]
    assert all(f.image.shape == (96, 160, 3) for f in frames)
    # the poses do not depend on the appearance
    assert np.array_equal(frames[1].camera.P, on.frame(1).camera.P)
