"""``kalicalib review``'s API with FastAPI's test client: every endpoint, bad inputs, path
traversal, concurrent saves, and the corrections file's readers."""

from __future__ import annotations

import json
import multiprocessing
import time
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the review extra is not installed")
pytest.importorskip("httpx", reason="the review extra is not installed")

from fastapi.testclient import TestClient  # noqa: E402
from review_fixtures import WRONG_FRAME, true_landmarks, video_folder  # noqa: E402

from kalicalib.cli import main  # noqa: E402
from kalicalib.files import read_image, write_image  # noqa: E402
from kalicalib.metric import per_image_errors_cm  # noqa: E402
from kalicalib.review.app import create_app  # noqa: E402
from kalicalib.review.corrections import (labelled_frames, read_corrections,  # noqa: E402
                                          save_correction)
from kalicalib.video.io import FrameSource  # noqa: E402


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return video_folder(tmp_path_factory.mktemp("review"))


@pytest.fixture()
def out(folder, tmp_path):
    """A fresh copy of the output folder (corrections start empty)."""
    copy = tmp_path / "out"
    copy.mkdir()
    for name in ("cameras.jsonl", "run.json", "summary.json"):
        (copy / name).write_bytes((folder["out"] / name).read_bytes())
    return copy


@pytest.fixture()
def client(out):
    """The app on a fresh folder, without the line alignment pass (it decodes the whole
    video: only the timeline test needs it)."""
    with TestClient(create_app(out, compute_alignment=False)) as c:
        yield c


def _correction(folder, frame, n=4):
    names, court, px = true_landmarks(folder["truth"][frame], folder["size"], n)
    return {"court_points_cm": court.tolist(), "image_points_px": px.tolist(),
            "landmarks": names}


def test_page_static_and_info(client, folder):
    page = client.get("/")
    assert page.status_code == 200 and "app.js" in page.text
    assert client.get("/static/app.js").status_code == 200
    assert client.get("/static/style.css").status_code == 200
    info = client.get("/api/info").json()
    assert info["kind"] == "video" and info["court"] == "fiba"
    assert info["frames"] == 16 and info["image_size"] == [320, 180] and info["has_points"]
    assert len(info["landmarks"]) >= 30 and len(info["court_lines_cm"]) > 10


def test_timeline_fills_in_the_line_alignment(out, folder):
    with TestClient(create_app(out)) as client:
        _check_timeline(client, folder)


def _check_timeline(client, folder):
    deadline = time.time() + 60
    while not (t := client.get("/api/timeline").json())["alignment_done"]:
        assert time.time() < deadline
        time.sleep(0.2)
    frames = t["frames"]
    assert [f["frame"] for f in frames] == list(range(16))
    assert [f["frame"] for f in frames if f["cut"]] == folder["cuts"]
    assert min(frames, key=lambda f: f["confidence"])["frame"] == WRONG_FRAME
    right = np.mean([f["alignment"] for f in frames if f["frame"] != WRONG_FRAME])
    assert frames[WRONG_FRAME]["alignment"] < right - 0.2  # the wrong camera misses the lines
    assert not any(f["corrected"] for f in frames)


def test_frame_view_projects_the_court_and_the_points(client, folder):
    view = client.get("/api/frames/3").json()
    assert view["image_size"] == [320, 180] and view["correction"] is None
    camera = folder["truth"][3]
    assert view["lines"] and all(len(p["px"]) >= 2 for p in view["lines"])
    px = np.concatenate([np.array(p["px"]) for p in view["lines"]])
    # every drawn vertex is a projection of the court by this frame's camera: on the floor
    # (or a rim / board above it) — check the floor pieces back-project onto court lines
    floor = np.concatenate([np.array(p["px"]) for p in view["lines"] if p["kind"] == "line"])
    xy, ok = camera.image_to_floor(floor)
    assert ok.all() and (xy[:, 0] > -10).all() and (xy[:, 0] < 2810).all()
    assert len(px) > len(floor)  # rims and boards too
    assert len(view["fov_cm"]) >= 3 and len(view["points_cm"]) == 2
    feet, _ = camera.image_to_floor(np.array([[160.0, 150.0]]))
    assert np.allclose([view["points_cm"][0]["x_cm"], view["points_cm"][0]["y_cm"]], feet[0],
                       atol=0.2)


