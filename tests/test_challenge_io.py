import json

import numpy as np
import pytest

from kalicalib.camera import Camera
from kalicalib.challenge import (
    camera_to_entry,
    read_ground_truth,
    read_ground_truth_P,
    read_predictions_P,
    write_ground_truth,
    write_predictions,
)
from kalicalib.errors import InputError

SIZE = (960, 540)


def _cam(x=700.0):
    return Camera.look_at([1400, 3000, -1000], [x, 750, 0], 1200, SIZE)


def test_prediction_entries_have_the_evalai_keys():
    entry = camera_to_entry(_cam())
    for key, n in dict(T=3, K=9, kc=5, R=9, C=3, P=12, Pinv=12, Kinv=9).items():
        assert len(entry[key]) == n and all(isinstance(v, float) for v in entry[key])
    P = np.array(entry["P"]).reshape(3, 4)
    assert np.allclose(P @ np.array(entry["Pinv"]).reshape(4, 3), np.eye(3), atol=1e-9)


def test_predictions_round_trip_with_missing(tmp_path):
    cams = [_cam(600), None, _cam(900)]
    path = tmp_path / "predictions.json"
    write_predictions(path, cams)
    data = json.loads(path.read_text())
    assert data[1] == {} and len(data) == 3
    P = read_predictions_P(path)
    assert np.allclose(P[0], cams[0].P) and np.isnan(P[1]).all() and np.allclose(P[2], cams[2].P)


def test_ground_truth_round_trip(tmp_path):
    cams = [_cam(500), _cam(2300)]
    path = tmp_path / "gt.json"
    write_ground_truth(path, cams, SIZE)
    size, back = read_ground_truth(path)
    assert size == SIZE
    for a, b in zip(cams, back):
        assert np.allclose(a.P, b.P) and np.allclose(a.K, b.K)
    assert np.allclose(read_ground_truth_P(path)[1], np.stack([c.P for c in cams]))


def test_real_ground_truth_reads(dsr_val_path):
    size, cams = read_ground_truth(dsr_val_path)
    assert size == (960, 540) and len(cams) == 164
    assert all(c.image_size == (960, 540) for c in cams)


@pytest.mark.parametrize("content, message", [
    ("{not json", "not valid JSON"),
    ('{"a": 1}', "expected a JSON list"),
    ('[{"width": 960, "height": 540}]', "holds no views"),
    ('[{"width": 960, "height": 540}, {"P": [1, 2, 3]}]', "'P' must hold 12"),
    ('[{"width": 960, "height": 540}, 5]', "expected an object"),
    ('[{"width": 960, "height": 540}, {"K": [1]}]', "missing key 'P'"),
])
def test_malformed_ground_truth_names_the_file(tmp_path, content, message):
    path = tmp_path / "gt.json"
    path.write_text(content)
    with pytest.raises(InputError, match=message) as info:
        read_ground_truth_P(path)
    assert str(path) in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_ground_truth(tmp_path / "nope.json")


def test_failed_write_leaves_nothing(tmp_path):
    from kalicalib.files import write_json

    path = tmp_path / "predictions.json"
    with pytest.raises(TypeError):
        write_json(path, [{"P": [1.0] * 12}, object()])  # fails half-way through the dump
    assert list(tmp_path.iterdir()) == []
