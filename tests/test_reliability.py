"""Hostile use of predict, video, adapt, render and evaluate: outputs never overwrite inputs,
odd sizes, numbers and names are one-line errors, resumes notice replaced inputs and
continue as an uninterrupted run would. Each test names the item of the reliability issue
it covers (issue 43)."""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import textwrap
import time
import zlib
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest
from helpers import court_camera, write_tiny_release

from kalicalib.camera import Camera
from kalicalib.challenge import write_ground_truth
from kalicalib.cli import main
from kalicalib.files import remove_stale_temporaries, write_image
from kalicalib.synthetic.blank import render_blank_court
from kalicalib.video.io import VideoWriter
from kalicalib.viz.overlay import draw_court

SMALL = (192, 108)
UNWRITABLE = "/proc/kalicalib-no-such-folder/out"  # mkdir fails there, root or not


def one_line_error(capsys, code, *names) -> str:
    """Assert a clean input error: exit 2, one stderr line naming each of ``names``."""
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    # (a first use of the tiny weights exports them to ONNX, which it says on a line)
    err = "\n".join(line for line in err.splitlines() if not line.startswith(
        "kalicalib: exporting"))
    assert err.count("\n") == 0 and err.startswith("kalicalib: error:"), err
    assert "Traceback" not in err
    for name in names:
        assert str(name) in err, (name, err)
    return err


def header_only_png(path: Path, width: int, height: int) -> Path:
    """A PNG whose header claims ``width`` x ``height`` px, with almost no pixel data."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height,
                                                                       8, 2, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b""))
    return path


def _frame(seed: int = 0, size=SMALL) -> np.ndarray:
    camera = court_camera(np.random.default_rng(seed), size)
    return draw_court(render_blank_court(camera, size), camera)


def _clip(path: Path, n: int, seed: int = 0, times_s=None, size=SMALL) -> Path:
    """A video of ``n`` blank-court frames; ``times_s``: a variable frame rate."""
    if times_s is None:
        with VideoWriter(path, 25, size) as out:
            for i in range(n):
                out.write(_frame(seed + i, size))
        return path
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libx264", rate=25)
        stream.width, stream.height = size
        stream.pix_fmt = "yuv420p"
        stream.codec_context.time_base = Fraction(1, 1000)
        for i, t in enumerate(times_s):
            frame = av.VideoFrame.from_ndarray(_frame(seed + i, size), format="bgr24")
            frame.pts, frame.time_base = int(round(t * 1000)), Fraction(1, 1000)
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    return path


def _folder(path: Path, n: int, seed: int = 0) -> Path:
    path.mkdir()
    for i in range(n):
        write_image(path / f"{i:03d}.png", _frame(seed + i))
    return path


def _lines(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "cameras.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory) -> Path:
    return write_tiny_release(tmp_path_factory.mktemp("w") / "tiny.pt")


@pytest.fixture
def png(tmp_path) -> Path:
    path = tmp_path / "frame.png"
    write_image(path, _frame())
    return path


def _predict(inputs, out, weights, *extra) -> int:
    return main(["predict", *map(str, inputs), "--out", str(out), "--weights", str(weights),
                 "--quiet", *extra])


def _video(source, out, weights, *extra) -> int:
    return main(["video", str(source), "--out", str(out), "--weights", str(weights),
                 "--quiet", *extra])


# -------------------------------------------------------------------------------- predict
def test_predict_overlays_never_overwrite_their_inputs(tmp_path, tiny_weights, capsys):
    """Issue 43 item 1: ``predict DIR --out DIR --overlay`` overwrote the input images with
    their overlays; it is refused, the inputs untouched, and so is an overlay onto a file."""
    folder = _folder(tmp_path / "frames", 2)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    code = _predict([folder], folder, tiny_weights, "--overlay")
    one_line_error(capsys, code, "is an input folder", "--out")
    code = _predict([folder / "000.png"], folder, tiny_weights, "--overlay")
    one_line_error(capsys, code, "would overwrite the input", "000.png")
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    # records beside the inputs (no overlay) harm nothing: still allowed
    assert _predict([folder], folder, tiny_weights) == 0
    assert {p.name: p.read_bytes() for p in folder.glob("*.png")} == before


def test_a_huge_header_is_a_per_item_error_and_the_batch_goes_on(tmp_path, tiny_weights, png,
                                                                  capsys):
    """Issue 43 item 3: a PNG whose header claims 60000x60000 px crashed the whole batch
    with a cv2.error traceback; it is now one item's error."""
    huge = header_only_png(tmp_path / "huge.png", 60000, 60000)
    out = tmp_path / "out"
    assert _predict([huge, png], out, tiny_weights) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and "huge.png" in err and "million pixels" in err
    entries = json.loads((out / "predictions.json").read_text())
    assert entries[0]["status"] == "error" and entries[1]["status"] in ("ok", "fallback")
    assert _predict([huge, png], out, tiny_weights) == 0  # and every rerun too