def test_frame_image_is_the_decoded_frame(client, folder):
    response = client.get("/api/frames/9/image")
    assert response.status_code == 200 and response.headers["content-type"] == "image/jpeg"
    image = cv2.imdecode(np.frombuffer(response.content, np.uint8), cv2.IMREAD_COLOR)
    frames = {f.index: f.image for f in FrameSource(folder["seq"] / "sequence.mp4").frames()}
    other = 0 if folder["shots"][0] != folder["shots"][9] else 15  # a frame of another shot
    assert image.shape == frames[9].shape
    gap = np.abs(image.astype(float) - frames[9]).mean()  # JPEG of the same pixels
    assert gap < 5 and gap < 0.3 * np.abs(image.astype(float) - frames[other]).mean()


def test_fit_recovers_the_true_camera(client, folder):
    body = _correction(folder, WRONG_FRAME)
    fit = client.post(f"/api/frames/{WRONG_FRAME}/fit", json=body).json()
    truth = folder["truth"][WRONG_FRAME]
    from kalicalib.challenge import camera_from_entry
    camera = camera_from_entry(fit["camera"], "fit", folder["size"])
    assert per_image_errors_cm(camera.P[None], truth.P[None], *folder["size"])[0] < 0.05
    assert max(fit["residuals_px"]) < 0.01
    assert fit["line_alignment"] > 0.3 and fit["lines"] and len(fit["fov_cm"]) >= 3
    assert not (client.app.state.folder.root / "corrections.json").exists()  # not saved


@pytest.mark.parametrize("body, words", [
    ({"court_points_cm": [[0, 0]] * 3, "image_points_px": [[1, 2], [3, 4], [5, 9]]},
     "at least 4 points"),
    ({"court_points_cm": [[0, 0], [1, 0], [0, 1], [1, 1]], "image_points_px": [[1, 2]] * 3},
     "one image point per court point"),
    ({"court_points_cm": [[0, 0], [100, 0], [200, 0], [300, 0]],
      "image_points_px": [[1, 2], [30, 4], [50, 60], [7, 80]]}, "4 of the 4 court points"),
    ({"court_points_cm": [[2800, 995], [2220, 505], [2800, 90], [2800, 505]],
      "image_points_px": [[302, 149], [80, 130], [166, 46], [220, 87]]}, "3 of the 4 court"),
    ({"court_points_cm": [[0, 0], [100, 0], [0, 100], [100, 100]],
      "image_points_px": [[1, 1], [1, 1], [1, 1], [1, 1]]}, "collinear"),
    ({"court_points_cm": "corners", "image_points_px": []}, "malformed request"),
    ({"court_points_cm": [[0, 0, 1]], "image_points_px": [[1, 2]]}, "malformed request"),
    ({"image_points_px": [[1, 2]]}, "court_points_cm"),
    ({"court_points_cm": [[0, 0]] * 65, "image_points_px": [[0, 0]] * 65}, "malformed"),
])
def test_bad_fits_are_4xx_with_a_message(client, body, words):
    response = client.post("/api/frames/2/fit", json=body)
    assert response.status_code == 422, response.text
    detail = response.json()["detail"]
    assert words in detail and "Traceback" not in detail and "\n" not in detail


def test_non_finite_and_non_json_bodies(client):
    nan = '{"court_points_cm": [[NaN, 0], [1, 0], [0, 1], [1, 1]], ' \
          '"image_points_px": [[0, 0], [1, 0], [0, 1], [1, 1]]}'
    response = client.post("/api/frames/2/fit", content=nan,
                           headers={"Content-Type": "application/json"})
    assert response.status_code == 422 and "finite" in response.json()["detail"]
    response = client.post("/api/frames/2/fit", content=b"{not json",
                           headers={"Content-Type": "application/json"})
    assert response.status_code == 422 and "malformed request" in response.json()["detail"]


@pytest.mark.parametrize("path, status", [
    ("/api/frames/999", 404), ("/api/frames/-1", 404), ("/api/frames/x", 422),
    ("/api/frames/999/image", 404), ("/api/frames/1.5/image", 422)])
def test_unknown_frames(client, path, status):
    response = client.get(path)
    assert response.status_code == status and response.json()["detail"]


