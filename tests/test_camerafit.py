"""The whole camera fitted to the floor's lines and the backboards (registration.camerafit)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from kalicalib.camera import Camera
from kalicalib.challenge import read_ground_truth
from kalicalib.court import PAPER_GRID
from kalicalib.datasets.targets import frame_targets
from kalicalib.homography import PlanarCameras
from kalicalib.registration import (RegistrationConfig, backboards, calibrate, postprocess,
                                    register_heatmaps)
from kalicalib.registration.calibrate import CameraConfig, Observations, estimate_camera
from kalicalib.registration.camerafit import fit_free, project, project_with_jacobian
from kalicalib.registration.lens import LensConfig, LensEstimate
from kalicalib.registration.offfloor import offfloor_samples_cm
from kalicalib.registration.refine import LineSearch, line_samples_cm
from kalicalib.synthetic import SyntheticRenderer


@pytest.fixture(scope="module")
def val_cameras(dsr_val_path):
    return read_ground_truth(dsr_val_path)[1]


def test_the_projection_jacobian_matches_finite_differences():
    R = cv2.Rodrigues(np.array([1.2, 0.1, -0.2]))[0]
    C, f, pp = np.array([1400.0, -1500.0, -800.0]), 1500.0, np.array([480.0, 270.0])
    X = np.random.default_rng(0).uniform([0, 0, -400], [2800, 1500, 0], (6, 3))
    uv, _, Ju, Jv = project_with_jacobian(f, pp, R, C, X)
    for k in range(9):
        d = np.zeros(9)
        d[k] = 1e-6
        moved = project(f * np.exp(d[0]), pp + d[1:3], cv2.Rodrigues(d[3:6])[0] @ R, C + d[6:9],
                        X)[0]
        numeric = (moved - uv) / 1e-6
        assert np.allclose(numeric[:, 0], Ju[:, k], rtol=1e-4, atol=1e-3), k
        assert np.allclose(numeric[:, 1], Jv[:, k], rtol=1e-4, atol=1e-3), k


class ExactEvidence:
    """Backboard samples whose ridges lie exactly where ``truth`` projects them (two
    orthogonal normals per sample: a full point)."""

    def __init__(self, truth: Camera):
        X = np.concatenate([x for x, _ in offfloor_samples_cm()])
        uv, ok = truth.world_to_image(X)
        w, h = truth.image_size
        ok &= (uv[:, 0] > 0) & (uv[:, 0] < w) & (uv[:, 1] > 0) & (uv[:, 1] < h)
        self.X = np.repeat(X[ok], 2, axis=0)
        self.targets = np.repeat(uv[ok], 2, axis=0)
        self.normals = np.tile(np.eye(2), (int(ok.sum()), 1))

    def ridge_targets(self, uv, radius_px):
        index = np.flatnonzero(np.isfinite(uv).all(1))
        return index, self.targets[index], self.normals[index]


def _lines_of(camera: Camera, shift_px: float = 0.0):
    """The floor's line samples in view of ``camera``, their ridges where it puts them
    (moved ``shift_px`` along their normals)."""
    X, T = line_samples_cm()
    uv, ok = camera.court_to_image(X)
    w, h = camera.image_size
    ok &= (uv[:, 0] > 10) & (uv[:, 0] < w - 10) & (uv[:, 1] > 10) & (uv[:, 1] < h - 10)
    ahead, _ = camera.court_to_image(X[ok] + 10 * T[ok])
    tangent = ahead - uv[ok]
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return X[ok], uv[ok] + shift_px * normal, normal


def _wrong_member(truth: Camera, away_px: float) -> Camera:
    """The member of the true floor's family whose principal point is ``away_px`` off."""
    family = PlanarCameras(truth.floor_homography / truth.floor_homography[2, 2],
                           truth.image_size)
    t0 = family.nearest(truth.K[:2, 2])
    for t in np.linspace(t0, family.hi - 1e-6 * (family.hi - family.lo), 2000):
        if np.linalg.norm(family.principal_point(t) - truth.K[:2, 2]) >= away_px:
            return family.camera(t)
    raise AssertionError("no member that far")