def test_pixel_limit_is_checked_from_the_header_and_render_sizes_are_bounded(tmp_path, capsys):
    """Issue 43 item 4: a 20000x20000 PNG was decoded (38 s, 9.4 GB) and ``render --size
    30000x30000`` exhausted the machine; both are refused from the numbers alone."""
    from kalicalib.errors import InputError
    from kalicalib.files import MAX_IMAGE_PIXELS, read_image

    big = header_only_png(tmp_path / "big.png", 8000, 8000)  # under Pillow's own limit
    assert 8000 * 8000 > MAX_IMAGE_PIXELS
    with pytest.raises(InputError, match=r"8000x8000 px is over the limit of 50 million"):
        read_image(big)
    ok = header_only_png(tmp_path / "ok.png", 4000, 3000)  # under the limit: decoded
    with pytest.raises(InputError, match="not a readable image"):  # (its data is junk)
        read_image(ok)
    for size in ("30000x30000", "8193x100", "8000x8000"):
        code = main(["render", "--random", "1", "--size", size, "--out",
                     str(tmp_path / "r"), "--quiet"])
        one_line_error(capsys, code, "--size", "16–8192 px", size)
    assert not (tmp_path / "r").exists()


def test_only_our_own_temporaries_are_removed(tmp_path, tiny_weights, png):
    """Issue 43 item 7: predict and video deleted every ``.*.tmp`` file of an existing
    --out, the user's included; only this program's (``.kalicalib-…tmp``) go now."""
    out = tmp_path / "out"
    out.mkdir()
    mine = [out / ".notes.tmp", out / ".draft.json.123.tmp"]
    for path in mine:
        path.write_text("the user's")
    stale = out / ".kalicalib-predictions.json.abc.tmp"  # what a killed write leaves
    stale.write_text("half")
    assert _predict([png], out, tiny_weights) == 0
    assert all(p.read_text() == "the user's" for p in mine) and not stale.exists()
    stale.write_text("half")
    assert remove_stale_temporaries(out) == [stale]  # video's clean-up is the same one
    assert all(p.exists() for p in mine)


def test_an_input_named_like_an_output_gets_another_name(tmp_path, tiny_weights, png, capsys):
    """Issue 43 item 8: an input ``predictions.png`` wrote its record onto the aggregate
    ``predictions.json`` and every rerun failed with AttributeError; the name is reserved."""
    named = tmp_path / "predictions.png"
    named.write_bytes(png.read_bytes())
    out = tmp_path / "out"
    for _ in range(2):
        assert _predict([named, png], out, tiny_weights) == 0
        assert "Traceback" not in capsys.readouterr().err
    entries = json.loads((out / "predictions.json").read_text())
    assert isinstance(entries, list) and len(entries) == 2
    record = json.loads((out / "predictions-2.json").read_text())
    assert record["input"] == str(named)


