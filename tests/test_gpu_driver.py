"""The prepared GPU run (benchmarks/gpu) end to end on CPU with tiny settings: the driver
trains a few steps at 64×36 with two rendering workers, writes its release files in parts,
and join.py reassembles them against the manifest's SHA-256 — so the device command cannot
rot while no GPU is lent."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import POSES_DIR

REPO = Path(__file__).resolve().parents[1]
GPU = REPO / "benchmarks" / "gpu"
POOL = POSES_DIR / "dsr_val_2022-04.json"


def _run(*args, **kw) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(GPU)])}
    return subprocess.run([sys.executable, *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=REPO, **kw)


@pytest.fixture(scope="module")
def gpu_run(tmp_path_factory):
    if not POOL.is_file():
        pytest.skip(f"real poses not available: {POOL} is absent")
    out = tmp_path_factory.mktemp("gpu_out")
    done = _run(GPU / "train_960.py", "--out", out, "--work", out.parent / "work",
                "--device", "cpu", "--size", "64x36", "--workers", "2", "--batch", "2",
                "--max-steps", "2", "--val-per-set", "1", "--budget-s", "300",
                "--part-mib", "12", "--poses", POOL, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    return out, done.stdout


@pytest.fixture(scope="module")
def joined(gpu_run, tmp_path_factory):
    """join.py's output folder for the run's parts."""
    out, _ = gpu_run
    dest = tmp_path_factory.mktemp("joined")
    done = _run(GPU / "join.py", out, "--dest", dest)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("SHA-256 matches the manifest") == len(
        json.loads((out / "manifest.json").read_text())["files"])
    return dest


def test_driver_writes_parts_and_a_manifest(gpu_run):
    out, stdout = gpu_run
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["steps"] == 2 and manifest["frames"] == 4 and manifest["batch"] == 2
    assert manifest["input_size"] == [64, 36]
    assert [r["step"] for r in manifest["history"]] == [0, 2]  # the start, then the end
    assert all(r["n"] == 6 for r in manifest["history"])  # one frame of each of six sets
    assert set(manifest["files"]) <= {"best", "last"} and "best" in manifest["files"]
    for entry in manifest["files"].values():
        assert all(p["size"] <= 12 * 2 ** 20 for p in entry["parts"])
        assert len(entry["parts"]) == 3  # 28 MiB of fp16 weights in 12 MiB parts
        assert sum(p["size"] for p in entry["parts"]) == entry["size"]
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["manifest.json"] + [p["file"] for e in manifest["files"].values() for p in e["parts"]])
    assert "validation at step 0" in stdout and "validation at step 2" in stdout


def test_join_reassembles_a_loadable_release(gpu_run, joined):
    out, _ = gpu_run
    tmp_path = joined
    manifest = json.loads((out / "manifest.json").read_text())
    from kalicalib.challenge import camera_from_entry
    from kalicalib.network.weights import load_checkpoint, read_state_dict

    for entry in manifest["files"].values():
        path = tmp_path / entry["name"]
        assert hashlib.sha256(path.read_bytes()).hexdigest() == entry["sha256"]
        model, meta = load_checkpoint(path)
        assert meta["input_size"] == [64, 36] and meta["gpu_run"]["step"] == entry["step"]
        fallback = camera_from_entry(meta["mean_camera"], "mean camera")
        assert fallback.image_size == (64, 36)
        raw = read_state_dict(path, "release")
        assert raw["format"] == "kalicalib-release-1"
        assert all(v.dtype == torch.float16 for v in raw["model"].values() if v.is_floating_point())
    if "last" in manifest["files"]:  # two steps at lr 2e-4 move the weights
        a = read_state_dict(tmp_path / "best.pt", "x")["model"]
        b = read_state_dict(tmp_path / "last.pt", "x")["model"]
        assert any(not torch.equal(a[k], b[k]) for k in a)


def test_join_refuses_a_damaged_or_missing_part(gpu_run, tmp_path):
    out, _ = gpu_run
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    for path in out.iterdir():
        (damaged / path.name).write_bytes(path.read_bytes())
    part = damaged / "best.pt.part01"
    good = part.read_bytes()
    bad = bytearray(good)
    bad[100] ^= 0xFF
    part.write_bytes(bytes(bad))
    dest = tmp_path / "joined"
    done = _run(GPU / "join.py", damaged, "--dest", dest)
    assert done.returncode == 1
    assert "best.pt.part01" in done.stderr and "SHA-256" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not (dest / "best.pt").exists()
    sys.path.insert(0, str(GPU))
    from join import join_folder

    from kalicalib.errors import InputError

    part.write_bytes(good)
    (damaged / "best.pt.part02").unlink()
    with pytest.raises(InputError, match="part02.*part missing"):
        join_folder(damaged, dest)
    assert not (dest / "best.pt").exists()


def test_bench_gpu_runs_on_the_joined_release(joined, tmp_path):
    """The speed benchmark's path on CPU: the tiny release, eager only, one hold-out frame."""
    done = _run(GPU / "bench_gpu.py", "--models", "new", "--new", joined / "best.pt",
                "--out", tmp_path, "--device", "cpu", "--throughput-batch", "2", "--seconds",
                "0", "--holdout-frames", "1", "--holdout-workers", "1", timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((tmp_path / "gpu_bench.json").read_text())
    cases = result["models"]["new"]["cases"]
    assert cases[0]["case"] == "eager fp32" and cases[0]["throughput_img_per_s"] > 0
    assert "skipped" in cases[-1]  # no CUDA provider on a CPU machine
    assert result["holdout"]["frames"] == 1 and len(result["holdout"]["per_image_cm"]) == 1
    assert np.isfinite(result["holdout"]["mse_cm"])


def test_compact_items_give_the_training_items_tensors():
    """What the workers send (uint8 image, class indices) becomes, on the device, exactly
    the normalised input and one-hot target of kalicalib's TrainingDataset."""
    sys.path.insert(0, str(GPU))
    from stream import CompactItems, collate, network_batch

    from kalicalib.datasets.training import TrainingDataset
    from kalicalib.synthetic.source import SyntheticFrames

    dataset = TrainingDataset(SyntheticFrames(2, seed=3, size=(64, 36)), input_size=(64, 36))
    items = [dataset[i] for i in range(2)]
    x, y = network_batch(collate([CompactItems(dataset)[i] for i in range(2)]),
                         dataset.grid.n_channels, torch.device("cpu"))
    np.testing.assert_allclose(x.numpy(), torch.stack([it["image"] for it in items]).numpy(),
                               atol=1e-6)
    assert torch.equal(y, torch.stack([it["target"] for it in items]))
