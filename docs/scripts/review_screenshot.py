"""The screenshot of docs/REVIEW.md: `kalicalib review` on a rendered broadcast sequence
(960×540, 3 shots) registered by `kalicalib video`, at its least confident frame, with four
landmarks placed at their true pixels and the correction's court lines over the frame.
Needs Chromium, chromedriver and the review extra.

    python docs/scripts/review_screenshot.py --out docs/review.png
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests"))

import review_browser as browser  # noqa: E402
from review_fixtures import true_landmarks  # noqa: E402

from kalicalib.challenge import read_ground_truth  # noqa: E402
from kalicalib.cli import main as kalicalib  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/review.png")
    parser.add_argument("--seed", type=int, default=2)
    args = parser.parse_args()
    if browser.missing():
        raise SystemExit(browser.missing())
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        assert kalicalib(["render", "--sequence", "1", "--frames", "150", "--shots", "3",
                          "--seed", str(args.seed), "--out", str(root / "render"),
                          "--quiet"]) == 0
        seq = root / "render" / "seq_000"
        assert kalicalib(["video", str(seq / "sequence.mp4"), "--out", str(root / "out"),
                          "--quiet"]) == 0
        lines = [json.loads(line) for line in
                 (root / "out" / "cameras.jsonl").read_text().splitlines()]
        least = min(lines, key=lambda r: r["confidence"])["frame"]
        size = tuple(json.loads((seq / "sequence.json").read_text())["size"])
        names, _, px = true_landmarks(read_ground_truth(seq / "ground_truth.json")[1][least],
                                      size, 4, margin_px=12)
        with browser.review_server(root / "out") as url, browser.chromium(1500, 900) as driver:
            driver.get(url)
            browser.wait_for(driver, "return document.body.dataset.ready === '1' && "
                                     "!document.body.dataset.loading")
            browser.wait_for(driver, "return !document.getElementById('timeline-note')"
                                     ".textContent", 300)  # the alignment curve is complete
            driver.find_element("tag name", "body").send_keys("l")
            browser.wait_for(driver, "return document.getElementById('frame-info').dataset"
                                     f".frame === '{least}' && !document.body.dataset.loading")
            browser.place_landmarks(driver, names, px, drag_last=False)
            browser.wait_for(driver, "return document.getElementById('fit-info').dataset"
                                     ".alignment")
            driver.save_screenshot(args.out)
    print(f"frame {least} → {args.out}")


if __name__ == "__main__":
    main()
