"""Video → one registration per frame: cuts, keyframes, tracking, one camera per shot.

Per frame: detect a cut (:mod:`.cuts`), track the view from the previous frame
(:mod:`.tracking`), and register it with the network when it starts a shot, when tracking
lost it, or every ``keyframe_every`` frames. A shot's frames are then solved together:
keyframes carried through the tracking chain and fused (:mod:`.anchor`), one camera centre
for the shot, per frame rotation and focal length smoothed (:mod:`.shot`). ``offline``
emits a shot when it ends (two-pass smoothing), ``online`` emits each frame ``lag_frames``
after it arrived (causal filter). Only per-frame numbers are kept, never images: memory does
not grow with the video.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field, replace
from typing import Iterable, Iterator

import cv2
import numpy as np

from ..camera import Camera
from ..court import FIBA, CourtSpec
from ..challenge import camera_to_entry
from ..errors import InputError, as_array, check_config
from ..registration import Registrar, RegistrationConfig
from ..registration.calibrate import CameraConfig
from ..registration.search import SearchConfig
from ..registration.fallback import camera_at_size, mean_camera
from ..registration.lens import LensConfig
from ..registration.result import unit_scale
from .anchor import AnchorConfig, Keyframe, chain_transforms, fuse
from .cuts import CutConfig, CutDetector
from .io import Frame
from .shot import ShotConfig
from .solve import OnlineShot, shot_cameras, smoothed_homography_cameras
from .follow import CourtFollower
from .lines import LineTrackConfig
from .tracking import TrackingConfig

MODES = ("offline", "online")
SOURCES = ("keyframe", "tracked", "fallback", "corrected")
KEYFRAME_VOTING = ("unfollowed", "always", "never")


@dataclass(frozen=True)
class VideoConfig:
    """How :class:`VideoRegistrar` works; ``keyframe_every`` in frames."""

    mode: str = "offline"
    keyframe_every: int = 25
    keyframe_margin: float = 0.1  # a keyframe this much less line-aligned than the followed
    # view is replaced by it
    keyframe_voting: str = "unfollowed"  # hypothesis voting only where no view is followed
    # (a shot's start, tracking lost): elsewhere the followed view judges the keyframe, and
    # one RANSAC pass + line refinement costs 0.1 s less
    alignment_scale: float = 0.03  # keyframe weight × exp((alignment − best) / this)
    player_box_px: tuple[int, int] = (60, 200)  # masked above each given foot point
    court: CourtSpec = FIBA
    cuts: CutConfig = CutConfig()
    lines: LineTrackConfig = LineTrackConfig()
    tracking: TrackingConfig = TrackingConfig()
    anchor: AnchorConfig = AnchorConfig()
    shot: ShotConfig = ShotConfig()
    shot_camera: bool = True  # False: smooth the fused homographies directly (the baseline)
    anchor_weight: float = 100.0  # a corrected frame's weight among its shot's keyframes
    # (the network's confidences are ≤ 1): it sets the median the others are judged by
    backtrack_frames: int = 250  # a correction is also followed back this far in its shot
    # (offline: those frames are held, JPEG-encoded, until it arrives)

    def __post_init__(self):
        check_config([(self.mode in MODES, f"mode must be one of {MODES}, got {self.mode!r}"),
                      (self.keyframe_voting in KEYFRAME_VOTING, f"keyframe_voting must be "
                       f"one of {KEYFRAME_VOTING}, got {self.keyframe_voting!r}"),
                      (self.keyframe_every >= 1,
                       f"keyframe_every must be ≥ 1, got {self.keyframe_every}")], "VideoConfig")


@dataclass
class FrameRegistration:
    """The camera of one video frame.

    ``source``: ``"keyframe"`` (registered by the network and kept), ``"tracked"`` (carried
    from keyframes by tracking), ``"fallback"`` (no estimate: the mean camera) or
    ``"corrected"`` (a person's correction, kept as given).
    ``homography_court_to_image``: court (x, y, 1) cm → image px of ``camera``.
    """

    frame: int
    time_s: float
    shot: int
    cut: bool
    source: str
    confidence: float
    camera: Camera
    keyframes: list[int] = field(default_factory=list)  # frames whose registration it uses
    registration: object | None = None  # the network's Registration on keyframes

    @property
    def status(self) -> str:
        return "fallback" if self.source == "fallback" else "ok"

    @property
    def homography_court_to_image(self) -> np.ndarray:
        H = self.camera.floor_homography
        return H / H[2, 2]

    def image_to_court(self, points_px, unit: str = "cm") -> np.ndarray:
        """(N, 2) court (x, y) of image points in ``unit`` (cm, m, ft); NaN above the
        horizon."""
        xy, valid = self.camera.image_to_floor(as_array(points_px, (None, 2), "points_px"))
        xy[~valid] = np.nan
        return xy / unit_scale(unit)

    def to_dict(self) -> dict:
        return {"frame": self.frame, "time_s": round(self.time_s, 6), "shot": self.shot,
                      "cut": self.cut, "source": self.source,
                      "confidence": round(float(self.confidence), 4), "keyframes": self.keyframes,
                      "homography_court_to_image": self.homography_court_to_image.tolist(),
                      "camera": camera_to_entry(self.camera)}


@dataclass
class _Raw:
    """What a shot keeps of a frame until it is solved: numbers, never the image."""

    index: int
    time_s: float
    size: tuple[int, int]
    step: np.ndarray | None  # previous frame px → this frame px (None: chain starts)
    cut: bool
    registration: object | None = None
    position: int = 0  # index within the shot
    line_scores: tuple[float, float] = (float("nan"), float("nan"))  # keyframe's, followed
    followed: np.ndarray | None = None  # the followed court homography at a keyframe
    corrected: Camera | None = None  # a person's camera of this frame: an anchor
    backtracked: tuple[np.ndarray, int] | None = None  # (court homography, frames to the
    # correction it was followed back from)

    def kept_self(self, kept: list[int]) -> bool:
        return self.position in kept


class VideoRegistrar:
    """Streaming video registration with a single-image :class:`~kalicalib.Registrar`.

    ``for reg in VideoRegistrar(registrar).run(frames): ...`` — ``frames`` any iterable of
    :class:`~kalicalib.video.io.Frame` (e.g. ``FrameSource(path).frames()``); registrations
    come out in frame order, one per frame.
    """

    def __init__(self, registrar, config: VideoConfig = VideoConfig()):
        if isinstance(registrar, Registrar) and registrar.grid.court != config.court:
            registrar = registrar.for_court(config.court)  # one network serves every court
        if isinstance(registrar, Registrar):  # keyframes: no mirrored second opinion (the
            # video figures are measured without it, and it would cost a network call)
            registrar = registrar.with_config(replace(registrar.config, second_opinion_below=0.0))
        self.registrar = registrar
        self.config = config
        self._one_pass = (registrar.with_config(replace(registrar.config, voting=False))
                          if isinstance(registrar, Registrar) else registrar)
        if registrar.grid.court != config.court:
            raise InputError(f"video: the registrar registers the {registrar.grid.court.name}"
                             f" court, the video is set to {config.court.name}")
        self.stats = {"keyframes": 0, "tracking_lost": 0, "alignment_drops": 0, "cuts": 0}

    @classmethod
    def from_checkpoint(cls, path=None, config: VideoConfig = VideoConfig(), device: str = "cpu",
                        backend: str | None = None, precision: str | None = None,
                        search: bool = True) -> "VideoRegistrar":
        """With a checkpoint or ``.onnx`` file (default: the bundled model), by default run
        with onnxruntime on a cached export, int8 when its check passed (``backends``).
        Keyframes are registered with the principal point at the image centre (a broadcast
        frame's) and without the lens fit: the shot camera replaces that stage."""
        return cls(cls.load_registrar(path, device, backend, precision, search), config)

    @staticmethod
    def load_registrar(path=None, device: str = "cpu", backend: str | None = None,
                       precision: str | None = None, search: bool = True) -> Registrar:
        """The keyframe :class:`~kalicalib.Registrar` :meth:`from_checkpoint` wraps, in the
        weights' own court: loaded once, it serves any number of videos of any court.
        ``path`` may be a list (experts pooled); ``search``: the likelihood chooser."""
        return Registrar.from_checkpoint(path, device, backend, RegistrationConfig(
            camera=CameraConfig(principal_point="centre"), lens=LensConfig(enabled=False),
            search=SearchConfig(enabled=search)), precision=precision)

    def run(self, frames: Iterable[Frame], points: dict | None = None, first_shot: int = 0,
            first_cut: bool = False, corrections: dict | None = None
            ) -> Iterator[FrameRegistration]:
        """Registrations of ``frames`` in order. ``points``: frame → (N, 2) foot pixels of
        players, masked out of tracking. ``first_shot``: the id of the first shot;
        ``first_cut``: the first frame is a cut (a run resumed at a shot's start continues
        as the uninterrupted one would). ``corrections``: frame → :class:`~kalicalib.Camera`
        a person gave (``kalicalib review``): that frame keeps it, and it anchors its shot —
        it stands in for the network there, the tracking restarts from it, and it outweighs
        the shot's other keyframes (``anchor_weight``), which it judges."""
        corrections = corrections or {}
        anchors = sorted(corrections)
        held: list[tuple[int, bytes, np.ndarray | None]] = []  # frames a correction ahead
        # in this shot will be followed back through
        c = self.config
        follower, cuts = CourtFollower(c.court, c.lines, c.tracking), CutDetector(c.cuts)
        shot, buffer, since_key, emitted = first_shot, [], 0, 0
        online, size, frame_count = None, None, 0
        for frame in frames:
            if size is None:
                size = tuple(frame.image.shape[1::-1])
            elif tuple(frame.image.shape[1::-1]) != size:
                raise InputError(f"frame {frame.index}: size {frame.image.shape[1::-1]} differs "
                                 f"from the first frame's {size}")
            step, cut = None, False
            if buffer:
                step = follower.step(frame.image, self._mask(frame, points))
                cut = cuts.update(frame.image, tracking_lost=step.motion is None)
                if cut:
                    held = []
                    yield from self._finish(buffer, shot, online, emitted)
                    shot, buffer, emitted, online, step = shot + 1, [], 0, None, None
                    self.stats["cuts"] += 1
            else:
                cuts.update(frame.image)
                if first_cut and frame_count == 0:
                    cuts.mark_cut()
                    cut = True
            frame_count += 1
            if step is None:
                follower.start(frame.image)
            elif step.motion is None:
                self.stats["tracking_lost"] += 1
            raw = _Raw(frame.index, frame.time_s, size, None if step is None else step.motion, cut,
                       position=len(buffer))
            drop = step is not None and step.motion is not None and step.alignment < \
                c.lines.min_alignment  # NaN (no court homography yet) compares False
            self.stats["alignment_drops"] += int(drop)
            since_key += 1
            if frame.index in corrections:
                raw.corrected = corrections[frame.index]
                H = raw.corrected.floor_homography
                follower.anchor(frame.image, H / H[2, 2], force=True)
                since_key = 0
                self._backtrack(buffer, raw, held, frame.image, H / H[2, 2], points)
                held = []
            else:
                ahead = bisect.bisect_right(anchors, frame.index)
                if c.mode == "offline" and ahead < len(anchors) and \
                        anchors[ahead] - frame.index <= c.backtrack_frames:
                    ok, jpeg = cv2.imencode(".jpg", frame.image,
                                            [cv2.IMWRITE_JPEG_QUALITY, 95])
                    if ok:
                        held.append((len(buffer), jpeg.tobytes(), self._mask(frame, points)))
                if not buffer or raw.step is None or since_key >= c.keyframe_every or drop:
                    raw.registration = self._keyframe_registrar(follower).register(frame.image)
                    self.stats["keyframes"] += 1
                    since_key = 0
                    if raw.registration.ok:
                        raw.line_scores = follower.anchor(
                            frame.image, raw.registration.homography_court_to_image)
                        raw.followed = follower.followed
            buffer.append(raw)
            if c.mode == "online":
                if online is None:
                    online = OnlineShot(c.shot)
                while emitted < len(buffer) - c.shot.lag_frames:
                    yield self._solve_online(buffer, emitted, shot, online)
                    emitted += 1
        yield from self._finish(buffer, shot, online, emitted)

    def _backtrack(self, buffer, raw, held, image, H, points) -> None:
        """Follow a correction's view (frame ``raw``, not yet in ``buffer``) back through
        the ``held`` frames of its shot, latest first, until the view is lost. Each frame
        reached keeps that court homography as evidence (:meth:`_keyframes`), and its
        link to the next frame becomes the backward motion: the forward one may have
        followed a wrong view, and would carry the correction wrongly."""
        if not held:
            return
        c = self.config
        back = CourtFollower(c.court, c.lines, c.tracking)
        back.start(image)
        back.anchor(image, H, force=True)
        later = raw
        for position, jpeg, mask in reversed(held):
            past = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
            step = back.step(past, mask)  # motion: the later frame's px → this frame's
            if step.motion is None:
                later.step = None
            else:
                G = np.linalg.inv(step.motion)
                later.step = G / G[2, 2]
            if back.T is None:
                return
            buffer[position].backtracked = (back.T.copy(), raw.position - position)
            later = buffer[position]

    def _keyframe_registrar(self, follower: CourtFollower) -> Registrar:
        vote = self.config.keyframe_voting
        if vote == "always" or (vote == "unfollowed" and follower.T is None):
            return self.registrar
        return self._one_pass

    def _mask(self, frame: Frame, points: dict | None) -> np.ndarray | None:
        if not points or frame.index not in points:
            return None
        h, w = frame.image.shape[:2]
        mask = np.full((h, w), 255, np.uint8)
        bw, bh = self.config.player_box_px
        for u, v in np.asarray(points[frame.index], float).reshape(-1, 2):
            if np.isfinite(u) and np.isfinite(v):
                mask[max(0, int(v - bh)):max(0, int(v + 10)),
                     max(0, int(u - bw / 2)):max(0, int(u + bw / 2))] = 0
        return mask

    # ------------------------------------------------------------------ solving a shot
    def _finish(self, buffer, shot, online, emitted) -> Iterator[FrameRegistration]:
        if not buffer:
            return
        if self.config.mode == "online":
            for t in range(emitted, len(buffer)):
                yield self._solve_online(buffer, t, shot, online)
        else:
            yield from self._solve_offline(buffer, shot)

    def _keyframes(self, buffer) -> list[Keyframe]:
        """The shot's evidence, one per keyframe: the network's registration or, when that
        aligns with the painted lines clearly worse, the view followed into that frame.
        Weighted by confidence and by line alignment against the shot's best (a keyframe
        that sits worse on the lines than the others is outweighed)."""
        keys, scores, anchors = [], [], []
        for t, r in enumerate(buffer):
            if r.corrected is not None:
                H = r.corrected.floor_homography
                anchors.append(Keyframe(t, H / H[2, 2], self.config.anchor_weight,
                                        corrected=True))
                continue
            if r.backtracked is not None:  # drifts away from the correction: weighs less
                H, distance = r.backtracked
                anchors.append(Keyframe(t, H, self.config.anchor_weight * float(np.exp(
                    -distance / self.config.anchor.time_constant_frames)), network=False,
                    corrected=True))
            if r.registration is None or not r.registration.ok:
                continue
            own, followed = r.line_scores
            conf = float(r.registration.confidence)
            if followed - own > self.config.keyframe_margin:  # NaN: nothing followed
                keys.append(Keyframe(t, r.followed, conf, network=False))
                scores.append(followed)
            else:
                keys.append(Keyframe(t, r.registration.homography_court_to_image, conf))
                scores.append(own)
        if keys:
            best = max(scores)
            for k, s in zip(keys, scores):
                k.confidence *= float(np.exp((s - best) / self.config.alignment_scale))
        return sorted(keys + anchors, key=lambda k: k.frame)

    def _solve_offline(self, buffer, shot) -> Iterator[FrameRegistration]:
        size = buffer[0].size
        chains = chain_transforms([r.step for r in buffer])
        keys = self._keyframes(buffer)
        fused = [fuse(t, chains, keys, size, self.config.anchor) for t in range(len(buffer))]
        Hs, chain_ids = [f[0] for f in fused], [c[0] for c in chains]
        if self.config.shot_camera:
            cameras = shot_cameras(Hs, keys, size, self.config.shot, chain_ids)
        else:
            cameras = smoothed_homography_cameras(Hs, size, chain_ids)
        for t, (r, (_, kept), cam) in enumerate(zip(buffer, fused, cameras)):
            yield self._record(r, shot, cam, kept, keys, size)

    def _solve_online(self, buffer, t, shot, online: "OnlineShot") -> FrameRegistration:
        size = buffer[0].size
        chains = online.chains(buffer)
        keys = self._keyframes(buffer)
        H, kept = fuse(t, chains, keys, size, self.config.anchor,
                       available=len(buffer) - 1)
        camera = online.camera(H, keys, size, chains[t][0])
        return self._record(buffer[t], shot, camera, kept, keys, size)

    def _record(self, raw: _Raw, shot, camera, kept, keys, size) -> FrameRegistration:
        t = raw.index
        if raw.corrected is not None:
            return FrameRegistration(t, raw.time_s, shot, raw.cut, "corrected", 1.0,
                                     raw.corrected, [int(k) for k in kept], None)
        if camera is None:
            fallback = self.registrar.fallback_camera
            camera = camera_at_size(fallback, size) if fallback is not None else mean_camera(size)
            source, confidence = "fallback", 0.0
        else:
            own = any(k.frame == raw.position and k.network for k in keys)
            source = "keyframe" if own and raw.kept_self(kept) else "tracked"
            conf = {k.frame: k.confidence for k in keys if not k.corrected}
            if any(k.corrected and k.frame in kept for k in keys):
                confidence = 1.0  # carried from a person's correction
            else:  # the kept keyframes' confidence, times the share of keyframes that agreed
                confidence = float(np.mean([conf[k] for k in kept])) * len(kept) / len(conf)
        return FrameRegistration(t, raw.time_s, shot, raw.cut, source, confidence,
                                 camera, [int(k) for k in kept], raw.registration)
