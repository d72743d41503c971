"""``kalicalib batch``: both engines write the files of the single commands; a killed worker's
item is retried and continues; a rerun skips; a bad item is recorded; bad manifests refused.

One local Ray cluster (2 CPUs) serves the whole module, whose tests share one xdist worker.
"""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import pytest
from helpers import write_tiny_release

from kalicalib.batch.items import collect_items
from kalicalib.batch.local import LocalEngine
from kalicalib.batch.ray_engine import RayEngine
from kalicalib.batch.runner import run_batch
from kalicalib.batch.worker import WorkerConfig, load_registrar
from kalicalib.cli import main

pytestmark = pytest.mark.xdist_group("batch")
SAME_FILES = ("cameras.jsonl", "predictions.json", "run.json")


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray", reason="the ray extra is not installed")
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def videos(tmp_path_factory) -> list[str]:
    root = tmp_path_factory.mktemp("seq")
    assert main(["render", "--sequence", "4", "--frames", "12", "--shots", "3", "--size",
                 "160x90", "--out", str(root), "--quiet"]) == 0
    return [str(root / f"seq_{k:03d}" / "sequence.mp4") for k in range(4)]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> str:
    from kalicalib.registration.backends import cached_onnx
    path = write_tiny_release(tmp_path_factory.mktemp("w") / "tiny.pt")
    cached_onnx(path)  # exported once here, not by each worker at once
    return str(path)


def _summary(out: Path) -> dict[str, dict]:
    return {row["item"]: row for row in json.loads((out / "summary.json").read_text())}


def _same_as_single(batch_dir: Path, single_dir: Path) -> None:
    """The single command's files, byte for byte (summary.json's timing aside)."""
    for name in SAME_FILES:
        assert (batch_dir / name).read_bytes() == (single_dir / name).read_bytes(), name
    timed = ("fps_this_run",)
    a, b = (json.loads((d / "summary.json").read_text()) for d in (batch_dir, single_dir))
    assert {k: v for k, v in a.items() if k not in timed} == \
        {k: v for k, v in b.items() if k not in timed}


@pytest.fixture(scope="module")
def single(videos, tmp_path_factory) -> Path:
    """``kalicalib video`` on each sequence, bundled model: keyframes, tracking and
    fallbacks all occur."""
    root = tmp_path_factory.mktemp("single")
    sources = set()
    for video in videos:
        out = root / f"{Path(video).parent.name}-sequence"
        assert main(["video", video, "--out", str(out), "--quiet"]) == 0
        sources |= {json.loads(line)["source"] for line in open(out / "cameras.jsonl")}
    assert {"keyframe", "tracked"} <= sources
    return root


@pytest.mark.parametrize("engine", ["local", "ray"])
def test_each_engine_writes_what_kalicalib_video_writes(tmp_path, videos, single, engine,
                                                        request, capsys):
    if engine == "ray":
        request.getfixturevalue("ray_cluster")
    out = tmp_path / engine
    assert main(["batch", *videos, "--out", str(out), "--engine", engine, "--workers", "2",
                 "--quiet"]) == 0
    assert "4 items: 4 done" in capsys.readouterr().out
    rows = _summary(out)
    for video in videos:
        name = f"{Path(video).parent.name}-sequence"
        _same_as_single(out / name, single / name)
        row = rows[name]
        assert row["status"] == "done" and row["frames"] == 12 and row["attempts"] == 1
        records = [json.loads(line) for line in open(single / name / "cameras.jsonl")]
        assert row["mean_confidence"] == round(sum(r["confidence"] for r in records) / 12, 4)
        assert row["fallbacks"] == sum(r["source"] == "fallback" for r in records)
        assert row["cuts"] == 2 and row["frames_per_s"] > 0
    csv_lines = (out / "summary.csv").read_text().splitlines()
    assert csv_lines[0] == ("item,input,kind,status,frames,seconds,frames_per_s,mean_confidence,"
                            "fallbacks,cuts,attempts,worker_peak_rss_mb,error")
    assert len(csv_lines) == 5


