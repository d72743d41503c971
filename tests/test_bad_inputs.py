"""The bad-input catalogue: every command meets hostile input with one line, exit 2, no
traceback and nothing half-written; runs survive kills and each other; untrusted files never
run code. The numbers in the comments are the items of the reliability issue."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from helpers import (tiny_raw, tiny_sources, write_kaggle_fixture, write_pickle_bomb,
                     write_tiny_release)

from kalicalib.camera import Camera
from kalicalib.challenge import camera_to_entry, write_ground_truth, write_predictions
from kalicalib.cli import main
from kalicalib.files import LOCK_NAME, write_image
from kalicalib.synthetic.blank import broadcast_camera, render_blank_court

SIZE = (960, 540)
CAMERA = Camera.look_at([1400, 3000, -1000], [900, 750, 0], 1200, SIZE)
ZERO_P = {"P": [0.0] * 12}


def one_line_error(capsys, code, *names) -> str:
    """Assert a clean input error: exit 2, one stderr line naming each of ``names``."""
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert err.count("\n") == 0 and err.startswith("kalicalib: error:"), err
    assert "Traceback" not in err and "weights_only=False" not in err
    for name in names:
        assert str(name) in err, (name, err)
    return err


def no_leftovers(folder: Path) -> list[str]:
    """Temporary files of interrupted writes (there must be none)."""
    return sorted(p.name for p in Path(folder).rglob(".*.tmp"))


@pytest.fixture
def gt(tmp_path) -> Path:
    path = tmp_path / "gt.json"
    write_ground_truth(path, [CAMERA, CAMERA])
    return path


@pytest.fixture
def pred(tmp_path) -> Path:
    path = tmp_path / "pred.json"
    write_predictions(path, [CAMERA, CAMERA])
    return path


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory) -> Path:
    return write_tiny_release(tmp_path_factory.mktemp("w") / "tiny.pt")


@pytest.fixture
def frame_png(tmp_path) -> Path:
    camera = broadcast_camera((192, 108))
    path = tmp_path / "frame.png"
    write_image(path, render_blank_court(camera, (192, 108)))
    return path


# ------------------------------------------------------------------------------- evaluate
def _gt_with_header(path: Path, header: dict, views: list[dict]) -> Path:
    path.write_text(json.dumps([header, *views]))
    return path


@pytest.mark.parametrize("header, message", [
    ({"width": "wide", "height": 540}, "'width' is not a list of numbers"),   # 3
    ({"width": 1e12, "height": 540}, "'width' must be a whole number"),      # 9
    ({"width": 0, "height": 0}, "'width' must be a whole number"),           # 9
    ({"width": -960, "height": 540}, "'width' must be a whole number"),      # 9
    ({"width": 960.5, "height": 540}, "'width' must be a whole number"),
])
def test_evaluate_rejects_bad_header_sizes(tmp_path, pred, capsys, header, message):
    gt = _gt_with_header(tmp_path / "gt.json", header, [camera_to_entry(CAMERA)] * 2)
    code = main(["evaluate", str(pred), str(gt)])
    one_line_error(capsys, code, "gt.json'[0]", message)


def test_evaluate_per_image_into_a_folder_is_an_error(pred, gt, tmp_path, capsys):  # 4
    folder = tmp_path / "a_folder"
    folder.mkdir()
    code = main(["evaluate", str(pred), str(gt), "--per-image", str(folder)])
    one_line_error(capsys, code, "a_folder", "is a folder")
    assert list(folder.iterdir()) == []


def test_evaluate_indices_count_the_header_and_name_the_bad_numbers(tmp_path, pred, capsys):
    entry = camera_to_entry(CAMERA)
    bad = {**entry, "P": entry["P"][:5] + [float("nan")] + entry["P"][6:]}
    gt = _gt_with_header(tmp_path / "gt.json", {"width": 960, "height": 540}, [entry, bad])
    code = main(["evaluate", str(pred), str(gt)])  # 19: the bad view is element 2 of the file
    one_line_error(capsys, code, "gt.json'[2]", "non-finite values at positions [5]")


def test_evaluate_warns_once_about_predictions_without_p(gt, tmp_path, capsys):  # 19
    path = tmp_path / "pred.json"
    path.write_text(json.dumps([camera_to_entry(CAMERA), {"status": "error"}]))
    assert main(["evaluate", str(path), str(gt), "--json"]) == 0
    err = capsys.readouterr().err
    assert err.count("warning:") == 1 and "1 of 2 predictions have no P" in err


@pytest.mark.parametrize("content, message", [
    ("", "not valid JSON"), ("{}", "expected a JSON list"), ("[1, 2]", "expected an object"),
    ('[{"P": [1, 2]}, {"P": [1]}]', "must hold 12 numbers"),
])
def test_evaluate_bad_prediction_files(gt, tmp_path, capsys, content, message):
    path = tmp_path / "bad.json"
    path.write_text(content)
    one_line_error(capsys, main(["evaluate", str(path), str(gt)]), "bad.json", message)


# -------------------------------------------------------------------------------- overlay
@pytest.mark.parametrize("extra, message", [
    (["--thickness", "-5"], "--thickness: must be ≥ 1"),                          # 6
    (["--thickness", "thick"], "--thickness: expected a whole number"),
])
def test_overlay_bad_arguments(tmp_path, frame_png, capsys, extra, message):
    camera = tmp_path / "cam.json"
    camera.write_text(json.dumps(camera_to_entry(CAMERA)))
    code = main(["overlay", str(frame_png), "--camera", str(camera), "--out",
                 str(tmp_path / "o.png"), *extra])
    one_line_error(capsys, code, message)
    assert not (tmp_path / "o.png").exists()


@pytest.mark.parametrize("camera_json, out_name, message", [
    (ZERO_P, "o.png", "singular"),                                                # 5
    (camera_to_entry(CAMERA), "o.xyz", "unknown image type '.xyz'"),               # 6
    ({"P": [1.0] * 11}, "o.png", "must hold 12 numbers"),
    ([camera_to_entry(CAMERA), camera_to_entry(CAMERA)], "o.png", "expected an object"),
])
def test_overlay_bad_cameras_and_outputs(tmp_path, frame_png, capsys, camera_json, out_name,
                                         message):
    camera = tmp_path / "cam.json"
    camera.write_text(json.dumps(camera_json))
    code = main(["overlay", str(frame_png), "--camera", str(camera), "--out",
                 str(tmp_path / out_name)])
    one_line_error(capsys, code, message)
    assert not (tmp_path / out_name).exists() and no_leftovers(tmp_path) == []


def test_overlay_into_a_path_below_a_file(tmp_path, frame_png, capsys):
    camera = tmp_path / "cam.json"
    camera.write_text(json.dumps(camera_to_entry(CAMERA)))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = main(["overlay", str(frame_png), "--camera", str(camera), "--out",
                 str(blocker / "o.png")])
    one_line_error(capsys, code, "is a file, not a folder")


# --------------------------------------------------------------------------------- render
def test_render_into_an_existing_file(tmp_path, capsys):  # 7
    target = tmp_path / "taken"
    target.write_text("x")
    code = main(["render", "--random", "1", "--out", str(target), "--quiet"])
    one_line_error(capsys, code, "taken", "not a folder")
    assert target.read_text() == "x"


def test_render_poses_with_an_all_zero_p(tmp_path, capsys):  # 5
    poses = tmp_path / "poses.json"
    poses.write_text(json.dumps([{"width": 960, "height": 540}, ZERO_P]))
    code = main(["render", "--poses", str(poses), "--out", str(tmp_path / "o"), "--quiet"])
    one_line_error(capsys, code, "poses.json'[1]", "singular")
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------ predict / export
def test_empty_weights_file(tmp_path, frame_png, capsys):  # 1
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    code = main(["predict", str(frame_png), "--weights", str(empty), "--out",
                 str(tmp_path / "out"), "--quiet"])
    one_line_error(capsys, code, "empty.pt", "not a readable PyTorch file")
    code = main(["export", "--weights", str(empty), "--onnx", str(tmp_path / "m.onnx")])
    one_line_error(capsys, code, "empty.pt")
    assert not (tmp_path / "m.onnx").exists()


@pytest.mark.parametrize("command", ["predict", "export", "demo"])
def test_pickled_weights_never_run(tmp_path, frame_png, capsys, command):  # 17
    marker = tmp_path / "pwned"
    bomb = write_pickle_bomb(tmp_path / "bomb.pt", marker)
    argv = {"predict": ["predict", str(frame_png), "--out", str(tmp_path / "o"), "--quiet"],
            "export": ["export", "--onnx", str(tmp_path / "m.onnx")],
            "demo": ["demo", "--out", str(tmp_path / "d"), "--frames", "1"]}[command]
    one_line_error(capsys, main([*argv, "--weights", str(bomb)]), "bomb.pt", "refused")
    assert not marker.exists()


def test_onnx_weights_without_onnxruntime(tmp_path, frame_png, capsys, monkeypatch):  # 2
    model = tmp_path / "model.onnx"
    model.write_bytes(b"not really onnx")
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    code = main(["predict", str(frame_png), "--weights", str(model), "--out",
                 str(tmp_path / "o"), "--quiet"])
    one_line_error(capsys, code, "onnxruntime is not installed", "kalicalib[onnx]")


def test_training_without_albumentations_names_the_package(monkeypatch):  # 2
    from kalicalib.datasets.augment import AugmentConfig, Augmenter
    from kalicalib.errors import InputError

    monkeypatch.setitem(sys.modules, "albumentations", None)
    with pytest.raises(InputError, match="albumentations is not installed: pip install"):
        Augmenter(AugmentConfig(color_jitter=True))


def test_predict_exits_2_when_no_input_registered(tmp_path, tiny_weights, capsys):  # 10
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"junk")
    code = main(["predict", str(bad), str(tmp_path / "gone.png"), "--weights",
                 str(tiny_weights), "--out", str(tmp_path / "o"), "--quiet"])
    captured = capsys.readouterr()
    assert code == 2 and "2 errors" in captured.out and "Traceback" not in captured.err
    entries = json.loads((tmp_path / "o" / "predictions.json").read_text())
    assert [e["status"] for e in entries] == ["error", "error"]


def test_colliding_stems_get_unique_stable_names(tmp_path, tiny_weights, frame_png):  # 11
    from kalicalib.jobs.predict import predict

    inputs = []
    for folder, name in (("a", "2.png"), ("b", "2.png"), ("c", "2-2.png")):
        (tmp_path / folder).mkdir()
        inputs.append(tmp_path / folder / name)
        inputs[-1].write_bytes(frame_png.read_bytes())
    out = tmp_path / "out"
    first = predict([str(p) for p in inputs], out, weights=tiny_weights, progress=False)
    records = sorted(p.name for p in out.glob("*.json") if p.name != "predictions.json")
    assert first.ok + first.fallback == 3 and len(records) == 3
    again = predict([str(p) for p in inputs], out, weights=tiny_weights, progress=False)
    assert again.skipped == 3


def test_links_in_an_input_folder_are_reported(tmp_path, tiny_weights, frame_png, capsys):  # 12
    folder = tmp_path / "frames"
    folder.mkdir()
    (folder / "0.png").write_bytes(frame_png.read_bytes())
    (folder / "1.png").symlink_to(tmp_path / "nowhere.png")   # dangling, looks like an image
    (folder / "more").symlink_to(tmp_path)                     # a link to a folder
    code = main(["predict", str(folder), "--weights", str(tiny_weights), "--out",
                 str(tmp_path / "o"), "--quiet"])
    captured = capsys.readouterr()
    assert code == 0
    assert "1.png': broken link" in captured.err and "'more' (link to a folder)" in captured.err
    entries = json.loads((tmp_path / "o" / "predictions.json").read_text())
    assert len(entries) == 2 and entries[1]["status"] == "error"


def test_a_second_predict_into_a_locked_folder(tmp_path, tiny_weights, frame_png, capsys):  # 15
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (out / LOCK_NAME).write_text(f"{holder.pid}\n")
        code = main(["predict", str(frame_png), "--weights", str(tiny_weights), "--out",
                     str(out), "--quiet"])
        one_line_error(capsys, code, "in use by another kalicalib predict process",
                       f"pid {holder.pid}")
        assert not (out / "predictions.json").exists()
    finally:
        holder.kill()
        holder.wait()
    # the holder is gone: its stale lock is taken over, and released at the end
    assert main(["predict", str(frame_png), "--weights", str(tiny_weights), "--out",
                 str(out), "--quiet"]) == 0
    assert not (out / LOCK_NAME).exists()


SLOW_PREDICT = textwrap.dedent("""
    import sys, time
    from kalicalib.jobs.predict import predict
    from kalicalib.registration import Registrar

    class Slow(Registrar):  # slow post-processing, one image per batch
        def register_reading(self, images, reading):
            time.sleep(0.25)
            return super().register_reading(images, reading)

    import kalicalib.jobs.predict as job
    job.Registrar = Slow
    if sys.argv[4] == "cli":  # as `kalicalib predict`, signal handling included
        from kalicalib.cli import main
        sys.exit(main(["predict", sys.argv[2], "--weights", sys.argv[1], "--out", sys.argv[3],
                       "--quiet", "--batch-size", "1"]))
    predict([sys.argv[2]], sys.argv[3], weights=sys.argv[1], progress=False, flush_every_s=0.0,
            batch_size=1)
