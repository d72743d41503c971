"""FIBA, NBA and NCAA courts end to end: markings, grids, rendering, registration, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import cv2
import numpy as np
import pytest

from kalicalib.challenge import read_ground_truth
from kalicalib.court import COURTS, FEET_CM, FIBA, NBA, NCAA, PAPER_GRID, court_markings_cm, court_named
from kalicalib.datasets.augment import NO_AUGMENT, AugmentConfig, Augmenter, StyleRandomizer
from kalicalib.datasets.targets import frame_targets, project_keypoints
from kalicalib.datasets.training import TrainingDataset
from kalicalib.errors import InputError
from kalicalib.metric import per_image_errors_cm
from kalicalib.registration import Registrar, register_heatmaps
from kalicalib.synthetic import SyntheticRenderer
from kalicalib.synthetic.instants import write_instants
from kalicalib.synthetic.source import SyntheticFrames
from kalicalib.training.config import config_from_dict
from kalicalib.training.data import make_sources
from kalicalib.views import recentred

SIZE = (960, 540)
ALL = [FIBA, NBA, NCAA]
CLI = [sys.executable, "-c", "import sys; from kalicalib.cli import main; sys.exit(main())"]


@pytest.mark.parametrize("court", ALL, ids=lambda c: c.name)
def test_markings_and_grid_lie_inside_the_boundary(court):
    L, W = court.length_cm, court.width_cm
    for name, line in court_markings_cm(court).items():
        assert line[:, 0].min() >= -1e-6 and line[:, 0].max() <= L + 1e-6, name
        assert line[:, 1].min() >= -1e-6 and line[:, 1].max() <= W + 1e-6, name
    grid = replace(PAPER_GRID, court=court)
    xy = grid.grid_points_cm
    assert xy[:, 0].min() == 0 and xy[:, 0].max() == pytest.approx(L)
    assert xy[:, 1].min() == 0 and xy[:, 1].max() == pytest.approx(W)
    assert grid.n_channels == PAPER_GRID.n_channels  # one network serves every court


def _point_set(court, mirror):
    points = np.concatenate([p[:, :2] for p in court_markings_cm(court).values()])
    if mirror == "x":
        points = np.column_stack([court.length_cm - points[:, 0], points[:, 1]])
    elif mirror == "y":
        points = np.column_stack([points[:, 0], court.width_cm - points[:, 1]])
    return points


@pytest.mark.parametrize("court", ALL, ids=lambda c: c.name)
@pytest.mark.parametrize("mirror", ["x", "y"])
def test_markings_are_mirror_symmetric(court, mirror):
    """Every marking point has a marking point at its mirror image (within 6 cm: the arcs are
    sampled every ≤ 10 cm), across the centre line and across the long axis."""
    ours, mirrored = _point_set(court, None), _point_set(court, mirror)
    d = np.linalg.norm(mirrored[:, None, :] - ours[None, :, :], axis=2).min(axis=1)
    assert d.max() < 6.0


def test_court_dimensions_follow_the_rule_books():
    m = court_markings_cm(NBA)
    key = m["restricted_area_left"][:, :2]
    assert np.ptp(key[:, 0]) == pytest.approx(19 * FEET_CM) and np.ptp(key[:, 1]) == pytest.approx(16 * FEET_CM)
    corner = m["three_point_line_left"][0, :2]
    assert corner[1] == pytest.approx(3 * FEET_CM)  # 22 ft from the basket in the corners
    assert "inner_circle" in m and "sideline_mark_far_left" in m
    mark = m["sideline_mark_far_left"][:, :2]
    assert mark[:, 0].tolist() == pytest.approx([28 * FEET_CM] * 2)
    assert np.ptp(mark[:, 1]) == pytest.approx(3 * FEET_CM)
    n = court_markings_cm(NCAA)
    assert np.ptp(n["restricted_area_left"][:, 1]) == pytest.approx(12 * FEET_CM)
    arc = n["three_point_line_left"][1:-1, :2]
    r = np.linalg.norm(arc - [NCAA.basket_from_baseline_cm, NCAA.width_cm / 2], axis=1)
    assert np.allclose(r, 675.0)
    # the corner: 21 ft 8 in from the basket's centre
    assert NCAA.width_cm / 2 - n["three_point_line_left"][0, 1] == pytest.approx((21 + 8 / 12) * FEET_CM)
    assert "inner_circle" not in n


def test_unknown_court_names_the_known_ones():
    with pytest.raises(InputError, match="fiba, nba, ncaa"):
        court_named("wnba")
    result = subprocess.run([*CLI, "predict", "x.png", "--out", "o",
                             "--court", "wnba"], capture_output=True, text=True)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and all(name in lines[0] for name in COURTS)


@pytest.fixture(scope="module")
def val_cameras(dsr_val_path):
    return read_ground_truth(dsr_val_path)[1][::3]


@pytest.mark.parametrize("court", [NBA, NCAA], ids=lambda c: c.name)
def test_oracle_heatmaps_register_each_court_under_2_cm(val_cameras, court):
    """The real poses moved to face the court's centre; ground-truth heatmaps of that
    court's grid → the camera in its frame."""
    grid = replace(PAPER_GRID, court=court)
    cameras = [recentred(c, court) for c in val_cameras]
    cameras = [c for c in cameras if project_keypoints(c, grid, SIZE)[1][: grid.n_grid].sum() >= 4]
    regs = [register_heatmaps(frame_targets(c, grid, SIZE)["target"], grid, SIZE) for c in cameras]
    errors = per_image_errors_cm(np.array([r.camera.P for r in regs]),
                                 np.array([c.P for c in cameras]), *SIZE)
    assert len(cameras) > 45 and all(r.status == "ok" for r in regs)
    assert errors.mean() < 2.0
    assert all(r.court == court for r in regs)
    # the same heatmaps read as a FIBA court put the camera in the wrong frame
    fiba = [register_heatmaps(frame_targets(c, grid, SIZE)["target"], PAPER_GRID, SIZE)
            for c in cameras[:10]]
    wrong = per_image_errors_cm(np.array([r.camera.P for r in fiba]),
                                np.array([c.P for c in cameras[:10]]), *SIZE)
    assert wrong.mean() > 10 * errors[:10].mean()


