import json

import numpy as np
import pytest

from kalicalib.challenge import read_ground_truth_P
from kalicalib.errors import InputError
from kalicalib.metric import (compare_paired, metric_points_px, pairwise_errors_cm, per_image_errors_cm,
                              summarize)

MEAN_H = np.array([[1.94421059e+03, -2.34553735e+02, 1.61330395e+02, -1.89485410e+06],
                   [-1.72322461e+01, 5.88543639e+02, 1.93678628e+03, 2.69150981e+05],
                   [4.89042879e-02, -8.25861073e-01, 4.17496411e-01, 2.73299170e+03]])


def test_official_reference_values(dsr_val_path):
    size, gt = read_ground_truth_P(dsr_val_path)
    assert size == (960, 540) and len(gt) == 164
    assert per_image_errors_cm(gt, gt).mean() == pytest.approx(0.0, abs=1e-6)
    missing = np.full_like(gt, np.nan)
    assert per_image_errors_cm(missing, gt).mean() == pytest.approx(828.11, abs=0.01)
    constant = np.broadcast_to(MEAN_H, gt.shape)
    assert per_image_errors_cm(constant, gt).mean() == pytest.approx(489.13, abs=0.01)
    none_list = [None] * len(gt)
    assert per_image_errors_cm(none_list, gt).mean() == pytest.approx(828.11, abs=0.01)


def test_metric_formula_by_hand():
    # Two "cameras" whose floor homographies are pure translations on the floor.
    gt = np.zeros((1, 3, 4))
    gt[0][:, [0, 1, 3]] = np.eye(3)
    pred = gt.copy()
    pred[0][:, [0, 1, 3]] = [[1, 0, -30], [0, 1, -40], [0, 0, 1]]  # floor shifted by (30, 40)
    # every metric point moves 50 cm: e = sqrt(6 * 50² / 18)
    assert per_image_errors_cm(pred, gt)[0] == pytest.approx(np.sqrt(6 * 2500 / 18))
    assert metric_points_px().tolist()[3] == [480, 270]


def test_pairwise_errors_match_the_official_metric(dsr_val_path):
    _, gt = read_ground_truth_P(dsr_val_path)
    P = gt[:12]
    E = pairwise_errors_cm(P)
    assert E.shape == (12, 12) and np.allclose(np.diag(E), 0.0, atol=1e-6)
    i, j = np.triu_indices(12, 1)
    assert np.allclose(E[i, j], per_image_errors_cm(P[i], P[j]), rtol=1e-9)
    assert np.allclose(E, E.T)
    singular = P.copy()
    singular[0] = 0.0
    assert np.isinf(pairwise_errors_cm(singular)[0]).all()


def test_length_mismatch_is_an_error():
    gt = np.tile(MEAN_H, (3, 1, 1))
    with pytest.raises(InputError, match="2 entries for 3"):
        per_image_errors_cm(gt[:2], gt)


def test_singular_prediction_scores_as_missing():
    gt = np.tile(MEAN_H, (2, 1, 1))
    pred = gt.copy()
    pred[1] = 0.0
    missing_err = per_image_errors_cm([None, None], gt)
    assert per_image_errors_cm(pred, gt)[1] == pytest.approx(missing_err[1])


def test_summary():
    s = summarize(np.array([10.0, 60.0, 120.0, 40.0]), missing=1)
    assert s.as_dict() == {"mse_cm": 57.5, "median_cm": 50.0, "under_50": 0.5, "under_100": 0.75,
                           "missing": 1, "n": 4}
    json.dumps(s.as_dict())


def test_paired_comparison_interval_covers_the_truth_and_counts_frames():
    rng = np.random.default_rng(0)
    base = rng.exponential(10.0, 300)
    shifted = compare_paired(base - 2.0, base)
    assert shifted.mean_difference_cm == pytest.approx(-2.0)
    assert shifted.better == 300 and shifted.worse == 0
    noisy = compare_paired(base + rng.normal(0.0, 5.0, 300), base)
    low, high = noisy.ci95_cm
    assert low < 0 < high and high - low < 2.0  # no real difference: 0 is inside
    # one catastrophic frame moves the mean but the interval shows how little it says
    tail = base.copy()
    tail[0] += 600.0
    spike = compare_paired(tail, base)
    assert spike.mean_difference_cm == pytest.approx(2.0) and spike.ci95_cm[0] < 0.5
    assert compare_paired(np.r_[base[:-1], np.inf], base).ci95_cm is None
    with pytest.raises(InputError, match="same N"):
        compare_paired(base, base[:-1])