def test_an_unwritable_out_is_one_line(tmp_path, tiny_weights, png, capsys):
    """Issue 43 item 9: an --out that cannot be created gave a PermissionError traceback in
    predict, video and adapt; one line naming it now."""
    folder = _folder(tmp_path / "frames", 2)
    one_line_error(capsys, _predict([png], UNWRITABLE, tiny_weights), "cannot be", UNWRITABLE)
    one_line_error(capsys, _video(folder, UNWRITABLE, tiny_weights), "cannot be", UNWRITABLE)
    code = main(["adapt", str(folder), "--out", UNWRITABLE, "--weights", str(tiny_weights),
                 "--quiet"])
    one_line_error(capsys, code, "cannot be", UNWRITABLE)


def test_file_names_are_quoted_in_messages(tmp_path, tiny_weights, png, capsys):
    """Issue 43 item 19: file names reached the terminal raw (an ESC sequence coloured it, a
    newline forged a log line); they are quoted repr-style, control characters escaped."""
    hostile = tmp_path / "bad\x1b[31m\nname.png"
    hostile.write_bytes(b"junk")
    assert _predict([hostile, png], tmp_path / "out", tiny_weights) == 0
    err = capsys.readouterr().err
    assert "\x1b" not in err and "\\x1b[31m\\nname.png'" in err
    assert [line for line in err.splitlines() if "name.png" in line][0].startswith("error: '")
    code = _video(tmp_path / "gone\x1b[2J\n.mp4", tmp_path / "v", tiny_weights)
    err = one_line_error(capsys, code, "\\x1b[2J\\n.mp4'", "not found")
    assert "\x1b" not in err


# ---------------------------------------------------------------------------------- video
def test_a_replaced_input_starts_the_video_over(tmp_path, tiny_weights):
    """Issue 43 item 5 (video): a rerun after the input was replaced by another video
    appended to the old run; the input is stamped (size, time) and the run starts over."""
    clip = _clip(tmp_path / "clip.mp4", 8)
    out = tmp_path / "out"
    assert _video(clip, out, tiny_weights) == 0
    _clip(tmp_path / "other.mp4", 5, seed=50).replace(clip)
    assert _video(clip, out, tiny_weights) == 0
    assert [r["frame"] for r in _lines(out)] == list(range(5))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 5 and summary["resumed_from_frame"] is None


@pytest.mark.parametrize("extra, message", [
    (["--start", "1e307"], "--start 1e+307: after the end of"),
    (["--end", "1e307"], None),                                  # a far end is no error
    (["--fps", "0"], "--fps: expected frames per second"),
    (["--fps", "nan"], "--fps: expected frames per second"),
    (["--fps", "inf"], "--fps: expected frames per second"),
    (["--fps", "-5"], "--fps: expected frames per second"),
])
def test_video_numbers_are_checked(tmp_path, tiny_weights, capsys, extra, message):
    """Issue 43 item 10 (video): --start/--end 1e307 raised OverflowError, folder --fps 0
    ZeroDivisionError, nan/inf ValueError, and --fps -5 wrote negative times."""
    folder = _folder(tmp_path / "frames", 2)
    out = tmp_path / "out"
    code = _video(folder, out, tiny_weights, *extra)
    if message is None:
        assert code == 0 and [r["frame"] for r in _lines(out)] == [0, 1]
        assert min(r["time_s"] for r in _lines(out)) >= 0
    else:
        one_line_error(capsys, code, message)
        assert not out.exists()


def test_adapt_budget_must_be_a_sane_number(tmp_path, tiny_weights, capsys):
    """Issue 43 item 10 (adapt): --budget-minutes inf or 1e308 raised OverflowError after
    labelling every frame; it is refused before any work."""
    folder = _folder(tmp_path / "frames", 2)
    for budget in ("inf", "1e308", "nan", "0", "-1"):
        out = tmp_path / f"out-{budget}"
        code = main(["adapt", str(folder), "--out", str(out), "--weights", str(tiny_weights),
                     "--budget-minutes", budget, "--quiet"])
        one_line_error(capsys, code, "--budget-minutes")
        assert not out.exists()