def test_nba_frames_draw_the_nba_court_and_their_targets():
    frame = SyntheticFrames(2, seed=4, court=NBA)[0]
    assert frame.court is NBA
    grid = replace(PAPER_GRID, court=NBA)
    nba_px, _ = project_keypoints(frame.camera, grid, SIZE)
    fiba_px, _ = project_keypoints(frame.camera, PAPER_GRID, SIZE)
    assert np.nanmax(np.linalg.norm(nba_px - fiba_px, axis=1)) > 5  # the grids differ


class _OracleNetwork:
    """Returns log ground-truth heatmaps of one camera for the registrar's court."""

    def __init__(self, camera, grid, size):
        self.target = frame_targets(camera, grid, size)["target"]

    def __call__(self, x):
        return np.log(np.clip(self.target, 1e-6, 1))[None].astype(np.float32)


def test_registrar_for_court_registers_an_nba_render_in_the_nba_frame():
    frame = SyntheticFrames(2, seed=4, court=NBA, size=SIZE)[1]
    grid = replace(PAPER_GRID, court=NBA)
    base = Registrar(_OracleNetwork(frame.camera, grid, SIZE), PAPER_GRID, SIZE)
    registrar = base.for_court("nba")
    assert registrar.grid.court is NBA and not registrar.court_trained
    reg = registrar.register(frame.image)
    assert reg.ok and reg.court is NBA and reg.to_dict()["court"] == "nba"
    error = per_image_errors_cm(reg.camera.P[None], frame.camera.P[None], *SIZE)[0]
    assert error < 2.0
    # image_to_court answers in NBA court cm: the grid points seen come back where they are
    px, ok = frame.camera.court_to_image(grid.grid_points_cm)
    inside = ok & (px[:, 0] >= 0) & (px[:, 0] < SIZE[0]) & (px[:, 1] >= 0) & (px[:, 1] < SIZE[1])
    assert inside.sum() >= 4
    back = reg.image_to_court(px[inside])
    assert np.abs(back - grid.grid_points_cm[inside]).max() < 5.0


