"""Training: configs, a short run's outputs, exact resume, the fallback camera."""

from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import BlankCourtFrames, tiny_raw
from helpers import tiny_sources as sources

from kalicalib.errors import InputError
from kalicalib.network.weights import load_checkpoint
from kalicalib.registration import average_camera
from kalicalib.training import train
from kalicalib.training.config import config_from_dict, load_config

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "kalicalib" / "configs"


def test_paper_config_is_the_papers_recipe():
    cfg = load_config(CONFIGS / "paper.yaml")
    assert cfg.input_size == (960, 540)
    assert (cfg.optim.lr, cfg.optim.batch_size, cfg.optim.epochs) == (1e-4, 2, 500)
    assert cfg.optim.lr_drop_epoch == 333
    assert cfg.loss.keypoint_weight == 1000 and cfg.loss.background_weight == 1
    assert cfg.net.n_channels == 94 and cfg.net.pretrained == "imagenet"
    aug = cfg.augment
    assert aug.flip and aug.color_jitter and (aug.brightness, aug.hue) == (0.7, 0.5)


def test_ablation_configs_change_one_thing_each():
    paper = load_config(CONFIGS / "paper.yaml")
    by_name = {p.stem: load_config(p) for p in sorted((CONFIGS / "ablation").glob("*.yaml"))}
    assert not by_name["no_color_jitter"].augment.color_jitter
    assert not by_name["no_flip"].augment.flip
    assert by_name["uniform_grid"].grid.sampling == "uniform"
    assert by_name["no_rims"].net.n_channels == 92
    nie = by_name["nie_et_al"]
    assert nie.grid.sampling == "uniform" and not nie.grid.with_rims
    assert nie.ablation_label
    for cfg in by_name.values():  # everything else stays the paper's
        assert cfg.optim == paper.optim and cfg.input_size == paper.input_size
    small = load_config(CONFIGS / "cpu_small.yaml")
    assert small.input_size == (192, 108) and small.net.width == 16


def test_config_errors_name_the_file_and_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("optim: {lrr: 1}\n")
    with pytest.raises(InputError, match="optim: unknown keys \\['lrr'\\]"):
        load_config(bad)
    bad.write_text("input_size: [100, 50]\n")
    with pytest.raises(InputError, match="bad.yaml: input_size"):
        load_config(bad)
    bad.write_text("colour: 1\n")
    with pytest.raises(InputError, match="unknown sections"):
        load_config(bad)
    with pytest.raises(InputError, match="config not found"):
        load_config(tmp_path / "missing.yaml")


def test_mean_camera_of_identical_cameras_is_that_camera():
    cam = BlankCourtFrames(1, (64, 48)).camera(0)
    mean = average_camera([cam, cam, cam], (64, 48))
    H0, H1 = cam.floor_homography, mean.floor_homography
    assert np.allclose(H1 / H1[2, 2], H0 / H0[2, 2], rtol=1e-6, atol=1e-9)


def test_short_run_writes_checkpoints_metrics_and_curves(tmp_path):
    cfg = config_from_dict(tiny_raw(augment={"color_jitter": True}))
    result = train(cfg, tmp_path / "run", *sources(), progress=False)
    run = tmp_path / "run"
    for name in ("last.pt", "best.pt", "model.pt", "metrics.csv", "curves.png"):
        assert (run / name).is_file(), name
    assert [r["epoch"] for r in result.history] == [1, 2]
    assert all(np.isfinite(r["val_mse_cm"]) and r["val_n"] == 2 for r in result.history)
    lines = (run / "metrics.csv").read_text().splitlines()
    assert lines[0].startswith("epoch,step,lr,train_loss") and len(lines) == 3
    model, meta = load_checkpoint(run / "model.pt")
    assert meta["input_size"] == [64, 48] and meta["grid"]["court"] == "fiba"
    assert set(meta["mean_camera"]) >= {"P", "K", "R", "T"}
    with torch.no_grad():
        assert model(torch.zeros(1, 3, 48, 64)).shape == (1, 94, 12, 16)
    best_model, best_meta = load_checkpoint(run / "best.pt")  # training checkpoints load too
    assert best_meta == meta
    best_epoch = min(result.history, key=lambda r: r["val_mse_cm"])["epoch"]
    assert torch.load(run / "best.pt", weights_only=True)["epoch"] == best_epoch
    for k, v in best_model.state_dict().items():  # the release holds the best weights, fp16
        assert torch.allclose(model.state_dict()[k].float(), v.float(), atol=1e-2, rtol=1e-3), k
    with pytest.raises(InputError, match="already holds a run"):
        train(cfg, run, *sources(), progress=False)