def test_points_are_validated_and_duplicate_frames_merged(tmp_path, capsys):
    """Issue 43 item 11: ``"ids": 5`` raised TypeError, a 23-digit id OverflowError, and two
    entries of one frame silently dropped the first; they are merged now."""
    from kalicalib.errors import InputError
    from kalicalib.jobs.video import read_points

    path = tmp_path / "points.json"
    for bad, message in ([{"frame": 0, "points": [[1, 2]], "ids": 5}], "ids: expected a list"), \
            ([{"frame": 0, "points": [[1, 2]], "ids": [10 ** 22]}], "ids: expected a list"), \
            ([{"frame": -1, "points": []}], "\"frame\" number ≥ 0"), \
            ([{"frame": 0, "points": [[1, 2]], "ids": [1]}, {"frame": 0, "points": [[3, 4]]}],
             "one with ids and one without"):
        path.write_text(json.dumps(bad))
        with pytest.raises(InputError, match=message):
            read_points(path)
    path.write_text(json.dumps([{"frame": 3, "points": [[1, 2]], "ids": [7]},
                                {"frame": 3, "points": [[3, 4], [5, 6]], "ids": [8, 9]},
                                {"frame": 4, "points": [[0, 0]]}]))
    points = read_points(path)
    np.testing.assert_array_equal(points[3][0], [[1, 2], [3, 4], [5, 6]])
    np.testing.assert_array_equal(points[3][1], [7, 8, 9])
    assert points[4][1] is None


def test_online_resume_reproduces_the_uninterrupted_run(tmp_path, tiny_weights):
    """Issue 43 item 14: ``--mode online`` resumed after a kill started an extra shot without
    a cut; the interrupted shot is redone from its first frame, so the resumed run writes
    what the uninterrupted one did, line for line."""
    clip = tmp_path / "clip.mp4"
    with VideoWriter(clip, 25, SMALL) as out:  # two shots: a pan, a cut, another pan
        for i in range(36):
            camera = Camera.look_at([1420, 3300, -900], [600 + 15 * i, 650, 0], 300, SMALL) \
                if i < 18 else Camera.look_at([1480, 2600, -700], [2200 - 12 * i, 700, 0], 280,
                                              SMALL)
            out.write(draw_court(render_blank_court(camera, SMALL), camera))
    whole, cut_short = tmp_path / "whole", tmp_path / "cut_short"
    args = ["--mode", "online", "--keyframe-every", "5"]
    assert _video(clip, whole, tiny_weights, *args) == 0
    reference = (whole / "cameras.jsonl").read_text().splitlines(keepends=True)
    assert sum(json.loads(line)["cut"] for line in reference) >= 1
    first_cut = next(i for i, line in enumerate(reference) if json.loads(line)["cut"])
    cut_short.mkdir()
    for name in ("run.json", "cameras.jsonl"):
        (cut_short / name).write_bytes((whole / name).read_bytes())
    # a kill -9 leaves the lines flushed so far, here 6 frames into the second shot, and a
    # torn one
    (cut_short / "cameras.jsonl").write_text("".join(reference[:first_cut + 6]) + '{"fra')
    assert _video(clip, cut_short, tiny_weights, *args) == 0
    assert (cut_short / "cameras.jsonl").read_text().splitlines(keepends=True) == reference
    summary = json.loads((cut_short / "summary.json").read_text())
    assert summary["resumed_from_frame"] == json.loads(reference[first_cut])["frame"]