class KillingLoader:
    """Loads the usual registrar, but the first worker to make ``after`` network calls kills
    its own process (SIGKILL) there — once in the whole batch (``marker``)."""

    def __init__(self, marker: str, after: int):
        self.marker, self.after = marker, after

    def __call__(self, kind, weights, device):
        registrar = load_registrar(kind, weights, device)
        network, state = registrar.network, {"calls": 0}
        marker, after = self.marker, self.after

        def killing(batch):
            state["calls"] += 1
            if state["calls"] == after:
                try:
                    os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                    os.kill(os.getpid(), signal.SIGKILL)
                except FileExistsError:
                    pass
            return network(batch)

        killing.meta = network.meta
        registrar.network = killing
        return registrar


@pytest.mark.parametrize("engine", ["local", "ray"])
def test_a_killed_worker_s_item_is_retried_and_continues(tmp_path, videos, tiny, engine,
                                                         request):
    if engine == "ray":
        ray = request.getfixturevalue("ray_cluster")
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
        runner = RayEngine(workers=2, retries=2)
    else:
        runner = LocalEngine(workers=2, retries=2)
    out = tmp_path / "out"
    # every frame a keyframe: a worker's 10th network call is frame 9 of its first item,
    # in the third shot (frames 8-11), when the first (0-3) is written: offline mode writes
    # a shot once the next one is solved
    config = WorkerConfig(str(out), keyframe_every=1,
                          loader=KillingLoader(str(tmp_path / "killed"), after=10))
    items = collect_items(videos, weights=tiny)
    rows = run_batch(items, config, runner, progress=False)
    assert (tmp_path / "killed").exists()
    assert [r["status"] for r in rows] == ["done"] * 4
    assert sorted(r["attempts"] for r in rows) == [1, 1, 1, 2]
    retried = next(r for r in rows if r["attempts"] == 2)
    folder = out / retried["item"]
    frames = [json.loads(line)["frame"] for line in open(folder / "cameras.jsonl")]
    assert frames == list(range(12))  # complete, nothing twice
    assert json.loads((folder / "summary.json").read_text())["resumed_from_frame"] == 4
    single = tmp_path / "single"
    assert main(["video", retried["input"], "--out", str(single), "--weights", tiny,
                 "--keyframe-every", "1", "--quiet"]) == 0
    assert (folder / "predictions.json").read_bytes() == \
        (single / "predictions.json").read_bytes()


def test_a_bad_item_is_recorded_the_rest_finish_and_a_rerun_skips(tmp_path, videos, tiny,
                                                                  capsys):
    from kalicalib.files import write_image
    from kalicalib.video.io import FrameSource
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video at all")
    stills = tmp_path / "stills"
    stills.mkdir()
    for f in FrameSource(videos[0], end_s=0.1).frames():
        write_image(stills / f"{f.index:02d}.png", f.image)
    out = tmp_path / "out"
    inputs = [videos[0], str(bad), str(stills), videos[1]]
    assert main(["batch", *inputs, "--out", str(out), "--weights", tiny, "--quiet"]) == 1
    captured = capsys.readouterr()
    assert "3 done, 0 already done, 1 errors" in captured.out
    assert "error: bad: " in captured.err and "bad.mp4" in captured.err
    rows = _summary(out)
    assert rows["bad"]["status"] == "error" and "not a readable video" in rows["bad"]["error"]
    assert rows["stills"]["status"] == "done" and rows["stills"]["kind"] == "stills"
    assert rows["stills"]["frames"] == 3 and rows["stills"]["cuts"] is None
    single = tmp_path / "single"
    assert main(["predict", str(stills), "--out", str(single), "--weights", tiny,
                 "--quiet"]) == 0
    assert (out / "stills" / "predictions.json").read_bytes() == \
        (single / "predictions.json").read_bytes()
    untimed = [{k: v for k, v in json.loads((d / "01.json").read_text()).items()
                if k != "timings_ms"} for d in (out / "stills", single)]
    assert untimed[0] == untimed[1]
    files = sorted(p for p in out.rglob("*") if p.is_file() and ".stamps" not in p.parts)
    mtimes = {p: p.stat().st_mtime_ns for p in files if p.name not in ("summary.csv",
                                                                       "summary.json")
              or p.parent != out}
    # the rerun: the three finished items skipped, nothing of theirs rewritten
    assert main(["batch", *inputs, "--out", str(out), "--weights", tiny, "--quiet"]) == 1
    assert "0 done, 3 already done, 1 errors" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes
    assert [r["status"] for r in _summary(out).values()] == ["skipped", "error", "skipped",
                                                             "skipped"]
    # an edited input is done again
    os.utime(videos[1], ns=(1, 10**18))
    assert main(["batch", *inputs, "--out", str(out), "--weights", tiny, "--quiet"]) == 1
    assert "1 done, 2 already done, 1 errors" in capsys.readouterr().out


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("kalicalib: error:")
    return err


