"""``kalicalib video --corrections``: a shot registered wrong everywhere (its keyframes
forced 3 m off) is brought back by one frame corrected through ``kalicalib review``'s API."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the review extra is not installed")
pytest.importorskip("httpx", reason="the review extra is not installed")

from fastapi.testclient import TestClient  # noqa: E402
from review_fixtures import true_landmarks  # noqa: E402

from kalicalib.challenge import read_ground_truth, read_predictions_P  # noqa: E402
from kalicalib.cli import main  # noqa: E402
from kalicalib.jobs import video as video_job  # noqa: E402
from kalicalib.metric import per_image_errors_cm  # noqa: E402
from kalicalib.review.app import create_app  # noqa: E402
from kalicalib.synthetic.sequence import SequenceConfig, write_sequence  # noqa: E402
from kalicalib.video.registrar import VideoRegistrar  # noqa: E402

CONFIG = SequenceConfig(n_frames=60, size=(480, 270), n_shots=2, min_shot_frames=25, players=4)
SHIFT_CM = 300.0
ONLINE_SETTLE_FRAMES = 3  # frames after a correction the online follower may take to settle


class _Wrong:
    """A keyframe registrar whose registrations of the frames in ``bad`` are 3 m off."""

    def __init__(self, inner, bad, current):
        self.inner, self.bad, self.current = inner, bad, current

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def register(self, image):
        reg = self.inner.register(image)
        if self.current[0] in self.bad and reg.ok:
            H = reg.homography_court_to_image @ np.array([[1, 0, SHIFT_CM], [0, 1, 0],
                                                          [0, 0, 1.0]])
            reg = dataclasses.replace(reg, homography_court_to_image=H / H[2, 2])
        return reg


@pytest.fixture()
def wrong_second_shot(monkeypatch, tmp_path):
    seq = tmp_path / "seq"
    write_sequence(seq, 6, CONFIG, progress=False)
    shots = np.array([f["shot"] for f in json.loads((seq / "sequence.json").read_text())
                      ["frames"]])
    bad = set(np.flatnonzero(shots == 1).tolist())
    original = VideoRegistrar.from_checkpoint.__func__

    def wrong(cls, *args, **kwargs):
        video = original(cls, *args, **kwargs)
        current = [-1]
        video.registrar = _Wrong(video.registrar, bad, current)
        video._one_pass = _Wrong(video._one_pass, bad, current)
        run = video.run

        def tapped(frames, *a, **k):
            def seen():
                for frame in frames:
                    current[0] = frame.index
                    yield frame
            return run(seen(), *a, **k)
        video.run = tapped
        return video
    monkeypatch.setattr(VideoRegistrar, "from_checkpoint", classmethod(wrong))
    return seq, shots, read_ground_truth(seq / "ground_truth.json")[1]


def _shot_errors(out, truth, shots):
    P = read_predictions_P(out / "predictions.json")
    errors = per_image_errors_cm(P, np.stack([c.P for c in truth]), *CONFIG.size)
    return errors[shots == 0].mean(), errors[shots == 1].mean(), errors


def test_one_corrected_frame_brings_back_a_wrong_shot(wrong_second_shot, tmp_path):
    seq, shots, truth = wrong_second_shot
    wrong = tmp_path / "wrong"
    video_job.video(seq / "sequence.mp4", wrong, progress=False)
    good, bad, _ = _shot_errors(wrong, truth, shots)
    assert bad > 20 * good  # the forced error took hold

    frame = int(np.median(np.flatnonzero(shots == 1)))
    names, court, px = true_landmarks(truth[frame], CONFIG.size)
    with TestClient(create_app(wrong, compute_alignment=False)) as client:
        saved = client.post("/api/corrections", json={
            "frame": frame, "court_points_cm": court.tolist(), "image_points_px": px.tolist(),
            "landmarks": names})
    assert saved.status_code == 200, saved.text

    fixed = tmp_path / "fixed"
    video_job.video(seq / "sequence.mp4", fixed, progress=False,
                    corrections_path=wrong / "corrections.json")
    good_after, bad_after, errors = _shot_errors(fixed, truth, shots)
    assert abs(good_after - good) < 1e-6  # the other shot is untouched
    assert bad_after <= 2 * good_after, (bad_after, good_after)
    lines = [json.loads(line) for line in (fixed / "cameras.jsonl").read_text().splitlines()]
    assert lines[frame]["source"] == "corrected" and errors[frame] < 0.05
    summary = json.loads((fixed / "summary.json").read_text())
    assert summary["sources"]["corrected"] == 1

    online = tmp_path / "online"  # causal: the correction counts from its frame on
    video_job.video(seq / "sequence.mp4", online, mode="online", progress=False,
                    corrections_path=wrong / "corrections.json")
    _, _, errors = _shot_errors(online, truth, shots)
    after = (np.arange(len(shots)) > frame) & (shots == 1)
    # the line follower carries the camera's image motion across the correction, so the
    # first frames after it settle (a few cm against the shot's 3 m); then as good as offline
    settled = after & (np.arange(len(shots)) > frame + ONLINE_SETTLE_FRAMES)
    assert errors[frame] < 0.05 and errors[after].max() < 0.05 * SHIFT_CM
    assert errors[settled].mean() <= 2 * good_after


def _corrections(tmp_path, court="fiba", kind="video", size=(480, 270)):
    from kalicalib.camera import Camera
    from kalicalib.challenge import camera_to_entry

    camera = Camera.look_at([1400, 3000, -1000], [900, 750, 0], 600, size)
    path = tmp_path / "corrections.json"
    path.write_text(json.dumps({"format": "kalicalib-corrections", "version": 1,
                                "court": court, "source": {"kind": kind},
                                "corrections": [{"frame": 3, "camera": camera_to_entry(camera),
                                                 "image_size": list(size),
                                                 "court_points_cm": [],
                                                 "image_points_px": []}]}))
    return path


@pytest.mark.parametrize("kwargs, words", [
    ({"court": "nba"}, "corrections of a nba court"),
    ({"kind": "predict"}, "not of a video"),
    ({"size": (960, 540)}, "was corrected at (960, 540)"),
])
def test_corrections_that_do_not_fit_the_video(tmp_path, capsys, kwargs, words):
    seq = tmp_path / "seq"
    write_sequence(seq, 3, SequenceConfig(n_frames=4, size=(480, 270), n_shots=1,
                                          min_shot_frames=4, players=0), progress=False)
    path = _corrections(tmp_path, **kwargs)
    assert main(["video", str(seq / "sequence.mp4"), "--out", str(tmp_path / "o"),
                 "--corrections", str(path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert words in err and "corrections.json" in err and err.count("\n") == 1
    assert not (tmp_path / "o" / "cameras.jsonl").exists()
