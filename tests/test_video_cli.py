"""``kalicalib video``: outputs, bad inputs, truncated tails, resume after kill -9."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import av
import numpy as np
import pytest
from helpers import write_tiny_release

from kalicalib.challenge import read_predictions_P
from kalicalib.cli import main
from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer
from kalicalib.video.io import VideoWriter
from kalicalib import Camera

SIZE = (480, 270)


def _clip(path: Path, n: int = 40, cut_at: int = 25) -> Path:
    renderer = SyntheticRenderer(seed=4, size=SIZE, appearance=AppearanceConfig(
        families="holdout", lens_distortion=False))
    with VideoWriter(path, 25, SIZE) as out:
        for i in range(n):
            if i < cut_at:
                cam = Camera.look_at([1420, 3300, -900], [600 + 12 * i, 650, 0], 650, SIZE)
            else:
                cam = Camera.look_at([1480, 2600, -700], [2200 - 10 * i, 700, 0], 600, SIZE)
            out.write(renderer.render_camera(cam, 0, stream=f"s{int(i >= cut_at)}").image)
    return path


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    return _clip(tmp_path_factory.mktemp("clip") / "clip.mp4")


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory) -> Path:
    return write_tiny_release(tmp_path_factory.mktemp("w") / "tiny.pt")


def _lines(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "cameras.jsonl").read_text().splitlines()]


def test_video_writes_cameras_predictions_summary_and_overlay(tmp_path, clip, capsys):
    points = tmp_path / "points.json"
    points.write_text(json.dumps([{"frame": i, "points": [[240, 250], [100, 260]], "ids": [1, 2]}
                                  for i in range(40)]))
    out = tmp_path / "out"
    assert main(["video", str(clip), "--out", str(out), "--overlay", "--minimap", "--points",
                 str(points), "--quiet"]) == 0
    assert "40 frames, 2 shots, 1 cuts" in capsys.readouterr().out
    lines = _lines(out)
    assert [r["frame"] for r in lines] == list(range(40))
    assert [r["frame"] for r in lines if r["cut"]] == [25]
    assert {r["source"] for r in lines} <= {"keyframe", "tracked", "fallback"}
    assert sum(r["source"] == "keyframe" for r in lines) < 10
    P = read_predictions_P(out / "predictions.json")
    assert P.shape == (40, 3, 4) and np.isfinite(P).all()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 40 and summary["shots"] == 2 and summary["stopped"] is None
    with av.open(str(out / "overlay.mp4")) as container:
        assert sum(1 for _ in container.decode(video=0)) == 40


def test_not_a_video_and_no_video_stream_are_one_line_errors(tmp_path, capsys):
    bad = tmp_path / "notes.mp4"
    bad.write_text("hello")
    assert main(["video", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "notes.mp4" in err and "not a readable video" in err
    audio = tmp_path / "sound.mka"
    with av.open(str(audio), "w") as container:
        stream = container.add_stream("pcm_s16le", rate=8000)
        frame = av.AudioFrame.from_ndarray(np.zeros((1, 800), np.int16), format="s16",
                                           layout="mono")
        frame.sample_rate = 8000
        for packet in stream.encode(frame):
            container.mux(packet)
    assert main(["video", str(audio), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "has no video stream" in err
    assert not (tmp_path / "o" / "cameras.jsonl").exists()
    good = tmp_path / "good.mp4"
    _clip(good, n=3)
    assert main(["video", str(good), "--out", str(tmp_path / "o3"), "--court", "wnba"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "fiba" in err and "nba" in err and "ncaa" in err
    points = tmp_path / "points.json"
    points.write_text(json.dumps([{"frame": 0, "points": [[1, 2, 3]]}]))
    assert main(["video", str(good), "--out", str(tmp_path / "o4"), "--points", str(points)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "points.json'[0].points" in err


def test_truncated_tail_processes_every_decodable_frame(tmp_path, clip, tiny_weights, capsys):
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(clip.read_bytes()[: int(clip.stat().st_size * 0.7)])
    out = tmp_path / "out"
    assert main(["video", str(cut), "--out", str(out), "--weights", str(tiny_weights),
                 "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "truncated" in captured.err and "every decodable frame" in captured.err
    frames = [r["frame"] for r in _lines(out)]
    assert 10 < len(frames) < 40 and frames == list(range(len(frames)))
    assert json.loads((out / "summary.json").read_text())["stopped"]


SLOW_VIDEO = textwrap.dedent("""
    import sys, time
    from kalicalib.registration import Registrar
    import kalicalib.jobs.video as job

    class Slow(Registrar):
        def register_batch(self, images):
            time.sleep(0.05)
            return super().register_batch(images)

    job.Registrar = Slow
    from kalicalib.cli import main
    sys.exit(main(["video", sys.argv[1], "--out", sys.argv[2], "--weights", sys.argv[3],
                   "--mode", sys.argv[4], "--keyframe-every", "1", "--quiet"]))
""")


@pytest.mark.parametrize("mode", ["online", "offline"])
def test_a_rerun_after_kill_9_loses_no_frame_and_duplicates_none(tmp_path, tiny_weights, mode):
    clip = _clip(tmp_path / "long.mp4", n=90, cut_at=30)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", SLOW_VIDEO, str(clip), str(out),
                             str(tiny_weights), mode], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    cameras = out / "cameras.jsonl"
    while not cameras.exists() or cameras.read_text().count("\n") < 20:
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    with open(cameras, "a") as handle:  # as if killed in the middle of a line
        handle.write('{"frame": 99, "ti')
    before = len(_lines_tolerant(cameras))
    assert 20 <= before < 90
    assert main(["video", str(clip), "--out", str(out), "--weights", str(tiny_weights),
                 "--mode", mode, "--keyframe-every", "1", "--quiet"]) == 0
    frames = [r["frame"] for r in _lines(out)]
    assert frames == list(range(90))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 90
    # a shot the kill cut short is redone whole (offline: it is written whole; online: its
    # frames' cameras depend on its earlier ones)
    assert summary["resumed_from_frame"] in (None, 30)


def _lines_tolerant(path: Path) -> list[dict]:
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            break
    return out


def test_a_folder_with_an_unreadable_frame_records_it_and_goes_on(tmp_path, clip, tiny_weights,
                                                                   capsys):
    from kalicalib.files import write_image
    from kalicalib.video.io import FrameSource
    folder = tmp_path / "frames"
    folder.mkdir()
    for f in FrameSource(clip, end_s=0.4).frames():
        write_image(folder / f"{f.index:03d}.png", f.image)
    (folder / "004.png").write_bytes(b"broken")
    out = tmp_path / "out"
    assert main(["video", str(folder), "--out", str(out), "--weights", str(tiny_weights),
                 "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "error: frame 4:" in err and "004.png" in err
    assert [r["frame"] for r in _lines(out)] == [0, 1, 2, 3, 5, 6, 7, 8, 9]
    entries = json.loads((out / "predictions.json").read_text())
    assert len(entries) == 10 and entries[4] == {} and "P" in entries[5]
    assert json.loads((out / "summary.json").read_text())["unreadable_frames"][0]["frame"] == 4
