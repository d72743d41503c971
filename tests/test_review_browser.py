"""``kalicalib review`` in headless Chromium: a rendered sequence registered by `video`,
jump to the least confident frame, place 4 landmarks at their true pixels (one dragged),
save; the saved camera is within 5 cm of the truth (official metric). Skipped, saying why,
only where Chromium or selenium is not installed."""

from __future__ import annotations

import json

import numpy as np
import pytest
import review_browser as browser
from review_fixtures import true_landmarks

from kalicalib.challenge import camera_from_entry, read_ground_truth
from kalicalib.cli import main
from kalicalib.metric import per_image_errors_cm

if browser.missing() is None:
    from selenium.webdriver.common.keys import Keys

pytestmark = pytest.mark.skipif(browser.missing() is not None, reason=str(browser.missing()))
SIZE = (480, 270)


@pytest.fixture(scope="module")
def registered(tmp_path_factory):
    root = tmp_path_factory.mktemp("browser")
    assert main(["render", "--sequence", "1", "--frames", "30", "--shots", "2", "--size",
                 f"{SIZE[0]}x{SIZE[1]}", "--seed", "4", "--out", str(root / "render"),
                 "--quiet"]) == 0
    seq = root / "render" / "seq_000"
    assert main(["video", str(seq / "sequence.mp4"), "--out", str(root / "out"),
                 "--backend", "torch", "--quiet"]) == 0  # torch: no ONNX export to wait for
    return seq, root / "out"


def test_correct_the_least_confident_frame_in_the_browser(registered):
    seq, out = registered
    lines = [json.loads(line) for line in (out / "cameras.jsonl").read_text().splitlines()]
    least = min(lines, key=lambda r: r["confidence"])["frame"]
    _, truth = read_ground_truth(seq / "ground_truth.json")
    names, _, px = true_landmarks(truth[least], SIZE, 4, margin_px=10)
    with browser.review_server(out) as url, browser.chromium() as driver:
        driver.get(url)
        browser.wait_for(driver, "return document.body.dataset.ready === '1'")
        body = driver.find_element("tag name", "body")
        away = 3 if least != 3 else 5
        for _ in range(away):  # somewhere else first, so that the jump is one
            body.send_keys(Keys.ARROW_RIGHT)
        browser.wait_for(driver, "return document.getElementById('frame-info').dataset.frame"
                                 f" === '{away}' && !document.body.dataset.loading")
        body.send_keys("l")
        browser.wait_for(driver, "return document.getElementById('frame-info').dataset.frame"
                                 f" === '{least}' && !document.body.dataset.loading")
        browser.place_landmarks(driver, names, px)
        alignment = browser.wait_for(
            driver, "return document.getElementById('fit-info').dataset.alignment")
        assert 0.0 <= float(alignment) <= 1.0  # shown: the line alignment of the correction
        assert driver.execute_script(
            "return document.querySelectorAll('#fix-lines polyline').length") > 5
        driver.find_element("id", "save").click()
        browser.wait_for(driver, "return document.getElementById('status').dataset.saved"
                                 f" === '{least}'")
        errors = driver.get_log("browser") if hasattr(driver, "get_log") else []
        assert not [e for e in errors if e.get("level") == "SEVERE"], errors
    saved = json.loads((out / "corrections.json").read_text())
    assert [e["frame"] for e in saved["corrections"]] == [least]
    entry = saved["corrections"][0]
    assert entry["landmarks"] == names
    placed = np.array(entry["image_points_px"])
    assert np.abs(placed - px).max() < 1.0  # clicks land on whole screen pixels
    camera = camera_from_entry(entry["camera"], "saved", SIZE)
    error = per_image_errors_cm(camera.P[None], truth[least].P[None], *SIZE)[0]
    assert error < 5.0, f"the saved camera is {error:.2f} cm off (official metric)"
