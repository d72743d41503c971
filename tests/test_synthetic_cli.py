"""``kalicalib render`` end to end, and the Kaggle instants layout it writes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kalicalib.challenge import read_ground_truth, write_ground_truth
from kalicalib.cli import main
from kalicalib.datasets.dsr import list_views, read_calibration
from kalicalib.files import read_image
from kalicalib.synthetic import PoseSampler, SyntheticRenderer
from kalicalib.synthetic.instants import INSTANTS_FILE


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("render")
    assert main(["render", "--random", "3", "--out", str(out), "--seed", "5", "--size",
                 "320x180", "--write-instants", "--quiet"]) == 0
    return out


def test_render_writes_images_and_ground_truth_in_order(rendered):
    size, cameras = read_ground_truth(rendered / "ground_truth.json")
    assert size == (320, 180) and len(cameras) == 3
    sampler = SyntheticRenderer(seed=5, size=(320, 180))
    for i, cam in enumerate(cameras):
        image = read_image(rendered / "images" / f"{i}.png")
        assert image.shape == (180, 320, 3)
        expected = sampler.view(i).camera
        assert np.allclose(cam.P, expected.P, rtol=1e-9, atol=1e-9)
        assert np.allclose(cam.kc, expected.kc)
    # the files are the renderer's frames, byte for byte after PNG decoding
    frame = SyntheticRenderer(seed=5, size=(320, 180)).frame(2)
    assert np.array_equal(read_image(rendered / "images" / "2.png"), frame.image)


def test_instants_are_read_back_with_identical_calibrations(rendered):
    root = rendered / "instants"
    instants = json.loads((root / INSTANTS_FILE).read_text())
    assert len(instants) == 2 and all(e["num_cameras"] == 2 for e in instants)
    views = list_views(root)
    assert len(views) == 4
    frames = json.loads((rendered / "frames.json").read_text())
    _, gt = read_ground_truth(rendered / "ground_truth.json")
    sampler = SyntheticRenderer(seed=5, size=(320, 180))
    for i, record in enumerate(views):
        raw = read_calibration(record.calibration_path)
        expected = sampler.view(i).raw
        for key in ("K", "R", "T", "kc"):
            assert np.array_equal(getattr(raw, key), getattr(expected, key)), key
        assert raw.image_size == expected.image_size
        image = read_image(record.image_path)
        assert image.shape[:2] == expected.image_size[::-1]
        if i < len(frames):  # each view is the raw camera through its recorded crop
            A = np.array(frames[i]["raw_to_view"]).reshape(3, 3)
            assert np.allclose(raw.transformed(A, (320, 180)).P, gt[i].P, rtol=1e-9)


def test_render_from_a_pose_file(tmp_path):
    cameras = [PoseSampler(seed=9).view(i).camera for i in range(2)]
    poses = tmp_path / "poses.json"
    write_ground_truth(poses, cameras)
    out = tmp_path / "out"
    assert main(["render", "--poses", str(poses), "--out", str(out), "--size", "480x270",
                 "--no-distortion", "--write-instants", "--quiet"]) == 0
    size, back = read_ground_truth(out / "ground_truth.json")
    assert size == (480, 270) and len(back) == 2
    for cam, src in zip(back, cameras):
        scaled = src.scaled(0.5)
        assert np.allclose(cam.P, scaled.P, rtol=1e-9)
        assert not cam.has_distortion
    # pool poses have no raw frame: the instants hold the views themselves
    views = list_views(out / "instants")
    assert len(views) == 2
    for record, cam in zip(views, back):
        written = read_calibration(record.calibration_path)
        assert np.array_equal(written.P, cam.P) and written.image_size == (480, 270)
        assert read_image(record.image_path).shape == (270, 480, 3)


def test_render_multiplies_a_pose_file(tmp_path):
    cameras = [PoseSampler(seed=9).view(i).camera for i in range(2)]
    poses = tmp_path / "poses.json"
    write_ground_truth(poses, cameras)
    out = tmp_path / "out"
    assert main(["render", "--poses", str(poses), "--out", str(out), "--size", "320x180",
                 "--repeat", "3", "--flip", "--rezoom", "0.8,1.25", "--quiet"]) == 0
    _, back = read_ground_truth(out / "ground_truth.json")
    assert len(back) == 6
    # copies of one pose differ (mirrored or re-cropped), all keep the court in view
    assert len({np.round(c.P / c.P[2, 3], 6).tobytes() for c in back}) == 6


@pytest.mark.parametrize("argv, message", [
    (["--random", "0"], "--random"),
    (["--random", "2", "--flip"], "--poses only"),
    (["--poses", "p.json", "--rezoom", "1.2"], "--rezoom"),
    (["--poses", "missing.json"], "missing.json"),
    (["--random", "2", "--size", "big"], "--size"),
])
def test_render_input_errors_are_one_line(tmp_path, capsys, argv, message):
    assert main(["render", *argv, "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err
    assert not (tmp_path / "o" / "ground_truth.json").exists()


class _FailingPoses:
    """A pose source whose second view cannot be made (as a degenerate pose would)."""

    def __init__(self):
        self.inner = PoseSampler(seed=4, size=(160, 96))

    def view(self, index, epoch=0):
        from kalicalib.errors import DegenerateGeometryError

        if index == 1:
            raise DegenerateGeometryError("pose 1: camera on the floor plane")
        return self.inner.view(index, epoch)


def test_a_failing_frame_is_recorded_and_the_rest_written(tmp_path):
    from kalicalib.jobs.render import render_dataset

    renderer = SyntheticRenderer(seed=4, size=(160, 96), poses=_FailingPoses())
    summary = render_dataset(tmp_path, renderer, 3, instants=True, progress=False)
    assert summary == {"frames": 2, "failures": 2, "out": str(tmp_path)}
    failures = json.loads((tmp_path / "failures.json").read_text())
    assert failures == [{"index": 1, "error": "pose 1: camera on the floor plane"},
                        {"instant": 0, "error": "pose 1: camera on the floor plane"}]
    assert [v.timestamp for v in list_views(tmp_path / "instants")] == [1_600_000_002_000] * 2
    _, cameras = read_ground_truth(tmp_path / "ground_truth.json")
    assert len(cameras) == 2 and sorted(p.name for p in (tmp_path / "images").iterdir()) == [
        "0.png", "1.png"]
    frames = json.loads((tmp_path / "frames.json").read_text())
    assert [f["index"] for f in frames] == [0, 2]
    assert np.allclose(cameras[1].P, renderer.view(2).camera.P)
