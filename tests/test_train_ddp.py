"""DDP smoke tests on CPU (gloo, 2 processes, tiny inputs): the ranks stay in sync, rank 0
writes the run; and ``torchrun`` drives ``kalicalib train`` end to end."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from kalicalib.training.config import config_from_dict

pytestmark = pytest.mark.xdist_group("ddp")  # one after the other (pyproject: --dist loadgroup)
REPO = Path(__file__).resolve().parents[1]
RAW = {"seed": 5, "input_size": [64, 48], "net": {"width": 8}, "targets": {"radius_hm": 1.0},
       "augment": {"color_jitter": False},
       "optim": {"batch_size": 2, "epochs": 2, "lr": 1e-3},
       "run": {"val_every": 2, "num_workers": 0, "mean_camera_samples": 4,
               "tensorboard": False, "threads": 1}}


def _why(stderr: str) -> str:
    """The lines of a failed torchrun that say why (a C++ abort prints them early)."""
    keys = ("terminate", "what()", "Error", "error", "enforce", "Abort", "Signal")
    lines = [line for line in stderr.splitlines() if any(k in line for k in keys)]
    return "\n".join(lines[:40]) + "\n...\n" + stderr[-1500:]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, out: str) -> None:
    from helpers import BlankCourtFrames

    from kalicalib.training import train

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank),
                      WORLD_SIZE=str(world), LOCAL_RANK=str(rank))
    result = train(config_from_dict(RAW), out, BlankCourtFrames(8, (64, 48), seed=1),
                   BlankCourtFrames(2, (64, 48), seed=2), progress=False)
    torch.save(result.model.state_dict(), Path(out) / f"rank{rank}.pt")


def test_two_gloo_processes_train_in_sync(tmp_path):
    out = tmp_path / "ddp"
    mp.spawn(_worker, args=(2, _free_port(), str(out)), nprocs=2, join=True)
    r0 = torch.load(out / "rank0.pt", weights_only=True)
    r1 = torch.load(out / "rank1.pt", weights_only=True)
    params = [k for k in r0 if "running" not in k and "num_batches" not in k]
    assert all(torch.equal(r0[k], r1[k]) for k in params), "DDP ranks diverged"
    state = torch.load(out / "last.pt", weights_only=True)
    assert all(torch.equal(state["model"][k], r0[k]) for k in params)
    # 8 frames / (2 ranks × batch 2) = 2 steps per epoch
    assert [row["step"] for row in state["history"]] == [2, 4]
    assert (out / "model.pt").is_file() and (out / "metrics.csv").is_file()


def test_torchrun_drives_the_train_command(tmp_path):
    pytest.importorskip("kalicalib.synthetic.source")
    import yaml

    cfg = tmp_path / "tiny.yaml"
    raw = {**RAW, "optim": {**RAW["optim"], "epochs": 1},
           "data": {"synthetic": {"train_frames": 8, "val_frames": 2, "arena_pool": 1}}}
    cfg.write_text(yaml.safe_dump(raw))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "TORCH_SHOW_CPP_STACKTRACES": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "kalicalib.cli", "train", "--config", str(cfg), "--out", str(tmp_path / "run"),
           "--synthetic", "--quiet"]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, _why(done.stderr)
    state = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    assert state["epoch"] == 1 and state["history"][0]["step"] == 2
    assert "trained 1 epochs" in done.stdout
