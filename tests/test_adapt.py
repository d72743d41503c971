"""Venue adaptation: pseudo-label checks, sampling, `kalicalib adapt` end to end, resume."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from helpers import write_tiny_release
from kalicalib import Camera
from kalicalib.adapt.finetune import FinetuneConfig, blend_weights
from kalicalib.adapt.inputs import Sampling, is_sequence_folder, sample_frames
from kalicalib.adapt.pseudo import (PseudoLabelConfig, judge, judge_tracked,
                                    neighbour_agreement, reason_kinds)
from kalicalib.adapt.video import TrackedFrame, spread_by_view
from kalicalib.challenge import write_ground_truth
from kalicalib.cli import main
from kalicalib.errors import InputError
from kalicalib.files import natural_key, write_image
from kalicalib.network.model import KaliCalibNet, NetConfig
from kalicalib.network.weights import load_checkpoint, save_release
from kalicalib import PAPER_GRID
from kalicalib.registration import Registrar
from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer
from kalicalib.video.cuts import thumbnail
from kalicalib.video.io import VideoWriter
from kalicalib.video.registrar import VideoConfig, VideoRegistrar

SIZE = (480, 270)


@pytest.fixture(scope="module")
def rendered():
    """Eight hold-out frames with their exact cameras."""
    renderer = SyntheticRenderer(seed=5, size=SIZE, appearance=AppearanceConfig(
        families="holdout", lens_distortion=False))
    return [renderer.frame(i) for i in range(8)]


def _registration(camera: Camera, confidence: float = 0.9, accepted: bool = True):
    """What judge reads of a Registration: status, confidence, refinement, camera."""
    return SimpleNamespace(ok=True, reason="", confidence=confidence, camera=camera,
                           refinement={"accepted": accepted})


def _shifted(camera: Camera, dx_cm: float, dy_cm: float) -> Camera:
    """The same camera, moved on the floor: a wrong registration of the same image."""
    return Camera(K=camera.K, R=camera.R, T=camera.T - camera.R @ np.array([dx_cm, dy_cm, 0.0]),
                  image_size=camera.image_size)


def test_the_pseudo_label_check_keeps_the_true_camera_and_rejects_wrong_ones(rendered):
    config = PseudoLabelConfig()
    kept = [judge(_registration(r.camera), r.image, config) for r in rendered]
    visible = [v for v in kept if v.samples >= config.min_samples]
    # strict on purpose: a true camera may miss a few lines hidden by players
    assert len(visible) >= 5 and sum(v.kept for v in visible) >= 0.7 * len(visible), [
        v.reason for v in kept]
    for shift in ((60.0, 0.0), (0.0, -60.0), (150.0, 80.0)):  # confidently wrong cameras
        for r in rendered:
            verdict = judge(_registration(_shifted(r.camera, *shift)), r.image, config)
            assert not verdict.kept, (shift, verdict)
    low = judge(_registration(rendered[0].camera, confidence=0.2), rendered[0].image, config)
    unrefined = judge(_registration(rendered[0].camera, accepted=False), rendered[0].image)
    assert not low.kept and "confidence" in low.reason
    assert not unrefined.kept and "refinement" in unrefined.reason


def test_neighbouring_video_samples_must_agree(rendered):
    P = rendered[0].camera.P
    assert neighbour_agreement(P, [], SIZE)
    assert neighbour_agreement(P, [P], SIZE)
    assert not neighbour_agreement(P, [_shifted(rendered[0].camera, 300.0, 0.0).P], SIZE)


def test_sampling_spreads_over_videos_and_skips_near_duplicates(tmp_path, rendered):
    video = tmp_path / "game.mp4"
    with VideoWriter(video, 25, SIZE) as out:
        for r in rendered[:4]:
            for _ in range(10):  # each view held for 10 frames: 40 frames, 4 distinct
                out.write(r.image)
    folder = tmp_path / "stills"
    folder.mkdir()
    for i, r in enumerate(rendered[4:]):
        write_image(folder / f"{i}.png", r.image)
    (folder / "9.png").write_bytes(b"not a png")
    stats = Sampling()
    stills = sorted(folder.iterdir(), key=natural_key)
    frames = list(sample_frames([video], stills, max_frames=100, stats=stats))
    from_video = [f for f in frames if f.group == str(video)]
    assert len(from_video) == 4 and stats.near_duplicates == 36  # one per held view
    assert len(frames) == 8 and len(stats.unreadable) == 1
    few = list(sample_frames([video], [], max_frames=2))
    assert len(few) == 2 and few[1].index >= 20  # spread over the video, not its start


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_release(tmp_path_factory.mktemp("weights") / "tiny.pt")


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    """24 rendered frames and their ground truth, as `kalicalib render` lays them out."""
    root = tmp_path_factory.mktemp("labelled")
    renderer = SyntheticRenderer(seed=9, size=(256, 144), appearance=AppearanceConfig(
        families="holdout", lens_distortion=False))
    (root / "images").mkdir()
    cameras = []
    for i in range(24):
        result = renderer.frame(i)
        write_image(root / "images" / f"{i}.png", result.image)
        cameras.append(result.camera)
    write_ground_truth(root / "ground_truth.json", cameras, (256, 144))
    return root


def test_no_frame_passing_is_exit_2_and_no_model(tmp_path, tiny, labelled, capsys):
    out = tmp_path / "adapted"
    rc = main(["adapt", str(labelled / "images"), "--out", str(out), "--weights", str(tiny),
               "--budget-minutes", "1", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "0 of 24 frames passed the pseudo-label check" in err.splitlines()[-1]
    assert "Traceback" not in err
    assert not (out / "model.pt").exists()


def test_adapt_with_labels_writes_a_model_that_predict_and_registrar_load(
        tmp_path, tiny, labelled, capsys, monkeypatch):
    from kalicalib.jobs import adapt as job

    calls = []
    real_round = job.run_round

    def killed_in_round_2(*args, **kwargs):
        calls.append(args[4])
        if len(calls) == 2:
            raise KeyboardInterrupt  # a kill during round 2
        return real_round(*args, **kwargs)

    monkeypatch.setattr(job, "run_round", killed_in_round_2)
    # a 30-minute budget at a slow 0.15 images/s: about 100 training images per round
    monkeypatch.setattr(job, "images_per_second", lambda *args, **kwargs: 0.15)
    out = tmp_path / "adapted"
    args = ["adapt", str(labelled / "images"), "--out", str(out), "--weights", str(tiny),
            "--labels", str(labelled / "ground_truth.json"), "--rounds", "2",
            "--budget-minutes", "30", "--blend", "0.5", "--quiet"]
    with pytest.raises(KeyboardInterrupt):  # (the CLI would turn it into exit 130)
        job.adapt([str(labelled / "images")], out, weights=tiny,
                  labels=labelled / "ground_truth.json", rounds=2, budget_minutes=30,
                  progress=False)
    state = json.loads((out / "state.json").read_text())
    assert [r["round"] for r in state["rounds"]] == [1] and not (out / "model.pt").exists()

    monkeypatch.setattr(job, "run_round", real_round)
    finished = []
    monkeypatch.setattr(job, "run_round", lambda *a, **k: finished.append(a[3]) or real_round(*a, **k))
    assert main(args) == 0
    assert finished == [out / "rounds" / "2"]  # round 1 was not redone
    report = json.loads((out / "report.json").read_text())
    assert [r["round"] for r in report["rounds"]] == [1, 2]
    assert report["rounds"][0]["exact_labels"] == 24 and report["frames"] == 24
    # a folder of stills (named 0.png … 23.png) is labelled frame by frame
    assert [(r["label_source"], r["frames"]) for r in report["sources"]] == [
        ("single frame", 24)]
    assert report["sources"][0]["kept"] + sum(report["sources"][0]["not_kept"].values()) >= 24
    assert set(report["labelled_error_cm"]) == {"before", "after"}
    assert (out / "report.png").stat().st_size > 1000
    assert report["blend"] == 0.5  # the release is the blend, not round 2's weights
    assert torch.equal(_weights(out / "model.pt")["encoder.conv1.weight"],
                       _weights(out / "blended.pt")["encoder.conv1.weight"])
    assert not torch.equal(_weights(out / "model.pt")["encoder.conv1.weight"],
                           _weights(out / "rounds" / "2" / "model.pt")["encoder.conv1.weight"])
    # the release names its start, which registers what the adapted weights fall back on
    assert torch.load(out / "model.pt", weights_only=True)["meta"]["rescue"] == str(tiny.resolve())
    registrar = Registrar.from_checkpoint(out / "model.pt")
    assert registrar.input_size == (128, 64) and registrar.rescue is not None
    pred = tmp_path / "pred"
    assert main(["predict", str(labelled / "images" / "0.png"), "--weights",
                 str(out / "model.pt"), "--out", str(pred), "--quiet"]) in (0, 2)
    assert len(json.loads((pred / "predictions.json").read_text())) == 1


def _weights(path):
    return torch.load(path, weights_only=True)["model"]


def test_blend_weights_is_the_weight_space_ensemble(tmp_path, tiny):
    start, tuned = tiny, tmp_path / "tuned.pt"
    model, meta = load_checkpoint(start)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p))
        model.encoder.bn1.running_var.mul_(3.0)
        model.encoder.bn1.num_batches_tracked.fill_(7)
    save_release(model, meta, tuned, fp16=False)
    out = blend_weights(start, tuned, tmp_path / "blend.pt", 0.25)
    a, b, c = _weights(start), _weights(tuned), _weights(out)
    for key in ("encoder.conv1.weight", "encoder.bn1.running_var", "encoder.layer4.0.conv2.weight"):
        torch.testing.assert_close(c[key].float(), 0.25 * b[key] + 0.75 * a[key],
                                   rtol=2e-3, atol=2e-3)  # (fp16 release)
    assert int(c["encoder.bn1.num_batches_tracked"]) == 7
    assert torch.load(out, weights_only=True)["meta"]["blend"]["share"] == 0.25
    assert Registrar.from_checkpoint(out).input_size == (128, 64)
    with pytest.raises(InputError, match="share"):
        blend_weights(start, tuned, tmp_path / "x.pt", 0.0)
    other = tmp_path / "other.pt"
    bigger = KaliCalibNet(NetConfig(width=16, nonlocal_stages=(4,)))
    save_release(bigger, {**meta, "net": bigger.config.as_dict()}, other, fp16=False)
    with pytest.raises(InputError, match="not the network"):
        blend_weights(other, tuned, tmp_path / "x.pt", 0.5)
    assert not (tmp_path / "x.pt").exists()


def test_bad_inputs_are_one_line_errors(tmp_path, tiny, capsys):
    rc = main(["adapt", str(tmp_path / "missing.mp4"), "--out", str(tmp_path / "o"),
               "--weights", str(tiny), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "missing.mp4" in err and len(err.strip().splitlines()) == 1
    onnx = tmp_path / "m.onnx"
    onnx.write_bytes(b"x")
    assert main(["adapt", str(tmp_path), "--out", str(tmp_path / "o2"), "--weights",
                 str(onnx), "--quiet"]) == 2
    assert "not an ONNX export" in capsys.readouterr().err
    rc = main(["adapt", str(tmp_path), "--out", str(tmp_path / "o3"), "--weights", str(tiny),
               "--zoom-share", "1.5", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "share" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o3").exists()
    rc = main(["adapt", str(tmp_path), "--out", str(tmp_path / "o4"), "--weights", str(tiny),
               "--blend", "0", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "blend" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o4").exists()


def test_the_blend_default_is_the_one_the_help_names(capsys):
    assert main(["adapt", "--help"]) == 0
    assert f"(default {FinetuneConfig.blend:g}," in " ".join(capsys.readouterr().out.split())


# ---------------------------------------------------------------- labels from the video registrar
PAN_SIZE = (640, 360)


@pytest.fixture(scope="module")
def panning(tmp_path_factory):
    """A 40-frame shot of one scene, panning and zooming, as a folder of numbered frames:
    (folder, images, cameras)."""
    renderer = SyntheticRenderer(seed=3, size=PAN_SIZE, appearance=AppearanceConfig(
        families="holdout", lens_distortion=False))
    cameras = [Camera.look_at([1420, 3300, -900], [500 + 30 * i, 650 + 3 * i, 0],
                              900 + 4 * i, PAN_SIZE, roll_deg=1.0) for i in range(40)]
    images = [renderer.render_camera(c, 0).image for c in cameras]
    folder = tmp_path_factory.mktemp("panning") / "frames"
    folder.mkdir()
    for i, image in enumerate(images):
        write_image(folder / f"frame_{i:04d}.png", image)
    return folder, images, cameras


class OracleRegistrar:
    """A stand-in network that registers a frame right only every 25th frame of the shot
    (recognised by its thumbnail, so also as a JPEG) and falls back on the others."""

    def __init__(self, images, cameras, every=25):
        self.thumbs = np.stack([thumbnail(im, (48, 27))[0] for im in images])
        self.cameras, self.every = cameras, every
        self.grid, self.fallback_camera = PAPER_GRID, None
        self.calls = 0

    def register(self, image):
        self.calls += 1
        i = int(np.argmin(np.abs(self.thumbs - thumbnail(image, (48, 27))[0]).mean((1, 2))))
        ok = i % self.every == 0
        camera = self.cameras[i] if ok else _shifted(self.cameras[i], 300.0, 0.0)
        H = camera.floor_homography
        return SimpleNamespace(ok=ok, reason="" if ok else "fallback: stub", confidence=0.9,
                               camera=camera, refinement={"accepted": ok},
                               homography_court_to_image=H / H[2, 2], status="ok")


def test_a_sequence_single_frames_cannot_label_trains_on_the_video_registrars_labels(
        tmp_path, tiny, panning, capsys, monkeypatch):
    from kalicalib.jobs import adapt as job

    folder, images, cameras = panning
    oracle = OracleRegistrar(images, cameras)
    monkeypatch.setattr(job, "_registrar", lambda *a: oracle)
    monkeypatch.setattr(job, "_video_registrar", lambda *a: VideoRegistrar(oracle, VideoConfig()))
    monkeypatch.setattr(job, "images_per_second", lambda *args, **kwargs: 0.15)
    # the same frames as stills (a glob): each labelled alone, 2 of 40 pass
    rc = main(["adapt", str(folder / "*.png"), "--out", str(tmp_path / "stills"), "--weights",
               str(tiny), "--rounds", "1", "--budget-minutes", "15", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "2 of 40 frames passed the pseudo-label check (need 20)" in err
    assert not (tmp_path / "stills" / "model.pt").exists()
    # the folder is a sequence: the video registrar tracks the two keyframes through the shot
    assert is_sequence_folder(folder)
    out = tmp_path / "video"
    assert main(["adapt", str(folder), "--out", str(out), "--weights", str(tiny),
                 "--rounds", "1", "--budget-minutes", "15", "--quiet"]) == 0
    assert (out / "model.pt").is_file()
    report = json.loads((out / "report.json").read_text())
    [source] = report["sources"]
    assert source["label_source"] == "video" and source["input"] == str(folder)
    assert source["kept"] >= 20 and source["registered"] >= source["kept"]
    assert source["kept"] + sum(source["not_kept"].values()) >= source["frames"]
    frames = json.loads((out / "frames.json").read_text())
    assert {f["label"] for f in frames["frames"]} == {"video"}
    assert frames["videos"][0]["frames"] == 40 and frames["videos"][0]["shots"] == 1
    assert len(frames["frames"]) == source["frames"] >= 20  # spread by view: 40 distinct
    # a rerun continues after the finished round: no training again
    monkeypatch.setattr(job, "run_round", lambda *a, **k: pytest.fail("round run again"))
    assert main(["adapt", str(folder), "--out", str(out), "--weights", str(tiny),
                 "--rounds", "1", "--budget-minutes", "15", "--quiet"]) == 0
    assert json.loads((out / "report.json").read_text())["rounds"] == report["rounds"]


def test_a_tracked_camera_the_frames_lines_reject_is_not_kept(rendered):
    """Tracking can carry a wrong camera into a frame: the frame's own lines decide."""
    r = rendered[0]
    right = judge_tracked(TrackedFrame(0, 0, "tracked", 0.9, r.camera), r.image)
    assert right.kept, right
    for shift in ((60.0, 0.0), (0.0, -60.0)):
        wrong = judge_tracked(TrackedFrame(0, 0, "tracked", 0.9, _shifted(r.camera, *shift)),
                              r.image)
        assert not wrong.kept and "line alignment" in wrong.reason, wrong
        assert reason_kinds(wrong.reason) == ["line alignment < 0.9"]
    fallback = judge_tracked(TrackedFrame(0, 0, "fallback", 0.0, r.camera), r.image)
    assert not fallback.kept and "fallback" in fallback.reason