def test_predict_court_nba_writes_nba_registrations(tmp_path):
    """The CLI end to end with the bundled model: court nba in every record, and a note that
    the weights were not trained on it when they were not."""
    frame = SyntheticFrames(1, seed=8, court=NBA, size=SIZE)[0]
    cv2.imwrite(str(tmp_path / "nba.png"), frame.image)
    result = subprocess.run([*CLI, "predict", str(tmp_path / "nba.png"),
                             "--out", str(tmp_path / "out"), "--court", "nba", "--quiet",
                             "--backend", "torch"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    record = json.loads((tmp_path / "out" / "nba.json").read_text())
    assert record["court"] == "nba"
    trained = Registrar.from_checkpoint(backend="torch").trained_courts
    assert ("nba" in trained) == ("not trained" not in result.stderr and "trained on" not in result.stderr)


def test_training_mixes_courts_and_each_frame_gets_its_own_courts_targets():
    config = config_from_dict({"input_size": [320, 180], "seed": 3, "data": {"synthetic": {
        "train_frames": 12, "val_frames": 0, "arena_pool": 2,
        "courts": {"fiba": 0.5, "nba": 0.25, "ncaa": 0.25}}}}, "test")
    assert config.meta()["courts"] == ["fiba", "nba", "ncaa"]
    train, _ = make_sources(config, synthetic=True)
    dataset = TrainingDataset(train, config.grid, config.input_size, NO_AUGMENT, seed=3)
    seen = set()
    for i in range(len(train)):
        frame = train[i]
        seen.add(frame.court.name)
        item = dataset.sample(i)
        grid = replace(config.grid, court=frame.court)
        expected, _ = project_keypoints(item["camera"], grid, config.input_size)
        np.testing.assert_allclose(item["keypoints_px"], expected, atol=1e-6, equal_nan=True)
    assert seen == {"fiba", "nba", "ncaa"}


def test_a_flip_mirrors_the_frames_own_court():
    frame = SyntheticFrames(2, seed=6, court=NBA, size=SIZE)[0]
    grid = replace(PAPER_GRID, court=NBA)
    rng = np.random.default_rng(0)
    while True:  # the first draw that flips
        state = rng.bit_generator.state
        if rng.random() < 0.5:
            break
    rng.bit_generator.state = state
    _, flipped, did = Augmenter(AugmentConfig(color_jitter=False, flip_probability=1.0))(
        frame.image, frame.camera, rng, frame.court)
    assert did
    before, ok = project_keypoints(frame.camera, grid, SIZE)
    after, _ = project_keypoints(flipped, grid, SIZE)
    perm = grid.mirror_permutation
    seen = ok[perm] & np.isfinite(after[:, 0])
    assert seen.sum() >= 4
    mirrored_u = SIZE[0] - 1 - before[perm, 0]
    np.testing.assert_allclose(after[seen, 0], mirrored_u[seen], atol=1e-4)


def test_style_randomisation_is_seeded_and_changes_the_look():
    image = SyntheticFrames(1, seed=2, size=(320, 180))[0].image
    style = StyleRandomizer()
    outputs = [style(image, np.random.default_rng(s)) for s in (1, 1, 2, 3, 4, 5)]
    assert np.array_equal(outputs[0], outputs[1])
    assert any(not np.array_equal(o, image) for o in outputs)
    assert all(o.shape == image.shape and o.dtype == np.uint8 for o in outputs)


def test_instants_of_an_nba_render_name_their_rules(tmp_path):
    renderer = SyntheticRenderer(seed=1, size=(320, 180), court=NBA)
    instants = write_instants(tmp_path, renderer, 2, progress=False)
    assert [i["rule_type"] for i in instants] == ["NBA"]