def test_variable_frame_rate_video_keeps_its_frames_and_times(tmp_path, tiny_weights):
    """Issue 43 item 15: a variable-frame-rate video gave more predictions.json entries than
    decoded frames (mostly ``{}``), times snapped to a grid and a short overlay; now one
    entry per decoded frame at the stream's own times, the overlay timed to the source."""
    times = [0.0, 0.04, 0.5, 0.54, 1.6, 2.2, 2.24, 3.1, 3.9, 4.0]
    clip = _clip(tmp_path / "vfr.mp4", len(times), times_s=times)
    out = tmp_path / "out"
    assert _video(clip, out, tiny_weights, "--overlay") == 0
    lines = _lines(out)
    assert [r["frame"] for r in lines] == list(range(len(times)))
    np.testing.assert_allclose([r["time_s"] for r in lines], times, atol=1e-3)
    assert len(json.loads((out / "predictions.json").read_text())) == len(times)
    with av.open(str(out / "overlay.mp4")) as container:
        shown = [float(f.time) for f in container.decode(video=0)]
    np.testing.assert_allclose(shown, times, atol=0.02)
    # a seek (--start, a resumed run) numbers frames as decoding from the start does
    assert _video(clip, tmp_path / "late", tiny_weights, "--start", "2") == 0
    assert [r["frame"] for r in _lines(tmp_path / "late")] == [5, 6, 7, 8, 9]


@pytest.mark.parametrize("extra, message", [
    (["--start", "30"], "--start 30: after the end of"),
    (["--start", "inf"], "--start: expected a finite number of seconds ≥ 0, got inf"),
    (["--start", "nan"], "--start: expected a finite number of seconds ≥ 0, got nan"),
    (["--end", "nan"], "--end: expected a finite number of seconds ≥ 0, got nan"),
    (["--start", "0.2", "--end", "0.1"], "--end 0.1 must be after --start 0.2"),
])
def test_start_and_end_messages_say_what_is_wrong(tmp_path, tiny_weights, capsys, extra,
                                                  message):
    """Issue 43 item 16: an out-of-range --start said "no frame could be decoded", --start
    inf "--end None must be after --start inf", --start nan was silently 0 and --end nan
    wrote NaN into run.json."""
    clip = _clip(tmp_path / "clip.mp4", 4)
    out = tmp_path / "out"
    one_line_error(capsys, _video(clip, out, tiny_weights, *extra), message)
    assert not (out / "run.json").exists()


def test_an_unreadable_first_frame_is_skipped_like_any_other(tmp_path, tiny_weights, capsys):
    """Issue 43 item 18 (and item 3's folder case): an unreadable first frame of a folder
    refused the whole run while the same file later was skipped and reported."""
    folder = _folder(tmp_path / "frames", 4)
    (folder / "000.png").write_bytes(b"broken")
    header_only_png(folder / "002.png", 60000, 60000)
    out = tmp_path / "out"
    assert _video(folder, out, tiny_weights) == 0
    err = capsys.readouterr().err
    assert "error: frame 0:" in err and "error: frame 2:" in err and "Traceback" not in err
    assert [r["frame"] for r in _lines(out)] == [1, 3]
    unreadable = json.loads((out / "summary.json").read_text())["unreadable_frames"]
    assert [u["frame"] for u in unreadable] == [0, 2]


def test_a_damaged_record_is_redone(tmp_path, tiny_weights):
    """Issue 43 item 20: a cameras.jsonl line that is valid JSON but lacks ``shot`` or
    ``camera`` crashed the rerun with KeyError; the damaged record is redone."""
    folder = _folder(tmp_path / "frames", 5)
    out = tmp_path / "out"
    assert _video(folder, out, tiny_weights) == 0
    reference = _lines(out)
    for key in ("shot", "camera"):
        lines = (out / "cameras.jsonl").read_text().splitlines()
        damaged = json.loads(lines[3])
        del damaged[key]
        lines[3] = json.dumps(damaged)
        (out / "cameras.jsonl").write_text("\n".join(lines) + "\n")
        assert _video(folder, out, tiny_weights) == 0
        assert _lines(out) == reference
    (out / "run.json").write_text('{"input": ')  # a torn run.json: start over
    assert _video(folder, out, tiny_weights) == 0
    assert _lines(out) == reference