def test_save_merge_overwrite_delete(client, out, folder):
    first = client.post("/api/corrections", json={"frame": WRONG_FRAME,
                                                 **_correction(folder, WRONG_FRAME)})
    assert first.status_code == 200 and first.json()["count"] == 1
    saved = json.loads((out / "corrections.json").read_text())
    assert saved["format"] == "kalicalib-corrections" and saved["court"] == "fiba"
    assert saved["source"]["kind"] == "video"
    assert saved["source"]["input"] == str(folder["seq"] / "sequence.mp4")
    entry = saved["corrections"][0]
    assert entry["frame"] == WRONG_FRAME and len(entry["court_points_cm"]) == 4
    assert {"camera", "homography_court_to_image", "line_alignment", "image_points_px",
            "landmarks", "saved_at", "previous_camera"} <= set(entry)
    assert client.post("/api/corrections", json={"frame": 2, **_correction(folder, 2, 5)}
                       ).json()["count"] == 2
    assert client.post("/api/corrections", json={"frame": 2, **_correction(folder, 2, 4)}
                       ).json()["count"] == 2  # the same frame again: replaced
    listed = client.get("/api/corrections").json()["corrections"]
    assert [e["frame"] for e in listed] == [2, WRONG_FRAME] and len(listed[0]["landmarks"]) == 4
    timeline = client.get("/api/timeline").json()["frames"]
    assert [f["frame"] for f in timeline if f["corrected"]] == [2, WRONG_FRAME]
    view = client.get(f"/api/frames/{WRONG_FRAME}").json()
    assert view["correction"]["frame"] == WRONG_FRAME and view["correction_drawing"]["lines"]
    assert client.delete("/api/corrections/2").json() == {"deleted": 2}
    assert client.delete("/api/corrections/2").status_code == 404
    assert [e["frame"] for e in client.get("/api/corrections").json()["corrections"]] == \
        [WRONG_FRAME]
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_bad_saves_write_nothing(client, out, folder):
    bad = {"frame": 3, "court_points_cm": [[0, 0]] * 4, "image_points_px": [[0, 0]] * 4}
    assert client.post("/api/corrections", json=bad).status_code == 422
    assert client.post("/api/corrections", json={"frame": -2, **_correction(folder, 2)}
                       ).status_code == 422
    assert client.post("/api/corrections", json={"frame": 77, **_correction(folder, 2)}
                       ).status_code == 404
    assert not (out / "corrections.json").exists()


def test_a_broken_corrections_file_is_named_and_never_overwritten(client, out, folder):
    (out / "corrections.json").write_text("{broken")
    response = client.get("/api/corrections")
    assert response.status_code == 422 and "corrections.json" in response.json()["detail"]
    response = client.post("/api/corrections", json={"frame": 2, **_correction(folder, 2)})
    assert response.status_code == 422 and (out / "corrections.json").read_text() == "{broken"


def test_two_tabs_saving_at_once_lose_nothing(client, out, folder):
    bodies = [{"frame": f, **_correction(folder, f)} for f in range(16) if f != WRONG_FRAME]
    with ThreadPoolExecutor(8) as pool:
        codes = list(pool.map(lambda b: client.post("/api/corrections", json=b).status_code,
                              bodies))
    assert codes == [200] * len(bodies)
    frames = [e["frame"] for e in json.loads((out / "corrections.json").read_text())
              ["corrections"]]
    assert frames == [b["frame"] for b in bodies]


def _save_many(args):
    folder, frames = args
    for f in frames:
        save_correction(folder, {"court": "fiba", "source": {"kind": "video"}},
                        {"frame": f, "court_points_cm": [], "image_points_px": []})


def test_two_servers_saving_at_once_lose_nothing(tmp_path):
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        pool.map(_save_many, [(tmp_path, range(0, 40, 2)), (tmp_path, range(1, 40, 2))])
    data = json.loads((tmp_path / "corrections.json").read_text())
    assert [e["frame"] for e in data["corrections"]] == list(range(40))


@pytest.mark.parametrize("path", [
    "/files/../run.json", "/files/..%2F..%2Fetc%2Fpasswd", "/files/%2Fetc%2Fpasswd",
    "/files/%2e%2e/%2e%2e/etc/passwd", "/files/sub/..%2F..%2Fescape.txt",
    "/files/.corrections.lock", "/files/link.txt"])
def test_files_never_leave_the_folder(client, out, path):
    (out.parent / "escape.txt").write_text("secret")
    (out / "link.txt").symlink_to(out.parent / "escape.txt")
    (out / "sub").mkdir()
    response = client.get(path)
    assert response.status_code in (403, 404), (path, response.status_code)
    assert "secret" not in response.text and "root:" not in response.text


def test_files_of_the_folder_are_served(client, out):
    assert client.get("/files/summary.json").json() == {"frames": 16}
    assert client.get("/files/nothing.json").status_code == 404


def test_static_files_stay_in_the_package(client):
    assert client.get("/static/../app.py").status_code == 404
    assert client.get("/static/%2e%2e/app.py").status_code == 404


def test_another_host_name_is_refused(client):
    assert client.get("/api/info", headers={"Host": "attacker.example"}).status_code == 400


