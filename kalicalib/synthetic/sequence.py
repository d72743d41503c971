"""Synthetic broadcast video: camera heads that pan, tilt and zoom after the play, with cuts.

A sequence is a pure function of ``(seed, SequenceConfig)``: one arena; a *play point* (the
ball carrier) moving smoothly over the court; ``n_shots`` shots, each from its own fixed
camera centre of the real rig ranges (:class:`~kalicalib.synthetic.poses.PoseConfig`), whose
head follows the play with bounded angular speed and acceleration and zooms slowly (40–120
px/m at 960 px width at the view centre, ≥ 3 m of the far sideline in view). Pinhole cameras:
square pixels, principal point at the image centre, no lens distortion. Photometry is held
per shot (:class:`~kalicalib.synthetic.photometry.HeldPhotometry`): only the sensor noise is
redrawn per frame, motion blur follows the head's speed, a score bar stays put: no flicker.

World cm (+z down), angles in degrees, time in s, sizes (width, height) in px.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterator

import numpy as np
from tqdm import tqdm

from ..camera import Camera
from ..challenge import camera_to_entry, write_ground_truth
from ..court import FIBA, CourtSpec
from ..errors import DegenerateGeometryError, InputError, check_config
from ..files import quoted, write_json
from ..video.io import VideoWriter
from ..views import px_per_m_at, visible_sideline_x_range
from .appearance import FAMILIES, AppearanceConfig
from .photometry import (apply_held_photometry, draw_broadcast_graphics, draw_score_bar,
                         sample_held_photometry)
from .poses import PoseConfig, _rotation, _skewed
from .render import render_frame
from .runners import cast_players
from .scene import Ball, build_arena
from .seeding import stream_rng

_LEAD_S = 0.3  # the operator anticipates: the head aims where the play will be 0.3 s later
_SHOT_TRIES = 40  # camera centres / zoom plans tried per shot before giving up
_REFERENCE_WIDTH = 960  # px/m limits are given at this image width


@dataclass(frozen=True)
class SequenceConfig:
    """A synthetic broadcast sequence.

    ``n_frames`` at ``fps`` (whole frames per second: the MP4's rate), ``size`` (W, H) even
    px, ``n_shots`` shots of ≥ ``min_shot_frames`` frames (``n_shots - 1`` cuts), appearance
    ``families``, ``players`` on the floor (and a ball when > 0). Motion limits of the head:
    pan and tilt speed (deg/s), angular acceleration (deg/s²), zoom rate ``|d ln f / dt|``
    (1/s); ``px_per_m`` at the view centre at 960 px width; a constant roll within
    ±``max_roll_deg`` per shot; play-point speed (cm/s); consecutive shots' camera centres at
    least ``min_camera_move_cm`` apart; camera centres from ``rig``'s ranges. The arena
    (floor, lines, stands, boards, kits) is drawn from ``arena_seed`` when it is set, else
    from the sequence's own seed: sequences sharing an ``arena_seed`` are games in one venue.
    """

    n_frames: int = 200
    fps: float = 25.0
    size: tuple[int, int] = (960, 540)
    n_shots: int = 3
    min_shot_frames: int = 30
    families: str = "holdout"
    players: int = 10
    max_pan_speed_deg_s: float = 25.0
    max_tilt_speed_deg_s: float = 10.0
    max_angular_accel_deg_s2: float = 60.0
    max_zoom_rate: float = 0.4
    px_per_m: tuple[float, float] = (40.0, 120.0)
    max_roll_deg: float = 2.0
    max_play_speed_cm_s: float = 600.0
    min_camera_move_cm: float = 400.0
    rig: PoseConfig = PoseConfig()
    arena_seed: int | None = None

    def __post_init__(self):
        (w, h), (lo, hi), n = self.size, self.px_per_m, self.n_shots * self.min_shot_frames
        limits = (self.max_pan_speed_deg_s, self.max_tilt_speed_deg_s,
                  self.max_angular_accel_deg_s2, self.max_zoom_rate, self.max_play_speed_cm_s)
        check_config([
            (1 <= self.fps <= 240 and self.fps == round(self.fps),
             f"fps must be a whole number in 1–240, got {self.fps}"),
            (min(w, h) >= 16 and w % 2 == h % 2 == 0,
             f"size must be even and at least 16 px each way (H.264), got {w}x{h}"),
            (min(self.n_shots, self.min_shot_frames) >= 1 and self.n_frames >= n,
             f"{self.n_frames} frames cannot hold {self.n_shots} shots of ≥ "
             f"{self.min_shot_frames} frames"),
            (self.families in FAMILIES, f"families: one of {list(FAMILIES)}, got "
                                        f"{self.families!r}"),
            (0 <= self.players <= 30, f"players must be in 0–30, got {self.players}"),
            (min(limits) > 0 and 0 < lo < hi, "motion limits and px_per_m must be positive, "
                                              "px_per_m LO < HI"),
            (0 <= self.max_roll_deg <= 10 and self.min_camera_move_cm >= 0,
             "max_roll_deg must be in 0–10 and min_camera_move_cm ≥ 0"),
        ], "sequence")

    def venue_seed(self, seed: int) -> int:
        """The seed the arena of sequence ``seed`` is drawn from."""
        return int(seed if self.arena_seed is None else self.arena_seed)

    @property
    def appearance(self) -> AppearanceConfig:
        """The appearance of the sequence's frames (never lens distortion)."""
        return AppearanceConfig(families=self.families, lens_distortion=False,
                                players=self.players > 0, max_players=self.players)


@dataclass(frozen=True, eq=False)
class SequencePlan:
    """The geometry of a sequence: per frame its ``cameras``, ``shots`` id, ``play_cm``
    (N, 2) play point and ``head_speed_deg_s`` (N,) angular speed of the head; per shot its
    camera ``centres_cm`` (S, 3)."""

    cameras: list[Camera]
    shots: list[int]
    play_cm: np.ndarray
    head_speed_deg_s: np.ndarray
    centres_cm: np.ndarray


def cuts_of(shots: list[int]) -> list[int]:
    """Frame indices where a new shot starts (frame 0 excluded)."""
    return [i for i in range(1, len(shots)) if shots[i] != shots[i - 1]]


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def follow(target: np.ndarray, dt: float, omega: float, max_speed: float, max_accel: float,
           feed_forward: bool = True) -> np.ndarray:
    """A critically damped pursuit of ``target`` (N,) or (N, D), sampled every ``dt`` s.

    Natural frequency ``omega`` (rad/s); with ``feed_forward`` the target's own rate is
    followed too (no lag on ramps). Speed ≤ ``max_speed`` and acceleration ≤ ``max_accel``
    (norms, target units per s and s²) hold exactly between samples; starts on target.
    """
    target = np.asarray(target, float)
    flat, out = target.reshape(len(target), -1), np.empty((len(target), target[0].size))
    rate = np.gradient(flat, dt, axis=0) if feed_forward and len(flat) > 1 else np.zeros_like(flat)
    p, v = flat[0].copy(), _clip_norm(rate[0], max_speed)
    for i in range(len(flat)):
        out[i] = p
        a = _clip_norm(omega ** 2 * (flat[i] - p) + 2 * omega * (rate[i] - v), max_accel)
        v = _clip_norm(v + a * dt, max_speed)
        p = p + v * dt
    return out.reshape(target.shape)


def shot_lengths(rng: np.random.Generator, config: SequenceConfig) -> list[int]:
    """``n_shots`` random frame counts ≥ ``min_shot_frames`` summing to ``n_frames``."""
    extra = config.n_frames - config.n_shots * config.min_shot_frames
    add = np.floor(rng.dirichlet(np.full(config.n_shots, 2.0)) * extra).astype(int)
    add[: extra - int(add.sum())] += 1
    return [config.min_shot_frames + int(a) for a in add]


def play_path(rng: np.random.Generator, config: SequenceConfig,
              court: CourtSpec = FIBA) -> np.ndarray:
    """(n_frames, 2) floor cm: the play point, smoothly chasing random waypoints.

    Waypoints change every 0.8–3 s: often a small move (a set play: the camera nearly still),
    sometimes a switch of half (a fast break), else a new spot in the current half.
    """
    L, W = court.length_cm, court.width_cm
    lo, hi = np.array([200.0, W / 6]), np.array([L - 200.0, 0.7 * W])
    halves = ((lo[0], L / 2 + 200), (L / 2 - 200, hi[0]))  # x ranges of the two halves
    half, targets, i = int(rng.integers(2)), np.empty((config.n_frames, 2)), 0
    point = np.array([rng.uniform(*halves[half]), rng.uniform(lo[1], hi[1])])
    while i < config.n_frames:
        k = max(1, int(rng.uniform(0.8, 3.0) * config.fps))
        kind = rng.uniform()
        half = 1 - half if 0.2 <= kind < 0.4 else half
        point = np.clip(point + rng.normal(0, 80, 2) if kind < 0.2 else np.array(
            [rng.uniform(*halves[half]), rng.uniform(lo[1], hi[1])]), lo, hi)
        targets[i:i + k] = point
        i += k
    return follow(targets, 1 / config.fps, 1.5, config.max_play_speed_cm_s, 500.0,
                  feed_forward=False)


def pinhole_camera(centre_cm, pan_deg: float, tilt_deg: float, roll_deg: float,
                   focal_px: float, size: tuple[int, int]) -> Camera:
    """Square pixels, principal point at the image centre, no distortion; angles as
    :func:`~kalicalib.synthetic.poses._rotation` (pan from +x toward +y, tilt down)."""
    R = _rotation(pan_deg, tilt_deg, roll_deg)
    w, h = size
    K = np.array([[focal_px, 0, (w - 1) / 2], [0, focal_px, (h - 1) / 2], [0, 0, 1.0]])
    return Camera(K=K, R=R, T=-R @ np.asarray(centre_cm, float), image_size=tuple(size))


def view_problem(camera: Camera, config: SequenceConfig, court: CourtSpec = FIBA) -> str | None:
    """Why ``camera`` is no broadcast view of the court, or None: its optical axis must meet
    the floor near the court, ≥ 3 m of the far sideline must show, and the view centre must
    be at ``config.px_per_m`` (at 960 px width, 1 % slack)."""
    R, C = camera.R, camera.C
    if R[2, 2] <= 1e-6:
        return "the optical axis misses the floor"
    hit = C + (-C[2] / R[2, 2]) * R[2]
    if not (-300 < hit[0] < court.length_cm + 300 and -150 < hit[1] < court.width_cm):
        return f"the optical axis meets the floor at ({hit[0]:.0f}, {hit[1]:.0f}) cm"
    span = visible_sideline_x_range(camera, court)
    if span is None or span[1] - span[0] < 300:
        return "less than 3 m of the far sideline in view"
    ppm = px_per_m_at(camera, hit[:2]) * _REFERENCE_WIDTH / camera.image_size[0]
    if not 0.99 * config.px_per_m[0] <= ppm <= 1.01 * config.px_per_m[1]:
        return f"{ppm:.0f} px/m at the view centre (want {config.px_per_m})"
    return None


def _aim(C: np.ndarray, points: np.ndarray, ppm: np.ndarray,
         size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Desired (pan°, tilt°, ln focal px) per frame to show floor ``points`` (N, 2) at
    ``ppm`` px/m, zoomed out and tilted up where needed to keep the far sideline in view."""
    dx, dy, height = points[:, 0] - C[0], points[:, 1] - C[1], -C[2]
    pan, ground = np.arctan2(dy, dx), np.hypot(dx, dy)
    tilt = np.arctan2(height, ground)
    along_x = np.cos(tilt) * np.cos(pan)  # the axis's component along court x
    focal = ppm * np.hypot(ground, height) / (100.0 * np.sqrt(1 - along_x ** 2))
    tilt_line = np.arctan2(height, C[1] / np.maximum(-np.sin(pan), 1e-3))  # far sideline
    need = (tilt - tilt_line) / 1.4 + np.deg2rad(1.0)  # half vertical fov showing both
    focal = np.minimum(focal, size[1] / 2 / np.tan(need))
    half_v = np.arctan(size[1] / 2 / focal)
    tilt = np.minimum(tilt, tilt_line + 0.7 * half_v)
    return np.rad2deg(pan), np.rad2deg(tilt), np.log(focal)


def _zoom_plan(rng: np.random.Generator, n: int, tight: bool, config: SequenceConfig
               ) -> np.ndarray:
    """(n,) px/m at 960 px width: one slow zoom (or none) inside the wide or tight half."""
    (lo, hi), mid = np.log(config.px_per_m), float(np.log(config.px_per_m).mean())
    a, b = (mid, hi - 0.08) if tight else (lo + 0.08, mid)
    start = rng.uniform(a, b)
    reach = min(0.5, 0.4 * config.max_zoom_rate * n / config.fps)
    end = start if rng.uniform() < 0.4 else float(np.clip(start + rng.uniform(-reach, reach), a, b))
    s = np.linspace(0.0, 1.0, n)
    return np.exp(start + (end - start) * s * s * (3 - 2 * s))


def _plan_shot(rng: np.random.Generator, play: np.ndarray, frames: range,
               previous: np.ndarray | None, tight: bool, config: SequenceConfig,
               court: CourtSpec) -> tuple[list[Camera], np.ndarray, np.ndarray]:
    """(cameras, centre, head speed °/s) of one shot; redrawn until every frame is a view."""
    dt, size = 1 / config.fps, config.size
    ahead = np.minimum(np.arange(frames.start, frames.stop) + int(round(_LEAD_S * config.fps)),
                       len(play) - 1)
    accel, rig, problem = config.max_angular_accel_deg_s2, config.rig, "no try"
    for _ in range(_SHOT_TRIES):
        for _ in range(100):  # a centre of the rig ranges, away from the previous shot's
            C = np.array([rng.uniform(*rig.centre_x_cm), _skewed(rng, rig.centre_y_cm),
                          rng.uniform(*rig.centre_z_cm)])
            if previous is None or np.linalg.norm(C - previous) >= config.min_camera_move_cm:
                break
        roll = rng.uniform(-config.max_roll_deg, config.max_roll_deg)
        ppm = _zoom_plan(rng, len(frames), tight, config) * size[0] / _REFERENCE_WIDTH
        pan_d, tilt_d, lnf_d = _aim(C, play[ahead], ppm, size)
        pan = follow(pan_d, dt, 2.5, config.max_pan_speed_deg_s, accel)
        tilt = follow(tilt_d, dt, 2.5, config.max_tilt_speed_deg_s, accel)
        lnf = follow(lnf_d, dt, 2.0, config.max_zoom_rate, 2 * config.max_zoom_rate)
        cameras = [pinhole_camera(C, p, t, roll, np.exp(f), size)
                   for p, t, f in zip(pan, tilt, lnf)]
        problem = next((p for p in (view_problem(c, config, court) for c in cameras) if p), None)
        if problem is None:
            rates = np.hypot(np.gradient(pan, dt) * np.cos(np.deg2rad(tilt)),
                             np.gradient(tilt, dt)) if len(frames) > 1 else np.zeros(1)
            return cameras, C, rates
    raise DegenerateGeometryError(f"sequence: no camera of the rig ranges films frames "
                                  f"{frames.start}–{frames.stop - 1} ({problem})")


def plan_sequence(seed: int, config: SequenceConfig = SequenceConfig(),
                  court: CourtSpec = FIBA) -> SequencePlan:
    """The cameras of every frame of sequence ``seed`` (a pure function of its arguments)."""
    lengths = shot_lengths(stream_rng(seed, "sequence-shots"), config)
    play = play_path(stream_rng(seed, "sequence-play"), config, court)
    tight = bool(stream_rng(seed, "sequence-zoom").uniform() < 0.5)
    shots, start, centre = [], 0, None  # per shot: (cameras, centre, head speed)
    for s, n in enumerate(lengths):
        shots.append(_plan_shot(stream_rng(seed, "sequence-shot", s), play,
                                range(start, start + n), centre, tight, config, court))
        centre, start, tight = shots[-1][1], start + n, not tight  # cut to another zoom too
    return SequencePlan([c for shot in shots for c in shot[0]],
                        [s for s, n in enumerate(lengths) for _ in range(n)], play,
                        np.concatenate([shot[2] for shot in shots]),
                        np.array([shot[1] for shot in shots]))


def sequence_cameras(seed: int, config: SequenceConfig = SequenceConfig()
                     ) -> tuple[list[Camera], list[int]]:
    """(one camera per frame, the shot id of each frame) of sequence ``seed``."""
    plan = plan_sequence(seed, config)
    return plan.cameras, plan.shots


def sequence_arena(seed: int, config: SequenceConfig = SequenceConfig(),
                   court: CourtSpec = FIBA):
    """The arena of sequence ``seed`` (from ``config.arena_seed`` when that is set)."""
    return build_arena(stream_rng(config.venue_seed(seed), "sequence-arena"), config.appearance,
                       court)


def render_sequence(seed: int, config: SequenceConfig = SequenceConfig(),
                    court: CourtSpec = FIBA) -> Iterator[tuple[int, np.ndarray, Camera, int]]:
    """(frame index, (H, W, 3) BGR uint8 image, exact camera, shot id), frame by frame."""
    plan = plan_sequence(seed, config, court)
    appearance = config.appearance
    arena = sequence_arena(seed, config, court)
    runners = cast_players(stream_rng(seed, "sequence-players"), arena.team_bgr, config.players)
    # the geometry only: render_frame's photometry switched off, applied here per shot
    geometry = replace(appearance, lighting=False, vignetting=False, motion_blur=False,
                       noise=False, jpeg=False, score_bar=False, families="train")
    score_bar = appearance.score_bar and stream_rng(seed, "sequence-bar").uniform() < 0.7
    photo = [stream_rng(seed, "sequence-photo", s) for s in range(config.n_shots)]
    held = [sample_held_photometry(rng, config.size, appearance) for rng in photo]
    exposure_s = [(rng.uniform(1 / 100, 1 / 40) if appearance.harsh else rng.uniform(
        1 / 500, 1 / 100)) * appearance.motion_blur for rng in photo]  # 0: no motion blur
    idle = np.random.default_rng(0)  # render_frame draws nothing from it with ``geometry``
    for i, (camera, shot) in enumerate(zip(plan.cameras, plan.shots)):
        t = i / config.fps
        scene = [r.at(plan.play_cm[i], t, court) for r in runners]
        if runners:  # the ball, dribbled at the play point: a bounce every 0.45 s
            x, y = plan.play_cm[i]
            scene.append(Ball(np.array([x + 25, y + 10, -18 - 75 * abs(np.sin(np.pi * t / 0.45))])))
        result = render_frame(camera, arena, scene, idle, geometry)
        speed_px_s = np.deg2rad(plan.head_speed_deg_s[i]) * camera.K[0, 0]
        image = apply_held_photometry(result.image, stream_rng(seed, "sequence-noise", i),
                                      held[shot], int(round(speed_px_s * exposure_s[shot])))
        mask = np.zeros(image.shape[:2], np.uint8)
        if score_bar:  # the same draws every frame: the same bar at the same place
            draw_score_bar(image, mask, stream_rng(seed, "sequence-bar", 1), arena.team_bgr)
        if appearance.harsh:
            draw_broadcast_graphics(image, mask, stream_rng(seed, "sequence-graphics"))
        yield i, image, camera, shot


def sequence_record(seed: int, config: SequenceConfig, cameras: list[Camera],
                    shots: list[int]) -> dict:
    """The ``sequence.json`` of a rendered sequence: timing, cuts, per-frame cameras."""
    return {"fps": config.fps, "size": list(config.size), "n_frames": len(cameras),
            "cuts": cuts_of(shots), "seed": int(seed), "families": config.families,
            "arena_seed": config.venue_seed(seed),
            "frames": [{"frame": i, "time_s": i / config.fps, "shot": s,
                        "camera": camera_to_entry(c)}
                       for i, (c, s) in enumerate(zip(cameras, shots))]}


def write_sequence(out_dir: str | Path, seed: int, config: SequenceConfig = SequenceConfig(),
                   progress: bool = True) -> dict:
    """Render sequence ``seed`` into ``out_dir``: ``sequence.mp4`` (H.264 at ``config.fps``),
    ``ground_truth.json`` (challenge format, one camera per frame) and ``sequence.json``
    (:func:`sequence_record`); every file is written atomically. Returns a summary."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{quoted(out_dir)}: exists and is not a folder")
    cameras, shots, frames = [], [], render_sequence(seed, config)
    with VideoWriter(out_dir / "sequence.mp4", config.fps, config.size) as video:
        for _, image, camera, shot in tqdm(frames, total=config.n_frames, unit="frame",
                                           desc=f"sequence {out_dir.name}", disable=not progress):
            video.write(image)
            cameras.append(camera)
            shots.append(shot)
    write_ground_truth(out_dir / "ground_truth.json", cameras, config.size)
    write_json(out_dir / "sequence.json", sequence_record(seed, config, cameras, shots))
    return {"frames": len(cameras), "cuts": cuts_of(shots), "out": str(out_dir)}