def test_bad_manifests_are_one_line_errors_before_anything_runs(tmp_path, videos, capsys):
    out = tmp_path / "out"
    manifest = tmp_path / "games.csv"
    manifest.write_text(f"path,court,venue\n{videos[0]},nba,Boston\n")
    assert main(["batch", str(manifest), "--out", str(out)]) == 2
    err = _one_line_error(capsys)
    assert "games.csv" in err and "unknown column 'venue'" in err and "points" in err
    jsonl = tmp_path / "games.jsonl"
    jsonl.write_text(json.dumps({"path": videos[0]}) + "\n"
                     + json.dumps({"path": "missing/game.mp4", "court": "nba"}) + "\n")
    assert main(["batch", str(jsonl), "--out", str(out)]) == 2
    err = _one_line_error(capsys)
    assert "missing/game.mp4'" in err and "no such file" in err and "games.jsonl' line 2" in err
    jsonl.write_text(json.dumps({"path": videos[0], "court": "wnba"}) + "\n")
    assert main(["batch", str(jsonl), "--out", str(out)]) == 2
    assert "unknown court 'wnba'" in _one_line_error(capsys)
    assert main(["batch", str(tmp_path / "nothing*.mp4"), "--out", str(out)]) == 2
    assert "matches no files" in _one_line_error(capsys)
    assert not out.exists()


def test_a_manifest_gives_each_item_its_settings(tmp_path, videos, tiny):
    rel = os.path.relpath(videos[1], tmp_path)
    manifest = tmp_path / "games.csv"
    manifest.write_text("path,name,court,start,end,weights\n"
                        f"{videos[0]},,,,,\n"
                        f"{rel},second,ncaa,0.1,0.4,{os.path.relpath(tiny, tmp_path)}\n")
    first, second = collect_items([str(manifest)], court="nba")
    assert (first.name, first.court, first.start_s, first.weights) == \
        ("sequence", "nba", None, None)
    assert (second.name, second.court, second.start_s, second.end_s) == \
        ("second", "ncaa", 0.1, 0.4)
    assert Path(second.path).resolve() == Path(videos[1]).resolve()
    assert Path(second.weights).resolve() == Path(tiny).resolve()
    [item] = collect_items([videos[2]])
    assert item.name == "sequence" and item.kind == "video"


def test_the_ray_engine_without_ray_names_the_extra(tmp_path, videos, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    assert main(["batch", videos[0], "--out", str(tmp_path / "o"), "--engine", "ray"]) == 2
    err = _one_line_error(capsys)
    assert "kalicalib[ray]" in err and "--engine ray" in err
    assert not (tmp_path / "o").exists()