def _killed_run(cfg_raw: dict, out: str, kill_at_step: int) -> None:
    """Child process: train until ``kill_at_step``, then SIGKILL itself (no cleanup runs)."""
    import os
    import signal

    torch.set_num_threads(1)

    def kill(step):
        if step == kill_at_step:
            os.kill(os.getpid(), signal.SIGKILL)

    train(config_from_dict(cfg_raw), out, *sources(), progress=False, step_callback=kill)


def test_resume_after_a_kill_matches_an_uninterrupted_run(tmp_path):
    import multiprocessing

    raw = tiny_raw(optim={"epochs": 3}, run={"val_every": 2})
    full = train(config_from_dict(raw), tmp_path / "full", *sources(), progress=False)

    child = multiprocessing.get_context("spawn").Process(
        target=_killed_run, args=(raw, str(tmp_path / "cut"), 5))  # mid-epoch 3 (2 steps/epoch)
    child.start()
    child.join(120)
    assert child.exitcode == -9, child.exitcode
    assert torch.load(tmp_path / "cut" / "last.pt", weights_only=True)["epoch"] == 2
    assert not (tmp_path / "cut" / "model.pt").exists()  # it never finished
    resumed = train(config_from_dict(raw), tmp_path / "cut", *sources(), progress=False,
                    resume=True)
    a, b = full.model.state_dict(), resumed.model.state_dict()
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a), "resumed weights differ"
    assert [r["train_loss"] for r in full.history] == [r["train_loss"] for r in resumed.history]
    assert resumed.history[-1]["val_mse_cm"] == full.history[-1]["val_mse_cm"]


def test_amp_dtype_is_cuda_only(monkeypatch):
    from kalicalib.training.env import amp_dtype

    cfg = config_from_dict(tiny_raw())
    assert amp_dtype(cfg.run.amp, torch.device("cpu")) is None
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda: False)
    assert amp_dtype(cfg.run.amp, torch.device("cuda")) == torch.float16
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda: True)
    assert amp_dtype(cfg.run.amp, torch.device("cuda")) == torch.bfloat16
    off = config_from_dict(tiny_raw(run={"amp": "off"}))
    assert amp_dtype(off.run.amp, torch.device("cuda")) is None


def test_resume_refuses_another_network(tmp_path):
    cfg = config_from_dict(tiny_raw(optim={"epochs": 1}))
    train(cfg, tmp_path / "run", *sources(), progress=False)
    other = config_from_dict(tiny_raw(optim={"epochs": 2}, net={"width": 16}))
    with pytest.raises(InputError, match="another 'net'"):
        train(other, tmp_path / "run", *sources(), progress=False, resume=True)


def test_init_starts_every_weight_from_a_release_file(tmp_path):
    train(config_from_dict(tiny_raw(optim={"epochs": 1})), tmp_path / "a", *sources(),
          progress=False)
    release, _ = load_checkpoint(tmp_path / "a" / "model.pt")
    frozen = tiny_raw(init=str(tmp_path / "a" / "model.pt"), input_size=[80, 48],
                      optim={"epochs": 1, "lr": 0.0, "weight_decay": 0.0})
    result = train(config_from_dict(frozen), tmp_path / "b", *sources(size=(80, 48)),
                   progress=False)
    ours, theirs = result.model.state_dict(), release.state_dict()
    params = [k for k in ours if "running" not in k and "num_batches" not in k]
    assert all(torch.equal(ours[k], theirs[k]) for k in params)
    fresh = train(config_from_dict(tiny_raw(optim={"epochs": 1, "lr": 0.0})), tmp_path / "c",
                  *sources(), progress=False).model.state_dict()
    assert not all(torch.equal(fresh[k], theirs[k]) for k in params)  # seeds alone differ