""")


def _frames_folder(tmp_path, frame_png, n) -> Path:
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(n):
        (folder / f"{i}.png").write_bytes(frame_png.read_bytes())
    return folder


def _start_slow(tmp_path, tiny_weights, folder, mode) -> tuple[subprocess.Popen, Path]:
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", SLOW_PREDICT, str(tiny_weights), str(folder),
                             str(out), mode], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while len([p for p in out.glob("*.json") if p.name != "predictions.json"]) < 3:
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.05)
    return proc, out


@pytest.mark.parametrize("how", ["kill -9", "SIGTERM"])
def test_a_killed_predict_leaves_its_finished_items_usable(tmp_path, tiny_weights, frame_png,
                                                           how):  # 14
    folder = _frames_folder(tmp_path, frame_png, 30)
    proc, out = _start_slow(tmp_path, tiny_weights, folder,
                            "api" if how == "kill -9" else "cli")
    proc.send_signal(signal.SIGKILL if how == "kill -9" else signal.SIGTERM)
    proc.wait(timeout=60)
    entries = json.loads((out / "predictions.json").read_text())
    assert len(entries) == 30
    done = [e for e in entries if e.get("status") in ("ok", "fallback")]
    assert len(done) >= 2 and all("P" in e for e in done)
    assert entries[-1]["status"] == "pending"
    if how == "SIGTERM":
        assert proc.returncode == 130 and not (out / LOCK_NAME).exists()
        assert no_leftovers(out) == []
    # a kill -9 may land mid-write: predictions.json stays whole (the rename is atomic), the
    # temporary file is left, and the rerun (taking over the dead run's lock) removes it
    from kalicalib.jobs.predict import predict

    again = predict([str(folder)], out, weights=tiny_weights, progress=False)
    assert again.skipped >= len(done) and again.ok + again.fallback == 30
    assert no_leftovers(out) == [] and not (out / LOCK_NAME).exists()


# ---------------------------------------------------------------------------------- train
@pytest.mark.parametrize("override, message", [                                    # 8
    ({"optim": {"lr": -0.1}}, "config optim: lr must be ≥ 0"),
    ({"optim": {"lr": "1e-4"}}, "lr must be float, got '1e-4' (YAML reads 1e-4 as text"),
    ({"seed": "abc"}, "seed must be a whole number"),
    ({"optim": {"batch_size": 1.5}}, "batch_size must be int"),
    ({"run": {"num_workers": -1}}, "num_workers: must be ≥ 0"),
    ({"augment": {"flip": "yes"}}, "flip must be bool"),
    ({"grid": {"court": "wnba"}}, "unknown court 'wnba'"),
])
def test_train_config_values_are_checked(tmp_path, capsys, override, message):
    import yaml

    config = tmp_path / "bad.yaml"
    config.write_text(yaml.safe_dump(tiny_raw(**override)))
    code = main(["train", "--config", str(config), "--out", str(tmp_path / "run"),
                 "--synthetic", "--quiet"])
    one_line_error(capsys, code, message)
    assert not (tmp_path / "run").exists()


def _tiny_config(**over):
    from kalicalib.training.config import config_from_dict

    return config_from_dict(tiny_raw(**over))


def _sources():
    return tiny_sources(6, 2)


def test_resume_in_an_empty_folder_says_it_starts_afresh(tmp_path, capsys):  # 16
    from kalicalib.training import train

    train(_tiny_config(optim={"epochs": 1}), tmp_path / "run", *_sources(), resume=True,
          progress=False)
    err = capsys.readouterr().err
    assert "--resume" in err and "holds no last.pt; starting a new run" in err


def test_a_kill_between_last_and_best_is_repaired_on_resume(tmp_path, monkeypatch):  # 13
    import torch

    import kalicalib.training.loop as loop
    from kalicalib.network.weights import load_checkpoint, read_state_dict

    scores = iter([100.0, 50.0])  # epoch 2 improves on epoch 1
    monkeypatch.setattr(loop, "evaluate", lambda *a, **k: {
        "val_loss": 1.0, "val_mse_cm": next(scores), "val_median_cm": 1.0,
        "val_fallback": 0.0, "val_n": 2})
    save = loop._Run.save

    def killed_before_best(self, path):
        if path.name == "best.pt" and self.epoch == 2:
            raise KeyboardInterrupt  # the kill
        save(self, path)

    monkeypatch.setattr(loop._Run, "save", killed_before_best)
    run = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        loop.train(_tiny_config(), run, *_sources(), progress=False)
    (run / ".kalicalib-last.pt.orphan.tmp").write_bytes(b"half a write")
    monkeypatch.setattr(loop._Run, "save", save)
    result = loop.train(_tiny_config(), run, *_sources(), resume=True, progress=False)
    assert result.best_val_mse_cm == 50.0
    assert read_state_dict(run / "best.pt", "checkpoint")["epoch"] == 2
    last = read_state_dict(run / "last.pt", "checkpoint")["model"]
    released, _ = load_checkpoint(run / "model.pt")
    for key, value in released.state_dict().items():
        torch.testing.assert_close(value, last[key].to(value.dtype), atol=2e-3, rtol=2e-3)  # fp16
    assert no_leftovers(run) == []


@pytest.mark.parametrize("where", ["init", "pretrained", "resume"])
def test_training_never_unpickles_code(tmp_path, where):  # 17
    from kalicalib.errors import InputError
    from kalicalib.training import train

    marker = tmp_path / "pwned"
    bomb = write_pickle_bomb(tmp_path / "bomb.pt", marker)
    run = tmp_path / "run"
    over = {"init": {"init": str(bomb)}, "pretrained": {"net": {"pretrained": str(bomb)}},
            "resume": {}}[where]
    if where == "resume":
        run.mkdir()
        write_pickle_bomb(run / "last.pt", marker)
    with pytest.raises(InputError, match="refused"):
        train(_tiny_config(**over), run, *_sources(), resume=where == "resume", progress=False)
    assert not marker.exists()


def test_a_planted_imagenet_cache_file_never_runs(tmp_path, monkeypatch):  # 17
    import torch

    from kalicalib.errors import InputError
    from kalicalib.network.model import KaliCalibNet, NetConfig
    from kalicalib.network.weights import load_pretrained_encoder

    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    (tmp_path / "hub" / "checkpoints").mkdir(parents=True)
    marker = tmp_path / "pwned"
    write_pickle_bomb(tmp_path / "hub" / "checkpoints" / "resnet18-f37072fd.pth", marker)
    with pytest.raises(InputError, match="holds pickled objects"):
        load_pretrained_encoder(KaliCalibNet(NetConfig(width=8)), "imagenet")
    assert not marker.exists()


# -------------------------------------------------------------------------------- dataset
@pytest.mark.parametrize("arena", ["../outside", "/etc"])
def test_dataset_paths_never_leave_the_root(tmp_path, capsys, arena):  # 18
    root = tmp_path / "data"
    write_kaggle_fixture(root)
    instants = json.loads((root / "basketball-instants-dataset.json").read_text())
    instants[0]["arena_label"] = arena
    (root / "basketball-instants-dataset.json").write_text(json.dumps(instants))
    assert main(["dataset", "info", str(root), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert any("leave the dataset folder" in p for p in report["problems"])
    assert report["views_per_split"]["all"] == 4  # the other two arenas' views


# ----------------------------------------------------------------------- demo, ablate, cli
@pytest.mark.parametrize("argv, message", [
    (["demo", "--frames", "0"], "--frames: must be ≥ 1"),
    (["demo", "--weights", "missing.pt"], "missing.pt"),
    (["ablate", "--out", "o", "--synthetic", "--configs", "nope.yaml"], "nope.yaml"),
    (["predict", "x.png", "--out", "o", "--batch-size", "0"], "--batch-size: must be ≥ 1"),
    (["render", "--random", "-3", "--out", "o"], "--random: must be ≥ 1"),
    (["train", "--config", "paper", "--out", "o"], "one of the arguments --data --synthetic"),
    (["bogus"], "invalid choice: 'bogus'"),
])
def test_usage_and_argument_errors_are_one_line(tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    one_line_error(capsys, main(argv), message)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("extra, message", [
    (["--index", "99"], "--index: 99 is outside the"),
    (["--split", "bogus"], "bogus"),
    (["--index", "-1"], "--index: must be ≥ 0"),
])
def test_dataset_sample_bad_arguments(tmp_path, capsys, extra, message):
    root = tmp_path / "data"
    write_kaggle_fixture(root)
    code = main(["dataset", "sample", str(root), "--out", str(tmp_path / "s.png"), *extra])
    one_line_error(capsys, code, message)
    assert not (tmp_path / "s.png").exists()


def test_a_plain_install_has_what_the_main_job_needs():  # 2
    import tomllib

    pyproject = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    core = " ".join(pyproject["project"]["dependencies"])
    for package in ("torch", "albumentations", "opencv-python-headless", "numpy"):
        assert package in core, package
