"""Further opinions in Registrar: the mirrored image of an unsure registration, and an
adapted model's starting weights on the images it falls back on or is unsure of (the
rescue)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
import torch

from helpers import write_tiny_release
from kalicalib.camera import Camera, resize_matrix
from kalicalib.court import FIBA, PAPER_GRID
from kalicalib.datasets.targets import frame_targets
from kalicalib.metric import per_image_errors_cm
from kalicalib.network.weights import with_meta
from kalicalib.registration.search import SearchConfig
from kalicalib.registration import Registrar, RegistrationConfig
from kalicalib.registration.keypoints import softmax
from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer

SIZE = (960, 540)
INPUT = (480, 272)


def _logits(camera: Camera) -> np.ndarray:
    """Oracle logits at the network's input size for a camera of a SIZE image."""
    at_input = camera.transformed(resize_matrix(SIZE, INPUT), INPUT)
    return np.log(frame_targets(at_input, PAPER_GRID, INPUT)["target"] + 1e-6)


class _Network:
    """Answers each input with the logits registered for it (matched exactly); anything
    else gets ``default``. Counts its calls."""

    def __init__(self, answers: list[tuple[np.ndarray, np.ndarray]], default: np.ndarray):
        self.answers, self.default, self.calls = answers, default, 0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self.calls += 1
        return np.stack([next((lg for key, lg in self.answers if np.array_equal(key, xi)),
                              self.default) for xi in x])


@pytest.fixture(scope="module")
def scene():
    renderer = SyntheticRenderer(seed=3, appearance=AppearanceConfig(lens_distortion=False))
    result = renderer.frame(1)
    return result.image, result.camera


# the cascade's own mechanics: with the search, the pooled readings register such frames
# before the last tries are needed (tests/test_likelihood.py)
VOTING_ALONE = SearchConfig(enabled=False)


def _registrar(network, config=RegistrationConfig()) -> Registrar:
    return Registrar(network, PAPER_GRID, INPUT, config)


def _error(reg, truth: Camera) -> float:
    return float(per_image_errors_cm(reg.camera.P[None], truth.P[None], *SIZE)[0])


