"""Video: frame source, cuts, tracking, keyframe fusion, the shot camera, VideoRegistrar."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from kalicalib import PAPER_GRID, Camera
from kalicalib.errors import InputError
from kalicalib.metric import per_image_errors_cm
from kalicalib.synthetic import AppearanceConfig, SyntheticRenderer
from kalicalib.video.anchor import Keyframe, chain_transforms, fuse
from kalicalib.video.cuts import CutConfig, CutDetector
from kalicalib.video.follow import CourtFollower
from kalicalib.video.io import Frame, FrameSource, VideoWriter
from kalicalib.video.lines import LineTrackConfig, _gauss_newton
from kalicalib.video.registrar import VideoConfig, VideoRegistrar
from kalicalib.video.shot import fit_centre, rotation_and_focal, shot_camera, smooth
from kalicalib.video.tracking import PlaneTracker

SIZE = (640, 360)


def _pan_cameras(n: int, centre, start, step, focal: float, zoom: float = 0.0) -> list[Camera]:
    return [Camera.look_at(centre, np.asarray(start) + i * np.asarray(step), focal + zoom * i,
                           SIZE, roll_deg=1.0) for i in range(n)]


@pytest.fixture(scope="module")
def clip():
    """Two shots of one arena: a panning, zooming head, then another camera: (frames, cams)."""
    renderer = SyntheticRenderer(seed=3, size=SIZE, appearance=AppearanceConfig(
        families="holdout", lens_distortion=False))
    cams = (_pan_cameras(30, [1420, 3300, -900], [600, 650, 0], [14, 2, 0], 900, 2.0)
            + _pan_cameras(20, [1480, 2600, -700], [2200, 700, 0], [-12, 0, 0], 800))
    frames = [renderer.render_camera(c, 0, stream=f"shot{int(i >= 30)}").image
              for i, c in enumerate(cams)]
    return frames, cams


class ExactRegistrar:
    """A stand-in network: the true floor homography of known frames, noisy, a few wrong."""

    def __init__(self, frames, cams, noise_px=4.0, wrong=(), seed=0):
        self.truth = {_key(f): c for f, c in zip(frames, cams)}
        self.rng = np.random.default_rng(seed)
        self.noise_px, self.wrong, self.calls, self.fallback_camera = noise_px, set(wrong), 0, None
        self.index = {_key(f): i for i, f in enumerate(frames)}
        self.grid = PAPER_GRID

    def register(self, image):
        cam = self.truth[_key(image)]
        i = self.index[_key(image)]
        self.calls += 1
        px = np.array([[u, v] for u in (20, SIZE[0] / 2, SIZE[0] - 20)
                       for v in (SIZE[1] * 0.45, SIZE[1] * 0.7, SIZE[1] - 10)])
        court, _ = cam.image_to_floor(px)
        if i in self.wrong:
            court = court + [300.0, 120.0]  # a confident, wrong registration
        noisy = px + self.rng.normal(0, self.noise_px, px.shape)
        H, _ = cv2.findHomography(court, noisy, 0)
        return _Reg(H / H[2, 2])


class _Reg:
    def __init__(self, H):
        self.homography_court_to_image, self.ok, self.confidence = H, True, 0.8


def _key(image) -> bytes:
    return image[::23, ::29].tobytes()


def _errors(cameras, truth) -> np.ndarray:
    """Official metric of cameras (or (3, 4) projection matrices) against the true cameras."""
    P = np.stack([c if isinstance(c, np.ndarray) else c.P for c in cameras])
    return per_image_errors_cm(P, np.stack([c.P for c in truth]), *SIZE)


# ---------------------------------------------------------------- frame source
def test_video_round_trip_seek_range_and_truncation(tmp_path, clip):
    frames, _ = clip
    path = tmp_path / "clip.mp4"
    with VideoWriter(path, 25, SIZE) as out:
        for f in frames:
            out.write(f)
    source = FrameSource(path)
    assert (source.fps, source.size, source.n_frames) == (25.0, SIZE, len(frames))
    decoded = list(source.frames())
    assert [f.index for f in decoded] == list(range(len(frames)))
    assert np.abs(decoded[10].image.astype(int) - frames[10]).mean() < 4  # H.264, crf 20
    assert [f.index for f in source.frames(from_index=33)][:3] == [33, 34, 35]
    ranged = [f.index for f in FrameSource(path, start_s=0.4, end_s=1.0).frames()]
    assert ranged == list(range(10, 25))
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.6)])
    source = FrameSource(cut)
    got = list(source.frames())
    assert 5 < len(got) < len(frames) and "truncated" in source.stopped


def test_bad_inputs_are_input_errors(tmp_path):
    (tmp_path / "x.mp4").write_text("not a video")
    with pytest.raises(InputError, match="not a readable video"):
        FrameSource(tmp_path / "x.mp4")
    with pytest.raises(InputError, match="not found"):
        FrameSource(tmp_path / "missing.mp4")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no images"):
        FrameSource(tmp_path / "empty")
    with pytest.raises(InputError, match="--end"):
        FrameSource(tmp_path / "x.mp4", start_s=2, end_s=1)


def test_folder_of_frames(tmp_path, clip):
    from kalicalib.files import write_image
    for i in (0, 1, 2, 10):
        write_image(tmp_path / f"f{i}.png", clip[0][i])
    (tmp_path / "f11.png").write_bytes(b"not a png")
    source = FrameSource(tmp_path, fps=10)
    got = list(source.frames())
    assert [f.index for f in got] == [0, 1, 2, 3] and got[3].time_s == pytest.approx(0.3)
    assert np.array_equal(got[3].image, clip[0][10])  # natural order: f10 after f2
    assert [s["frame"] for s in source.skipped] == [4] and "f11.png" in source.skipped[0]["error"]


# ---------------------------------------------------------------- cuts and tracking
def test_cut_found_at_the_camera_change_and_not_during_the_pan(clip):
    frames, _ = clip
    detector = CutDetector()
    cuts = [i for i, f in enumerate(frames) if detector.update(f)]
    assert cuts == [30]


def test_tracker_follows_the_pan_of_a_fixed_head(clip):
    frames, cams = clip
    tracker = PlaneTracker()
    tracker.reset(frames[0])
    for t in range(1, 30):
        step = tracker.step(frames[t])
        assert step.ok and step.n_inliers >= 25
        true = cams[t].floor_homography @ np.linalg.inv(cams[t - 1].floor_homography)
        grid = np.array([[u, v, 1.0] for u in (50, 320, 590) for v in (200, 340)])
        a = grid @ step.homography.T
        b = grid @ true.T
        err = np.linalg.norm(a[:, :2] / a[:, 2:] - b[:, :2] / b[:, 2:], axis=1)
        assert err.max() < 1.0, (t, err)
    assert not tracker.step(frames[30]).ok or tracker.step(frames[31]).n_inliers >= 0


def test_lines_of_one_direction_leave_the_motion_along_them_at_the_prediction():
    """Ridge offsets along the normals of parallel lines see no motion along those lines: the
    fit says so (conditioning) and leaves that motion where the prediction put it."""
    rng = np.random.default_rng(0)
    along = np.column_stack([rng.uniform(100, 860, 120), rng.choice([100.0, 300.0, 480.0], 120)])
    shift = np.array([6.0, 2.0])  # the true image motion: 6 px along the lines, 2 across
    one_way = _gauss_newton(np.eye(3), along, along + shift, np.tile([0.0, 1.0], (120, 1)), 1.0)
    H, _, conditioning = one_way
    assert conditioning < LineTrackConfig().min_conditioning
    moved = (H @ [480.0, 300.0, 1.0])[:2] / (H @ [480.0, 300.0, 1.0])[2] - [480.0, 300.0]
    assert abs(moved[1] - 2.0) < 0.05 and abs(moved[0]) < 0.5, moved  # across: found

    across = np.column_stack([rng.choice([150.0, 480.0, 800.0], 60), rng.uniform(50, 500, 60)])
    both = np.vstack([along, across])
    normals = np.vstack([np.tile([0.0, 1.0], (120, 1)), np.tile([1.0, 0.0], (60, 1))])
    H, _, conditioning = _gauss_newton(np.eye(3), both, both + shift, normals, 1.0)
    assert conditioning > LineTrackConfig().min_conditioning
    moved = (H @ [480.0, 300.0, 1.0])[:2] / (H @ [480.0, 300.0, 1.0])[2] - [480.0, 300.0]
    np.testing.assert_allclose(moved, shift, atol=0.05)


def test_a_degenerate_line_fit_takes_its_prediction_from_the_feature_tracker(clip):
    frames, cams = clip
    always = CourtFollower(lines=LineTrackConfig(min_conditioning=2.0))  # every fit degenerate
    never = CourtFollower(lines=LineTrackConfig(min_conditioning=0.0))
    for follower in (always, never):
        follower.start(frames[0])
        follower.anchor(frames[0], cams[0].floor_homography)
    hows = {"always": [], "never": []}
    for t in range(1, 12):
        hows["always"].append(always.step(frames[t]).how)
        hows["never"].append(never.step(frames[t]).how)
    assert hows["never"] == ["lines"] * 11
    assert hows["always"].count("features+lines") >= 9, hows["always"]
    court = np.array([[x, y, 1.0] for x in (600, 900, 1200) for y in (300, 800, 1300)])
    for follower in (always, never):  # both still on the court
        a, b = court @ follower.T.T, court @ cams[11].floor_homography.T
        err = np.linalg.norm(a[:, :2] / a[:, 2:] - b[:, :2] / b[:, 2:], axis=1)
        assert np.median(err) < 3.0, err


# ---------------------------------------------------------------- fusion and the shot camera
def test_fusion_carries_keyframes_and_outvotes_a_wrong_one(clip):
    _, cams = clip
    cams = cams[:30]
    steps = [None] + [cams[t].floor_homography @ np.linalg.inv(cams[t - 1].floor_homography)
                      for t in range(1, 30)]
    chains = chain_transforms(steps)
    good = [Keyframe(k, cams[k].floor_homography, 0.9) for k in (0, 12, 24)]
    wrong = Keyframe(6, cams[6].floor_homography @ np.array(
        [[1, 0, 400.0], [0, 1, 100.0], [0, 0, 1]]), 0.9)
    for t in (3, 17, 29):
        H, kept = fuse(t, chains, good + [wrong], SIZE)
        assert _errors([_P_of(H)], [cams[t]])[0] < 0.5 and 6 not in kept and len(kept) == 3
    H, kept = fuse(5, chains, good, SIZE, available=4)  # causal: keyframe 0 only
    assert kept == [0]


def _P_of(H):
    P = np.zeros((3, 4))
    P[:, [0, 1, 3]] = H
    return P


def test_shot_camera_one_centre_then_rotation_and_focal(clip):
    _, cams = clip
    C = cams[0].C
    for cam in cams[:30:7]:
        R, f = rotation_and_focal(-2.5 * cam.floor_homography, C, SIZE)
        assert np.allclose(R, cam.R, atol=1e-8) and f == pytest.approx(cam.K[0, 0])
        assert np.allclose(shot_camera(R, f, C, SIZE).P, cam.P)
    rng = np.random.default_rng(1)
    px = np.array([[u, v] for u in (20, 320, 620) for v in (170, 260, 350)], float)
    noisy = []
    for cam in cams[:30:3]:
        xy, _ = cam.image_to_floor(px)
        H, _ = cv2.findHomography(xy, px + rng.normal(0, 1.5, px.shape), 0)
        noisy.append(H)
    assert np.linalg.norm(fit_centre(noisy, [1.0] * len(noisy), SIZE) - C) < 60  # of ~2800 cm


def test_smoothing_removes_noise_and_keeps_the_motion():
    t = np.arange(80.0)
    truth = np.column_stack([0.004 * t, 0.02 * np.sin(t / 15), 0 * t, 0.003 * t])
    noisy = truth + np.random.default_rng(0).normal(0, 5e-4, truth.shape)
    smoothed = smooth(noisy)
    assert np.abs(smoothed - truth).mean() < 0.65 * np.abs(noisy - truth).mean()
    gaps = noisy.copy()
    gaps[30:35] = np.nan
    assert np.isfinite(smooth(gaps)).all()


# ---------------------------------------------------------------- VideoRegistrar
@pytest.mark.parametrize("mode", ["offline", "online"])
def test_video_registrar_beats_per_frame_and_finds_the_cut(clip, mode):
    frames, cams = clip
    stub = ExactRegistrar(frames, cams, noise_px=4.0, wrong={10})
    video = VideoRegistrar(stub, VideoConfig(mode=mode, keyframe_every=5))
    regs = list(video.run(Frame(i, i / 25, f) for i, f in enumerate(frames)))
    assert [r.frame for r in regs] == list(range(len(frames)))
    assert [r.frame for r in regs if r.cut] == [30] and {r.shot for r in regs} == {0, 1}
    assert stub.calls < len(frames) / 3
    per_frame = ExactRegistrar(frames, cams, noise_px=4.0, wrong={10})
    single = [_P_of(per_frame.register(f).homography_court_to_image) for f in frames]
    e_video, e_single = _errors([r.camera for r in regs], cams), _errors(single, cams)
    assert e_video.mean() < 0.8 * e_single.mean(), (e_video.mean(), e_single.mean())
    assert regs[10].source == "tracked" and e_video[10] < 0.5 * e_single[10]  # not used
    centres = {r.shot: r.camera.C for r in regs}
    assert np.linalg.norm(centres[0] - cams[0].C) < 150
    if mode == "offline":  # one centre per shot
        assert all(np.allclose(r.camera.C, centres[r.shot]) for r in regs)
    else:  # causal: refined at each keyframe until five agree, then fixed
        late = [r for r in regs if r.shot == 0 and r.frame >= 28]
        assert all(np.allclose(r.camera.C, late[0].camera.C) for r in late)


@pytest.mark.parametrize("voting", ["unfollowed", "always", "never"])
def test_keyframes_vote_only_where_no_view_is_followed(clip, voting):
    """Hypothesis voting is for keyframes with nothing to judge them by: a shot's first
    frame; the other keyframes take one RANSAC pass (the followed view judges them)."""
    frames, cams = clip
    voted, one_pass = ExactRegistrar(frames, cams), ExactRegistrar(frames, cams)
    video = VideoRegistrar(voted, VideoConfig(keyframe_every=5, keyframe_voting=voting))
    video._one_pass = one_pass
    regs = list(video.run(Frame(i, i / 25, f) for i, f in enumerate(frames)))
    assert len(regs) == len(frames) and video.stats["keyframes"] >= 8
    expected_voted = {"unfollowed": 2, "always": video.stats["keyframes"], "never": 0}[voting]
    assert voted.calls == expected_voted, (voted.calls, one_pass.calls)  # two shot starts
    assert voted.calls + one_pass.calls == video.stats["keyframes"]


def test_streaming_keeps_no_frames_in_memory(clip):
    """A long shot must not hold its images: memory stays flat however long the shot."""
    import tracemalloc
    frames, cams = clip
    long_shot = frames[:30] * 4  # 120 frames of one shot (the pan, replayed)
    stub = ExactRegistrar(frames, cams)
    no_cuts = CutConfig(ratio=1e9, lost_ratio=1e8, min_difference=1e9)  # one 120-frame shot
    video = VideoRegistrar(stub, VideoConfig(keyframe_every=1000, cuts=no_cuts))
    tracemalloc.start()
    regs = video.run(Frame(i, i / 25, f.copy()) for i, f in enumerate(long_shot))
    assert next(regs).frame == 0  # offline: it comes after the whole shot was read
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 25 * frames[0].nbytes, peak / frames[0].nbytes  # 120 frames would be 120×


def test_a_degenerate_homography_in_a_shot_keeps_its_estimate_instead_of_raising():
    """A wild keyframe homography (an adapted model's, looking sideways out of the court)
    made the per-frame alignment's normal equations singular: numpy raised and
    `kalicalib video` stopped. The frame keeps its estimate; its neighbours are unaffected."""
    from kalicalib.video.shot import rotations_and_focals

    H = np.array([[-2.5486642167274174e-02, -3.1811296636694547e-01, 3.2059578364899505e+02],
                  [-7.0701353293115055e-02, 2.3679254874897804e-01, 9.0141897986035644e+01],
                  [-6.5065673047576397e-04, 4.2876154088140742e-04, 1.0]])
    C = np.array([1386.3403589109842, 2950.9056525768847, -1449.5607418150319])
    R, f = rotations_and_focals(H[None], C, (960, 540))  # (numerically singular, exactly)
    assert np.isfinite(R).all() and np.isfinite(f).all()
    good = Camera.look_at(C, [1400, 700, 0], 900.0, (960, 540), roll_deg=1.0)
    Rs, fs = rotations_and_focals(np.stack([H, good.floor_homography]), C, (960, 540))
    assert np.isfinite(Rs).all() and np.isfinite(fs).all()
    np.testing.assert_allclose(Rs[1], good.R, atol=1e-6)
    assert abs(fs[1] - 900.0) < 1e-3
