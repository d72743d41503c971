"""Shared fixtures. Tests that need the real poses read them from ../shared and skip, with
the reason shown, when it is absent (a user's clone has no shared/)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
POSES_DIR = SHARED / "data" / "poses"
POSE_FILES = sorted(POSES_DIR.glob("*.json"))


def require_poses() -> list[Path]:
    if not POSE_FILES:
        pytest.skip(f"real poses not available: {POSES_DIR} is absent")
    return POSE_FILES


@pytest.fixture(scope="session")
def pose_files() -> list[Path]:
    return require_poses()


@pytest.fixture(scope="session")
def dsr_val_path() -> Path:
    path = POSES_DIR / "dsr_val.json"
    if not path.is_file():
        pytest.skip(f"real poses not available: {path} is absent")
    return path


@pytest.fixture(scope="session")
def real_cameras(pose_files):
    """All real view cameras of ../shared/data/poses, in file order."""
    from kalicalib.challenge import read_ground_truth

    cameras = []
    for path in pose_files:
        cameras += read_ground_truth(path)[1]
    return cameras


def pytest_configure(config):
    # ONNX exports of `backend="auto"` go to a cache of this run, never the user's
    os.environ.setdefault("KALICALIB_CACHE", tempfile.mkdtemp(prefix="kalicalib-test-cache-"))
    # int8 where `auto` runs a checkpoint, whatever this CPU's int8 speed: the same default
    # on every test machine (test_int8_speed.py tests the timed choice itself)
    os.environ["KALICALIB_PRECISION"] = "int8"
    # One torch thread per test process: pytest -n 2 already fills both cores, and
    # oversubscribed threads slowed the learning test ten-fold on the 2-core machines.
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _fresh_notices():
    """Each test sees the ONNX cache's once-per-process notices afresh."""
    from kalicalib.registration import onnx_cache

    onnx_cache._SAID.clear()