def test_an_unexpected_failure_is_a_500_without_traceback(out):
    app = create_app(out, compute_alignment=False)

    def broken(frame, quality=92):
        raise RuntimeError("disk on fire\nsecond line")
    app.state.folder.jpeg = broken
    with TestClient(app, raise_server_exceptions=False) as c:
        response = c.get("/api/frames/1/image")
    assert response.status_code == 500
    assert response.json()["detail"] == "internal error: RuntimeError: disk on fire second line"


def test_a_predict_folder(tmp_path, folder):
    images = tmp_path / "images"
    out = tmp_path / "pred"
    out.mkdir()
    stream = FrameSource(folder["seq"] / "sequence.mp4").frames()
    for i, frame in zip(range(3), stream):
        path = images / f"im{i}.png"
        write_image(path, frame.image)
        from kalicalib.challenge import camera_to_entry
        (out / f"im{i}.json").write_text(json.dumps({
            "input": str(path), "status": "ok", "confidence": 0.5 + 0.1 * i,
            "image_size": [320, 180], "line_alignment": 0.7,
            "camera": camera_to_entry(folder["truth"][i])}))
    (out / "predictions.json").write_text("[]")
    with TestClient(create_app(out)) as c:
        assert c.get("/api/info").json()["kind"] == "predict"
        frames = c.get("/api/timeline").json()["frames"]
        assert [f["alignment"] for f in frames] == [0.7] * 3
        image = c.get("/api/frames/2/image")
        assert image.status_code == 200
        saved = c.post("/api/corrections", json={"frame": 1, **_correction(folder, 1)}).json()
        assert saved["saved"]["image"] == str(images / "im1.png")
    pairs = labelled_frames(out / "corrections.json", tmp_path / "labels")
    assert [p for p, _ in pairs] == [images / "im1.png"]


def test_corrections_of_a_video_become_labelled_frames(client, out, folder, tmp_path):
    for f in (3, 12):
        client.post("/api/corrections", json={"frame": f, **_correction(folder, f)})
    pairs = labelled_frames(out / "corrections.json", tmp_path / "labels")
    assert [p.name for p, _ in pairs] == ["frame_000003.png", "frame_000012.png"]
    decoded = {f.index: f.image for f in FrameSource(folder["seq"] / "sequence.mp4").frames()}
    for (path, camera), f in zip(pairs, (3, 12)):
        assert np.array_equal(read_image(path), decoded[f])
        assert per_image_errors_cm(camera.P[None], folder["truth"][f].P[None], 320, 180)[0] < 0.05
    with pytest.raises(Exception, match="nba"):
        labelled_frames(out / "corrections.json", tmp_path / "l2", court="nba")


@pytest.mark.parametrize("text, words", [
    ('{"corrections": []}', "not a kalicalib corrections file"),
    ('{"format": "kalicalib-corrections", "corrections": {}}', "must be a list"),
    ('{"format": "kalicalib-corrections", "corrections": [{"frame": "a"}]}', "corrections[0]"),
    ('{"format": "kalicalib-corrections", "corrections": [{"frame": 1, "camera": {}}]}',
     "corrections[0]"),
])
def test_read_corrections_names_the_problem(tmp_path, text, words):
    path = tmp_path / "c.json"
    path.write_text(text)
    with pytest.raises(Exception, match=words.replace("[", r"\[").replace("]", r"\]")) as info:
        read_corrections(path)
    assert "c.json" in str(info.value)


def test_review_command_bad_inputs(tmp_path, out, capsys):
    assert main(["review", str(tmp_path / "missing")]) == 2
    assert "not a folder" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["review", str(empty)]) == 2
    err = capsys.readouterr().err
    assert "holds neither cameras.jsonl" in err and err.count("\n") == 1
    assert main(["review", str(out), "--port", "70000"]) == 2
    assert "at most 65535" in capsys.readouterr().err
    import socket
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["review", str(out), "--port", str(port)]) == 2
        assert "cannot listen there" in capsys.readouterr().err


def test_adapt_takes_corrections_as_its_labels(client, out, folder, tmp_path):
    from kalicalib.jobs.adapt import _exact_labels

    client.post("/api/corrections", json={"frame": 7, **_correction(folder, 7)})
    pairs = _exact_labels(out / "corrections.json", tmp_path / "labels", "fiba")
    assert [p.name for p, _ in pairs] == ["frame_000007.png"] and pairs[0][0].is_file()
    assert per_image_errors_cm(pairs[0][1].P[None], folder["truth"][7].P[None], 320, 180)[0] \
        < 0.05