def test_init_refuses_another_network_or_grid(tmp_path):
    train(config_from_dict(tiny_raw(optim={"epochs": 1})), tmp_path / "a", *sources(),
          progress=False)
    init = str(tmp_path / "a" / "model.pt")
    wider = config_from_dict(tiny_raw(init=init, net={"width": 16}))
    with pytest.raises(InputError, match=r"network differs .*\['width'\]"):
        train(wider, tmp_path / "b", *sources(), progress=False)
    uniform = config_from_dict(tiny_raw(init=init, grid={"sampling": "uniform"}))
    with pytest.raises(InputError, match="keypoint grid"):
        train(uniform, tmp_path / "c", *sources(), progress=False)
    with pytest.raises(InputError, match="not found"):
        train(config_from_dict(tiny_raw(init=str(tmp_path / "nope.pt"))), tmp_path / "d",
              *sources(), progress=False)
    with pytest.raises(InputError, match="init: expected a path"):
        config_from_dict(tiny_raw(init=3))


def test_the_fine_tune_config_matches_the_bundled_model():
    import dataclasses

    from kalicalib.network.meta import bundled_weights_path
    from kalicalib.network.model import KaliCalibNet
    from kalicalib.network.weights import load_init

    config = dataclasses.replace(load_config(CONFIGS / "release_cpu_ft.yaml"), init="bundled")
    model = KaliCalibNet(config.net)
    load_init(model, config.init, config.grid)
    bundled, _ = load_checkpoint(bundled_weights_path())
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(),
                                                 bundled.state_dict().values()))


def test_train_command_on_a_kaggle_layout_folder(tmp_path, capsys):
    import yaml
    from helpers import write_kaggle_fixture
    from test_model import torchvision_resnet18_state_dict

    from kalicalib.cli import main

    write_kaggle_fixture(tmp_path / "kaggle")
    weights = tmp_path / "resnet18.pth"
    torch.save(torchvision_resnet18_state_dict(), weights)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(tiny_raw(optim={"epochs": 1})))
    args = ["train", "--config", str(cfg), "--out", str(tmp_path / "run"), "--data",
            str(tmp_path / "kaggle"), "--quiet", "--pretrained", str(weights)]
    assert main(args) == 2  # width 8 matches no ImageNet tensor shape
    assert "no ResNet-18 encoder key matches" in capsys.readouterr().err
    assert main(args[:-2]) == 0
    out = capsys.readouterr().out
    assert "trained 1 epochs" in out and "best val" in out
    state = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    assert state["history"][0]["val_n"] == 2  # fold B: one instant, two cameras
    assert main(["train", "--config", str(cfg), "--out", str(tmp_path / "x"), "--data",
                 str(tmp_path / "nowhere")]) == 2


def test_run_without_validation_and_tensorboard_events(tmp_path, monkeypatch):
    import sys
    import types

    events = []

    class FakeWriter:  # stands in for torch.utils.tensorboard.SummaryWriter
        def __init__(self, log_dir):
            events.append(("open", log_dir))

        def add_scalar(self, tag, value, step):
            events.append((tag, step))

        def flush(self):
            pass

        def close(self):
            events.append(("close", None))

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard",
                        types.SimpleNamespace(SummaryWriter=FakeWriter))
    cfg = config_from_dict(tiny_raw(optim={"epochs": 2}, run={"tensorboard": True}))
    result = train(cfg, tmp_path / "run", BlankCourtFrames(4, (64, 48), seed=1), None,
                   progress=False)
    run = tmp_path / "run"
    assert not (run / "best.pt").exists() and (run / "model.pt").is_file()
    assert (run / "curves.png").stat().st_size > 1000
    assert result.best_val_mse_cm == float("inf") and "val_mse_cm" not in result.history[-1]
    assert ("train_loss", 1) in events and ("train_loss", 2) in events
    assert events[0] == ("open", str(run / "tensorboard")) and events[-1] == ("close", None)


def test_mean_camera_of_real_poses_is_a_plausible_fallback(pose_files, dsr_val_path):
    from kalicalib.challenge import read_ground_truth
    from kalicalib.metric import per_image_errors_cm

    earlier = [p for p in pose_files if p.name != dsr_val_path.name]
    if not earlier:
        pytest.skip("needs a second pose file besides dsr_val.json")
    cameras = [c for p in earlier for c in read_ground_truth(p)[1]]
    mean = average_camera(cameras, (960, 540))
    gt = np.stack([c.P for c in read_ground_truth(dsr_val_path)[1]])
    error = per_image_errors_cm(np.repeat(mean.P[None], len(gt), axis=0), gt).mean()
    # measured 505.9 cm; the challenge's constant camera scores 489.13, no camera 828.11
    assert 400 < error < 560, error