# ------------------------------------------------------------------------------- evaluate
def test_unusable_p_is_missing_by_one_rule_without_warnings(tmp_path):
    """Issue 43 item 13: a P of finite extreme entries (1e308, 1e-320) scored "mean error
    inf cm" with numpy warnings, while a P of all 1e308 was missing; both are unusable now,
    scored as missing, silently; a valid camera scaled by 1e300 is the same camera."""
    camera = Camera.look_at([1400, 3000, -1000], [900, 750, 0], 1200, (960, 540))
    gt = tmp_path / "gt.json"
    write_ground_truth(gt, [camera] * 3, (960, 540))
    extreme = [[1e308, 0, 0, 0], [0, 1e308, 0, 0], [0, 0, 0, 1e-320]]
    entries = [{"P": np.ravel(extreme).tolist()}, {"P": [1e308] * 12},
               {"P": (camera.P * 1e300).ravel().tolist()}]
    pred = tmp_path / "pred.json"
    pred.write_text(json.dumps(entries))
    proc = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m", "kalicalib.cli",
                           "evaluate", str(pred), str(gt), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "RuntimeWarning" not in proc.stderr and "2 of 3 predictions" in proc.stderr
    result = json.loads(proc.stdout)
    assert result["missing"] == 2 and np.isfinite(result["mse_cm"])
    from kalicalib.metric import per_image_errors_cm

    assert per_image_errors_cm(np.array(entries[2]["P"]).reshape(1, 3, 4),
                               camera.P[None])[0] < 1e-6


# --------------------------------------------------------------------------------- render
SLOW_RENDER = textwrap.dedent("""
    import sys, time
    from kalicalib.synthetic import SyntheticRenderer

    frame = SyntheticRenderer.frame
    SyntheticRenderer.frame = lambda self, *a, **k: (time.sleep(0.15), frame(self, *a, **k))[1]
    from kalicalib.cli import main
    sys.exit(main(sys.argv[1:]))
""")