def _blank() -> np.ndarray:
    """Logits of a network that sees nothing: background everywhere."""
    lg = np.full((PAPER_GRID.n_channels, INPUT[1] // 4, INPUT[0] // 4), -10.0, np.float32)
    lg[-1] = 10.0
    return lg


def test_the_mirrored_reading_registers_the_image_itself(scene):
    image, truth = scene
    probe = _registrar(None)
    mirrored_input = probe.preprocess([cv2.flip(image, 1)])[0]
    # the network's reading of the mirror image is the mirrored camera's heatmaps
    network = _Network([(mirrored_input, _logits(truth.flipped(FIBA.length_cm, SIZE[0])))],
                       _blank())
    registrar = _registrar(network)
    reg = registrar._register(registrar._mirrored_probs([image])[0], image)
    assert reg.ok, reg.reason
    assert _error(reg, truth) < 2.0


def test_an_unsure_frame_keeps_the_more_confident_mirrored_registration(scene):
    image, truth = scene
    probe = _registrar(None)
    mirrored_input = probe.preprocess([cv2.flip(image, 1)])[0]
    answers = [(mirrored_input, _logits(truth.flipped(FIBA.length_cm, SIZE[0])))]
    network = _Network(answers, _blank())  # the direct reading finds nothing
    reg = _registrar(network).register(image)
    assert network.calls == 2
    assert reg.ok and _error(reg, truth) < 2.0
    assert "the mirrored image is kept" in reg.second_opinion
    assert "second_opinion" in reg.timings_ms and reg.to_dict()["second_opinion"]
    # switched off: the fallback stands and the network is asked once
    network = _Network(answers, _blank())
    off = _registrar(network, RegistrationConfig(second_opinion_below=0.0)).register(image)
    assert network.calls == 1 and off.status == "fallback" and off.second_opinion is None


def test_a_confident_frame_is_not_asked_twice_and_a_worse_second_opinion_is_not_kept(scene):
    image, truth = scene
    probe = _registrar(None)
    direct = probe.preprocess([image])[0]
    network = _Network([(direct, _logits(truth))], _blank())
    reg = _registrar(network).register(image)
    assert network.calls == 1 and reg.ok and reg.confidence >= 0.2
    assert reg.second_opinion is None
    # asked anyway (threshold 1): the mirrored reading finds nothing, the first is kept
    network = _Network([(direct, _logits(truth))], _blank())
    asked = _registrar(network, RegistrationConfig(second_opinion_below=1.0)).register(image)
    assert network.calls == 2 and asked.ok and "the first is kept" in asked.second_opinion
    np.testing.assert_allclose(asked.camera.P, reg.camera.P)


def test_when_both_readings_fall_back_their_mean_is_the_last_try(scene):
    image, truth = scene
    truth_logits = _logits(truth)
    visible = [c for c in range(PAPER_GRID.n_channels - 1)
               if truth_logits[c].max() > np.log(0.5)]

    def seeing(channels):  # a reading that finds only these keypoints (3: too few alone)
        logits = truth_logits.copy()
        logits[[c for c in range(PAPER_GRID.n_channels - 1) if c not in channels]] = -13.8
        return logits

    direct = _registrar(None).preprocess([image])[0]
    for last_try in (True, False):
        registrar = _registrar(_Network([(direct, seeing(visible[0::2][:3]))], _blank()),
                               RegistrationConfig(mean_on_fallback=last_try,
                                                  search=VOTING_ALONE))
        registrar._mirrored_probs = lambda ims: [softmax(seeing(visible[1::2][:3]), axis=0)]
        reg = registrar.register(image)
        if last_try:
            assert reg.ok and _error(reg, truth) < 2.0, reg.reason
            assert reg.second_opinion.endswith("the mean of both readings is kept")
            assert "the mirrored image: fallback" in reg.second_opinion
        else:
            assert reg.status == "fallback" and "mean" not in reg.second_opinion


def test_a_looser_ransac_threshold_is_the_very_last_try(scene):
    image, truth = scene
    direct = _registrar(None).preprocess([image])[0]
    good = _registrar(_Network([(direct, _logits(truth))], _blank())).register(image)
    for looser in (60.0, 0.0):
        registrar = _registrar(_Network([], _blank()),
                               RegistrationConfig(last_try_ransac_px=looser,
                                                  search=VOTING_ALONE))
        seen, register = [], registrar._register

        def recording(probs, im, config=None, experts=None):  # the looser threshold succeeds
            seen.append((config or registrar.config).voting_thresholds_px)
            return good if config is not None else register(probs, im)

        registrar._register = recording
        reg = registrar.register(image)
        if looser:
            assert seen.count((60.0, 35.0, 15.0)) == 3, seen
            assert reg.ok and "RANSAC up to 60 px is kept" in reg.second_opinion
        else:
            assert (60.0, 35.0, 15.0) not in seen and reg.status == "fallback"
            assert "RANSAC" not in reg.second_opinion


def test_mirror_average_registers_the_mean_reading_and_compares_each_alone_when_unsure(scene):
    image, truth = scene
    probe = _registrar(None)
    direct, mirrored = probe.preprocess([image])[0], probe.preprocess([cv2.flip(image, 1)])[0]
    answers = [(direct, _logits(truth)),
               (mirrored, _logits(truth.flipped(FIBA.length_cm, SIZE[0])))]
    config = RegistrationConfig(mirror_average=True)
    network = _Network(answers, _blank())
    reg = _registrar(network, config).register(image)
    assert network.calls == 2 and reg.ok and _error(reg, truth) < 2.0
    assert reg.second_opinion is None and "mirror" in reg.timings_ms
    # the direct reading sees nothing: the mean is unsure, the mirrored reading alone wins
    network = _Network(answers[1:], _blank())
    reg = _registrar(network, config).register(image)
    assert network.calls == 2, "a second opinion reuses both readings"
    assert reg.ok and _error(reg, truth) < 2.0
    assert "the mirrored image alone is kept" in reg.second_opinion


def test_the_most_confident_of_several_ok_registrations_is_named(scene):
    image, truth = scene
    direct = _registrar(None).preprocess([image])[0]
    reg = _registrar(_Network([(direct, _logits(truth))], _blank())).register(image)
    weak, strong = (replace(reg, confidence=c) for c in (0.1, 0.9))
    first = replace(reg, confidence=0.05)
    kept = Registrar._most_confident(first, [weak, strong], ("a", "b"), 1.0)
    assert kept.confidence == 0.9 and kept.second_opinion.endswith("b is kept")
    assert Registrar._most_confident(strong, [weak], ("a",), 1.0).second_opinion.endswith(
        "the first is kept")


def _rescued(main_network, rescue_network, config=RegistrationConfig()) -> Registrar:
    registrar = _registrar(main_network, config)
    registrar.rescue = _registrar(rescue_network, config)
    return registrar


def test_a_fallback_is_registered_by_the_starting_weights(scene):
    image, truth = scene
    direct = _registrar(None).preprocess([image])[0]
    lost, start = _Network([], _blank()), _Network([(direct, _logits(truth))], _blank())
    reg = _rescued(lost, start).register(image)
    assert lost.calls == 2, "the adapted weights' own second opinion comes first"
    assert start.calls == 1 and reg.ok and _error(reg, truth) < 2.0
    assert "the starting weights are kept" in reg.rescue and "fell back" in reg.rescue
    assert "rescue" in reg.timings_ms and reg.to_dict()["rescue"] == reg.rescue
    # the starting weights see nothing either: the fallback stands, and says so
    reg = _rescued(_Network([], _blank()), _Network([], _blank())).register(image)
    assert reg.status == "fallback" and "these weights are kept" in reg.rescue


def test_the_rescue_is_not_asked_when_the_adapted_weights_are_confident(scene):
    image, truth = scene
    direct = _registrar(None).preprocess([image])[0]
    start = _Network([], _blank())
    confident = RegistrationConfig(rescue_below=0.2)
    reg = _rescued(_Network([(direct, _logits(truth))], _blank()), start, confident).register(
        image)
    assert reg.ok and reg.confidence >= 0.2 and start.calls == 0 and reg.rescue is None
    assert "rescue" not in reg.timings_ms


def test_an_unsure_registration_keeps_the_one_the_painted_lines_support_better(scene):
    image, truth = scene
    direct = _registrar(None).preprocess([image])[0]
    config = RegistrationConfig(rescue_below=1.0)  # every image is unsure
    registrar = _rescued(_Network([(direct, _logits(truth))], _blank()), None, config)
    mine = registrar.with_config(replace(config, rescue_below=0.0)).register(image)
    assert mine.ok and mine.line_alignment is not None
    moved = Camera(mine.camera.K, mine.camera.R, mine.camera.T + np.array([300.0, 0, 0]))

    def answer(alignment, confidence):
        refinement = {**mine.refinement, "accepted": True, "score_after": alignment}
        return replace(mine, camera=moved, refinement=refinement, confidence=confidence)

    # the line alignment judges, not the confidence (it weighs each network's own consistency)
    for delta, start_kept in ((0.05, True), (-0.05, False)):
        start = answer(mine.line_alignment + delta, mine.confidence - delta)
        registrar.rescue.register_batch = lambda images, start=start: [start] * len(images)
        reg = registrar.register(image)
        assert (reg.camera is moved) == start_kept, (delta, reg.rescue)
        assert ("the starting weights are kept" in reg.rescue) == start_kept
        assert f"line alignment {mine.line_alignment:.3f}" in reg.rescue
    # without line refinement the confidence judges
    start = replace(answer(0.0, mine.confidence + 0.1), refinement=None)
    registrar.rescue.register_batch = lambda images: [start]
    assert registrar.register(image).camera is moved
    # a starting answer that falls back is never kept, however it is scored
    registrar.rescue.register_batch = lambda images: [replace(answer(1.0, 1.0),
                                                              status="fallback")]
    assert registrar.register(image).camera is not moved


def test_line_alignment_is_that_of_the_homography_kept(scene):
    image, truth = scene
    direct = _registrar(None).preprocess([image])[0]
    reg = _registrar(_Network([(direct, _logits(truth))], _blank())).register(image)
    refinement = {**reg.refinement, "score_before": 0.4, "score_after": 0.7}
    assert replace(reg, refinement={**refinement, "accepted": True}).line_alignment == 0.7
    assert replace(reg, refinement={**refinement, "accepted": False}).line_alignment == 0.4
    assert replace(reg, refinement=None).line_alignment is None
    assert reg.to_dict()["line_alignment"] == reg.line_alignment is not None


def test_the_rescue_follows_the_registrar_to_another_config_and_court(scene):
    registrar = _rescued(_Network([], _blank()), _Network([], _blank()))
    config = RegistrationConfig(voting=False)
    assert registrar.with_config(config).rescue.config == config
    nba = registrar.for_court("nba")
    assert nba.rescue.grid.court.name == "nba" and nba.grid.court.name == "nba"
    assert _registrar(None).with_config(config).rescue is None


def test_weights_that_name_their_start_load_it_as_the_rescue(tmp_path):
    start = write_tiny_release(tmp_path / "start.pt")
    adapted = with_meta(start, tmp_path / "adapted.pt", {"rescue": str(start)})
    assert torch.equal(torch.load(adapted, weights_only=True)["model"]["encoder.conv1.weight"],
                       torch.load(start, weights_only=True)["model"]["encoder.conv1.weight"])
    registrar = Registrar.from_checkpoint(adapted)
    assert registrar.rescue is not None and registrar.rescue.rescue is None
    assert registrar.rescue_note is None
    assert Registrar.from_checkpoint(adapted, rescue=False).rescue is None
    assert Registrar.from_checkpoint(start).rescue is None
    start.unlink()  # moved away: the adapted weights still work, without their rescue
    registrar = Registrar.from_checkpoint(adapted)
    assert registrar.rescue is None and "start.pt" in registrar.rescue_note