def _square_pixels(camera: Camera) -> Camera:
    """``camera`` with square pixels and no skew (the real ones are off by up to 0.2 %)."""
    f = (camera.K[0, 0] + camera.K[1, 1]) / 2
    K = np.array([[f, 0, camera.K[0, 2]], [0, f, camera.K[1, 2]], [0, 0, 1.0]])
    return Camera(K=K, R=camera.R, T=camera.T, image_size=camera.image_size)


def test_exact_evidence_brings_a_wrong_member_back_to_the_true_camera(val_cameras):
    truth = _square_pixels(val_cameras[110])
    start = _wrong_member(truth, 40.0)
    fitted, cov = fit_free(start, *_lines_of(truth), ExactEvidence(truth))
    assert np.linalg.norm(fitted.K[:2, 2] - truth.K[:2, 2]) < 0.5
    assert abs(fitted.K[0, 0] / truth.K[0, 0] - 1) < 1e-3
    assert np.linalg.norm(fitted.C - truth.C) < 1.0
    assert cov is not None and cov.shape == (9, 9) and np.all(np.diag(cov) >= 0)


def test_a_fit_that_must_move_the_floor_lines_is_refused(val_cameras):
    truth = _square_pixels(val_cameras[110])
    start = _wrong_member(truth, 40.0)
    # the lines say the floor is 3 px away from where the start (and the backboards) put it
    assert fit_free(start, *_lines_of(truth, shift_px=3.0), ExactEvidence(truth)) is None
    assert fit_free(start, *[a[:10] for a in _lines_of(truth)], ExactEvidence(truth)) is None


def _stage_inputs(truth: Camera, index: int):
    """A render of ``truth``, its true floor, its ridge search and the observations the camera
    stage gets: the floor keypoints and the floor's line ridges."""
    image = SyntheticRenderer(seed=7).render_camera(truth, index).image
    H = truth.floor_homography / truth.floor_homography[2, 2]
    search = LineSearch(image)
    idx, points, normals, half = search.visible(H, 10)
    offsets, contrast = search.ridges(points, normals, half, 3.0)
    on = contrast >= search.config.min_contrast
    inl = np.flatnonzero(np.isfinite(frame_targets(truth, PAPER_GRID, truth.image_size)[
        "keypoints_px"][: PAPER_GRID.n_grid]).all(1))
    uv, _ = truth.court_to_image(PAPER_GRID.grid_points_cm[inl])
    obs = Observations(PAPER_GRID.grid_points_cm[inl], uv, lines_cm=search.X[idx][on],
                       lines_px=points[on] + offsets[on, None] * normals[on],
                       lines_normal=normals[on])
    return truth, H, search, obs


@pytest.fixture(scope="module")
def rendered_crop(val_cameras):
    """A held-out crop with a backboard (pose 110) and the camera stage's inputs."""
    return _stage_inputs(val_cameras[110], 110)


def test_the_camera_stage_fits_the_whole_camera_on_a_rendered_crop(rendered_crop):
    truth, H, search, obs = rendered_crop
    scan, _ = estimate_camera(H, truth.image_size, obs,
                              CameraConfig("free", joint_backboards=False), search)
    joint, provenance = estimate_camera(H, truth.image_size, obs, CameraConfig("free"), search)
    pp = provenance["principal_point_px"]
    assert "then the whole camera on them and the floor's lines (held at" in pp["source"]
    assert pp["std"] is not None and provenance["focal_px"]["std"] is not None
    error = (lambda c: np.linalg.norm(c.K[:2, 2] - truth.K[:2, 2]))
    assert error(joint) < error(scan), (error(joint), error(scan))
    # the camera released is a member of the floor's family: the floor (the metric) is kept
    assert np.allclose(joint.floor_homography / joint.floor_homography[2, 2], H, atol=1e-6)
    # without the floor's lines the scan's member is kept
    alone, provenance = estimate_camera(H, truth.image_size, Observations(obs.floor_cm,
                                                                          obs.floor_px),
                                        CameraConfig("free"), search)
    assert "floor's lines" not in provenance["principal_point_px"]["source"]
    assert np.allclose(alone.floor_homography / alone.floor_homography[2, 2], H, atol=1e-6)