def test_render_stopped_by_sigterm_leaves_a_dataset_a_rerun_continues(tmp_path, capsys):
    """Issue 43 item 21: ``render`` stopped by SIGTERM kept its images but wrote no
    ground_truth.json; the frames finished make a usable dataset, and a rerun continues to
    the files an uninterrupted run writes."""
    from kalicalib.challenge import read_ground_truth

    args = ["render", "--random", "24", "--size", "64x48", "--seed", "3", "--quiet"]
    out = tmp_path / "stopped"
    proc = subprocess.Popen([sys.executable, "-c", SLOW_RENDER, *args, "--out", str(out)],
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while len(list((out / "images").glob("*.png"))) < 4 if (out / "images").exists() else True:
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 130
    _, cameras = read_ground_truth(out / "ground_truth.json")
    records = json.loads((out / "frames.json").read_text())
    assert 4 <= len(cameras) == len(records) < 24
    assert all((out / r["image"]).is_file() for r in records)
    assert main([*args, "--out", str(out)]) == 0
    assert f"continued from frame {len(records)}" in capsys.readouterr().out
    whole = tmp_path / "whole"
    assert main([*args, "--out", str(whole)]) == 0
    for name in ("ground_truth.json", "frames.json"):
        assert (out / name).read_bytes() == (whole / name).read_bytes(), name
    assert sorted(p.name for p in (out / "images").iterdir()) == sorted(
        p.name for p in (whole / "images").iterdir())


# ---------------------------------------------------------------------------------- adapt
def test_adapt_notices_inputs_that_changed(tmp_path, tiny_weights, capsys):
    """Issue 43 item 5 (adapt): a rerun with 30 more images reused the old frames.json ("0 of
    1"); the inputs are stamped and a changed set is refused, saying so."""
    folder = _folder(tmp_path / "frames", 2)
    out = tmp_path / "out"
    args = ["adapt", str(folder), "--out", str(out), "--weights", str(tiny_weights), "--quiet"]
    assert main(args) == 2  # the untrained tiny network confirms nothing
    assert "0 of 2 frames passed" in capsys.readouterr().err
    assert (out / "frames.json").exists()
    for i in range(2, 5):
        write_image(folder / f"{i:03d}.png", _frame(i))
    one_line_error(capsys, main(args), "other input files", "choose another --out")


ADAPT = textwrap.dedent("""
    import sys, time
    import torch
    import kalicalib.jobs.adapt as job
    from kalicalib.adapt.finetune import FinetuneConfig, LabelledFrames
    from kalicalib.registration import Registrar

    class TorchOnly(Registrar):  # no ONNX export of every round's model: seconds saved
        @classmethod
        def from_checkpoint(cls, *args, **kwargs):
            return Registrar.from_checkpoint(*args, **{**kwargs, "backend": "torch"})

    torch.set_num_threads(1)
    images, labels, out, weights, pace = sys.argv[1:6]
    job.Registrar, job.MIN_KEPT = TorchOnly, 4  # six exact labels are enough to train on
    # an hour at 0.012 images/s: about 32 training images, whatever the machine's load
    job.images_per_second = lambda *args, **kwargs: 0.012
    if pace == "slow":  # slow enough for the kill to land in training
        get = LabelledFrames.__getitem__
        LabelledFrames.__getitem__ = lambda self, i: (time.sleep(0.5), get(self, i))[1]
    job.adapt([images], out, weights=weights, labels=labels, rounds=1, budget_minutes=60,
              progress=False, finetune=FinetuneConfig(epochs=2, batch_size=2, min_images=8,
                                                      replay_share=0.0))
""")


def _tree(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_adapt_killed_in_its_first_training_round_continues(tmp_path, tiny_weights):
    """Issue 43 acceptance: ``adapt`` killed with kill -9 during its first training round,
    then rerun, continues the round (its plan kept, the epochs done not redone) and ends
    with the same outputs as an uninterrupted run."""
    from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer

    renderer = SyntheticRenderer(seed=9, size=(256, 144), appearance=AppearanceConfig(
        families="holdout", lens_distortion=False))
    (tmp_path / "images").mkdir()
    frames = [renderer.frame(i) for i in range(6)]
    for i, frame in enumerate(frames):
        write_image(tmp_path / "images" / f"{i}.png", frame.image)
    write_ground_truth(tmp_path / "gt.json", [f.camera for f in frames], (256, 144))

    def start(out: Path, pace: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-c", ADAPT, str(tmp_path / "images"),
                                 str(tmp_path / "gt.json"), str(out), str(tiny_weights), pace],
                                stderr=subprocess.PIPE, text=True)

    killed = tmp_path / "killed"
    proc = start(killed, "slow")
    deadline = time.monotonic() + 300
    while not (killed / "rounds" / "1" / "last.pt").exists():  # an epoch of round 1 is done
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.05)
    proc.kill()
    proc.wait(timeout=60)
    state = json.loads((killed / "state.json").read_text())
    assert state["rounds"] == [] and state["pending"]["round"] == 1
    assert not (killed / "model.pt").exists()
    rerun = start(killed, "fast")
    _, err = rerun.communicate(timeout=300)
    assert rerun.returncode == 0, err
    assert "Traceback" not in err and "starting a new run" not in err  # round 1 resumed
    whole = tmp_path / "whole"
    uninterrupted = start(whole, "fast")
    _, err = uninterrupted.communicate(timeout=300)
    assert uninterrupted.returncode == 0, err
    assert _tree(killed) == _tree(whole)
    report, reference = (json.loads((out / "report.json").read_text()) for out in (killed, whole))
    assert report.keys() == reference.keys() and [r["round"] for r in report["rounds"]] == [1]
    assert report["rounds"][0]["training_images"] == state["pending"]["training_images"]
    assert "pending" not in json.loads((killed / "state.json").read_text())