def test_video_frames_are_sampled_across_shots_and_views(rendered):
    cams = [r.camera for r in rendered]
    frames = {}
    for t in range(30):  # shot 0: one static view; shot 1: a pan over three views
        frames[t] = TrackedFrame(t, 0, "tracked", 0.9, cams[0])
    for t in range(30, 90):
        frames[t] = TrackedFrame(t, 1, "tracked", 0.9, cams[1 + (t - 30) // 20])
    for t in range(90, 190):  # shot 2: no camera at all
        frames[t] = TrackedFrame(t, 2, "fallback", 0.0, cams[0])
    picked = spread_by_view(frames, 100)
    shots = [frames[t].shot for t in picked]
    assert shots.count(0) == 1  # a static shot is one view
    assert shots.count(1) == 3 and len({id(frames[t].camera) for t in picked if t >= 30 and
                                         t < 90}) == 3
    assert shots.count(2) == 4  # 25 frames apart
    few = spread_by_view(frames, 3)
    assert sorted(frames[t].shot for t in few) == [0, 1, 2]  # every shot before a second view


def test_the_sequence_rule_needs_numbered_names_and_continuous_pictures(tmp_path, panning,
                                                                        labelled):
    folder, images, _ = panning
    assert is_sequence_folder(folder)
    assert not is_sequence_folder(labelled / "images")  # 0.png … 23.png: stills
    gap = tmp_path / "gap"
    gap.mkdir()
    for i in list(range(10)) + [12]:
        write_image(gap / f"f{i}.png", images[i])
    assert not is_sequence_folder(gap)  # a gap in the numbers
    few = tmp_path / "few"
    few.mkdir()
    for i in range(9):
        write_image(few / f"f{i}.png", images[i])
    assert not is_sequence_folder(few)