def test_the_backboards_sigma_is_reported_wider_than_the_solvers(rendered_crop, monkeypatch):
    """The Gauss–Newton σ treats correlated ridge samples as independent; the stage reports it
    ``EVIDENCE_STD_SCALE`` times wider (calibrated on the pool crops, docs/MODEL.md)."""
    scale = backboards.EVIDENCE_STD_SCALE
    truth, H, search, obs = rendered_crop
    stds = []
    for factor in (1.0, scale):
        monkeypatch.setattr(backboards, "EVIDENCE_STD_SCALE", factor)
        _, provenance = estimate_camera(H, truth.image_size, obs, CameraConfig("free"), search)
        stds.append(np.array(provenance["principal_point_px"]["std"]))
    assert scale >= 2
    assert np.allclose(stds[1], scale * stds[0], rtol=1e-4)


def test_a_start_already_aligned_is_still_finished_on_the_backboards(val_cameras):
    """A crop whose principal point is the image centre: the centre member already aligns,
    so no member beats it by ``min_evidence_gain``; the evidence is in view and is used."""
    pose = val_cameras[43]  # its crop's principal point 383 px from the centre: moved there
    w, h = pose.image_size
    u, v = pose.K[:2, 2]
    truth, H, search, obs = _stage_inputs(pose.cropped(u - (w - 1) / 2, v - (h - 1) / 2,
                                                       (w, h)), 43)
    error = (lambda c: np.linalg.norm(c.K[:2, 2] - truth.K[:2, 2]))
    before, provenance = estimate_camera(H, truth.image_size, obs,
                                         CameraConfig("free", finish_aligned_above=1.01), search)
    assert provenance["principal_point_px"]["source"].startswith("assumed")
    after, provenance = estimate_camera(H, truth.image_size, obs, CameraConfig("free"), search)
    source = provenance["principal_point_px"]["source"]
    assert source.startswith("estimated: the backboard and rim lines"), source
    assert error(after) < 5.0, (error(after), error(before))
    assert np.allclose(after.floor_homography / after.floor_homography[2, 2], H, atol=1e-6)


def test_the_lens_test_normalises_by_the_camera_the_pinhole_stage_released(rendered_crop,
                                                                          monkeypatch):
    """k1 is relative to the focal length and centred on the principal point, so the camera
    the lens test normalises by decides the k1 — and the floor fitted with it. It is the one
    the pinhole stage releases (finished: aligned or jointly fitted), not the scan's member;
    with a k1 the camera is estimated again through the lens, and its principal point comes
    from the backboards again."""
    truth, H, search, obs = rendered_crop
    image = search.image[..., :3].astype(np.uint8)
    probs = frame_targets(truth, PAPER_GRID, truth.image_size)["target"]
    off = RegistrationConfig(lens=LensConfig(enabled=False))
    plain = register_heatmaps(probs, PAPER_GRID, truth.image_size, off, image_bgr=image)
    assert plain.camera_provenance["principal_point_px"]["source"].startswith("estimated")
    scanned = []
    scan = calibrate.scan
    monkeypatch.setattr(calibrate, "scan", lambda *a, **k: scanned.append(scan(*a, **k))
                        or scanned[-1])
    seen = []
    monkeypatch.setattr(postprocess, "estimate_k1", lambda search, H, K, config: seen.append(
        K.copy()) or LensEstimate(-0.001, None, 100, "estimated: a stand-in", H))
    bent = register_heatmaps(probs, PAPER_GRID, truth.image_size, image_bgr=image)
    assert len(seen) == 1 and np.array_equal(seen[0], plain.camera.K)
    member = scanned[0].evidence.family.camera(scanned[0].t)
    assert np.linalg.norm(member.K[:2, 2] - seen[0][:2, 2]) > 1.0  # the finish moved it
    assert bent.ok and bent.camera.kc[0] == -0.001 and len(scanned) == 2
    assert bent.camera_provenance["principal_point_px"]["source"].startswith(
        "estimated: the backboard and rim lines")
