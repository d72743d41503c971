"""The frame renderer: floor texture warp, 3-D surroundings, lens, photometry.

Frames are rendered straight at the view size with the view camera (``K' = A K``), not
cut from a raw frame. The floor is one ``cv2.warpPerspective`` of a cached texture through
``camera.floor_homography @ court_from_texture``; the region above the horizon is never
touched by it because the floor quad is clipped to the near plane before projection.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from ..camera import Camera
from ..challenge import CHALLENGE_SIZE
from ..court import FIBA, CourtSpec, court_markings_cm, densify
from ..errors import DegenerateGeometryError
from ..views import px_per_m_at
from .appearance import AppearanceConfig
from .drawing import Target, warp_plane
from .floor import FloorTexture
from .lens import distort, pinhole_canvas
from .photometry import apply_photometry, draw_broadcast_graphics, draw_score_bar, jpeg
from .poses import PoseConfig, PosePool, PoseSampler, View
from .scene import Arena, build_arena, draw_scene_objects, draw_surroundings, sample_players
from .seeding import stream_rng

_FAR_CM = 12000.0  # the floor plane is drawn this far around the court


@dataclass
class RenderResult:
    """A rendered frame: ``image`` (H, W, 3) BGR uint8, its exact ``camera`` and
    ``occlusion`` (H, W) bool, True where the floor is hidden (by stands, boards, players,
    backboards, the score bar) or not in view (above the horizon)."""

    image: np.ndarray
    camera: Camera
    occlusion: np.ndarray
    info: dict = field(default_factory=dict)


def _background(size: tuple[int, int], bgr) -> np.ndarray:
    """A dark vertical gradient: what shows where nothing else is drawn."""
    w, h = size
    t = np.linspace(0.6, 1.0, h, dtype=np.float32)[:, None]
    column = (t * np.asarray(bgr, np.float32)).astype(np.uint8)[:, None, :]
    return cv2.resize(column, (w, h), interpolation=cv2.INTER_NEAREST)


def _floor_level(camera: Camera, floor: FloorTexture) -> FloorTexture:
    """The full texture, or its half level where the view minifies it more than 2×."""
    w, h = camera.image_size
    pts, ok = camera.image_to_floor(np.array([[w / 2, h * 0.6]]))
    if not ok[0]:
        return floor
    try:
        ppm = px_per_m_at(camera, pts[0])
    except DegenerateGeometryError:
        return floor
    return floor.half if ppm < 0.5 * 100.0 / floor.cm_per_px else floor


def draw_floor(target: Target, floor: FloorTexture) -> None:
    """Warp the floor texture; clears the occlusion mask where the floor shows."""
    level = _floor_level(target.camera, floor)
    th, tw = level.image.shape[:2]
    c = level.cm_per_px
    origin = [level.x_min_cm - 0.5 * c, level.y_min_cm - 0.5 * c, 0.0]
    quad = np.array([[-_FAR_CM, -_FAR_CM, 0], [_FAR_CM, -_FAR_CM, 0],
                     [_FAR_CM, _FAR_CM, 0], [-_FAR_CM, _FAR_CM, 0]])
    warp_plane(target, level.image, origin, [tw * c, 0, 0], [0, th * c, 0], polygon_cm=quad,
               occludes=False, border=cv2.BORDER_REPLICATE)


_COVERAGE_LEVELS = 8


@lru_cache(maxsize=4)
def _line_segments(court: CourtSpec) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per court marking: points every ≤ 20 cm (N, 2), segment midpoints and unit normals."""
    out = []
    for polyline in court_markings_cm(court).values():
        pts = densify(polyline[:, :2], 20.0)
        tangent = pts[1:] - pts[:-1]
        normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
        normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-12
        out.append((pts, 0.5 * (pts[1:] + pts[:-1]), normal))
    return out


def draw_thin_lines(target: Target, floor: FloorTexture, court: CourtSpec = FIBA,
                    max_width_px: float = 2.5) -> None:
    """Court lines thinner than ``max_width_px`` in the image, drawn with their coverage.

    Sampling the texture skips lines that shrink below a pixel (far sidelines seen at a
    grazing angle come out dotted); there they are blended in at opacity = projected width,
    centred on the model polylines, as an ideal camera would integrate them.
    """
    cam = target.camera
    half = floor.line_width_cm / 2
    w, h = target.size
    groups: list[list[np.ndarray]] = [[] for _ in range(_COVERAGE_LEVELS)]
    for pts, mid, normal in _line_segments(court):
        ends = np.concatenate([pts, mid + half * normal, mid - half * normal])
        cam_pts = np.column_stack([ends, np.zeros(len(ends))]) @ cam.R.T + cam.T
        front = cam_pts[:, 2] > 10.0
        uv = cam_pts @ cam.K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            px = uv[:, :2] / uv[:, 2:3]
        n = len(pts)
        p, a, b = px[:n], px[n:n + len(mid)], px[n + len(mid):]
        ok = front[:n][1:] & front[:n][:-1] & front[n:n + len(mid)] & front[n + len(mid):]
        width = np.linalg.norm(a - b, axis=1)
        inside = (np.minimum(p[1:, 0], p[:-1, 0]) < w) & (np.maximum(p[1:, 0], p[:-1, 0]) >= 0)
        inside &= (np.minimum(p[1:, 1], p[:-1, 1]) < h) & (np.maximum(p[1:, 1], p[:-1, 1]) >= 0)
        for k in np.nonzero(ok & inside & (width < max_width_px))[0]:
            level = min(_COVERAGE_LEVELS - 1, int(width[k] / max_width_px * _COVERAGE_LEVELS))
            groups[level].append(np.round(p[k:k + 2] * 16).astype(np.int32))
    if not any(groups):
        return
    coverage = np.zeros((h, w), np.uint8)
    for level, segments in enumerate(groups):
        if segments:
            alpha = min(1.0, (level + 0.5) / _COVERAGE_LEVELS * max_width_px)
            cv2.polylines(coverage, segments, False, int(255 * alpha), 1, cv2.LINE_AA, 4)
    coverage[target.mask != 0] = 0  # only where the floor shows
    ys, xs = np.nonzero(coverage)
    a = coverage[ys, xs].astype(np.float32)[:, None] / 255.0
    pixels = target.image[ys, xs].astype(np.float32)
    target.image[ys, xs] = (pixels * (1 - a) + np.asarray(floor.line_bgr, np.float32) * a
                            ).astype(np.uint8)


def render_frame(camera: Camera, arena: Arena, players: list, rng: np.random.Generator,
                 appearance: AppearanceConfig) -> RenderResult:
    """Render one frame of ``arena`` seen by ``camera`` (image_size required).

    ``rng`` drives the per-frame photometry only; the scene is fixed by ``arena``/``players``.
    """
    if camera.image_size is None:
        raise DegenerateGeometryError("render_frame: the camera has no image_size")
    pinhole_map = None
    canvas_cam = camera
    if camera.has_distortion:
        canvas_cam, pinhole_map = pinhole_canvas(camera)
    target = Target(_background(canvas_cam.image_size, arena.background_bgr),
                    np.full(canvas_cam.image_size[::-1], 255, np.uint8), canvas_cam)
    draw_floor(target, arena.floor)
    draw_thin_lines(target, arena.floor, arena.court)
    draw_surroundings(target, arena)
    draw_scene_objects(target, arena, players)
    image, mask = target.image, target.mask
    if pinhole_map is not None:
        image, mask = distort(image, mask, pinhole_map)
    image, blur = apply_photometry(image, rng, appearance)
    if appearance.score_bar and (appearance.harsh or rng.uniform() < 0.4):
        draw_score_bar(image, mask, rng, arena.team_bgr)
    if appearance.harsh:
        draw_broadcast_graphics(image, mask, rng)
    if appearance.jpeg and (appearance.harsh or rng.uniform() < 0.6):
        image = jpeg(image, rng, appearance.harsh)
    return RenderResult(image, camera, mask > 0,
                        {"blur_px": blur, "line_bgr": arena.floor.line_bgr,
                         "line_width_cm": arena.floor.line_width_cm})


class SyntheticRenderer:
    """Frames as a pure function of (seed, epoch, index): pose, arena, players, photometry.

    Frame ``index`` is camera ``index % 2`` of instant ``index // 2``; both cameras of an
    instant see the same arena and players. Arenas are cached: with ``arena_pool`` None,
    consecutive blocks of ``frames_per_arena`` frames share one (fast for sequential
    rendering); with ``arena_pool = n`` every instant picks one of ``n`` arenas per epoch
    (fast under shuffled access, e.g. training). With ``poses`` None the built-in
    :class:`PoseSampler` is used, with lens distortion as ``appearance`` says; a given
    sampler or pool brings its own lens settings (``PoseConfig.lens_probability``).
    """

    def __init__(self, seed: int = 0, size: tuple[int, int] = CHALLENGE_SIZE,
                 poses: PosePool | PoseSampler | None = None,
                 appearance: AppearanceConfig = AppearanceConfig(),
                 frames_per_arena: int = 32, arena_pool: int | None = None,
                 cache_size: int = 8, court: CourtSpec = FIBA):
        self.seed, self.size, self.appearance, self.court = int(seed), tuple(size), appearance, court
        lens = appearance.lens_distortion_probability if appearance.lens_distortion else 0.0
        config = PoseConfig(lens_probability=lens, k1_range=appearance.k1_range)
        self.poses = poses if poses is not None else PoseSampler(seed, size, config, court=court)
        self.frames_per_arena = max(2, int(frames_per_arena) // 2 * 2)
        self.arena_pool = arena_pool
        self._cache: OrderedDict = OrderedDict()
        self._cache_size = max(1, int(cache_size))

    def arena_key(self, instant: int, epoch: int = 0) -> tuple[int, int]:
        if self.arena_pool:
            pick = stream_rng(self.seed, "arena-pick", epoch, instant).integers(self.arena_pool)
            return epoch, int(pick)
        return epoch, instant // (self.frames_per_arena // 2)

    def arena(self, key: tuple[int, int]) -> Arena:
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        arena = build_arena(stream_rng(self.seed, "arena", *key), self.appearance, self.court)
        self._cache[key] = arena
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return arena

    def players(self, arena: Arena, instant: int, epoch: int = 0) -> list:
        """The players (and ball) of ``instant``, shared by its two cameras."""
        if not self.appearance.players:
            return []
        rng = stream_rng(self.seed, "players", epoch, instant)
        return sample_players(rng, arena, self.appearance.max_players)

    def view(self, index: int, epoch: int = 0) -> View:
        return self.poses.view(index, epoch)

    def render_camera(self, camera: Camera, index: int, epoch: int = 0,
                      stream: str = "photo") -> RenderResult:
        """Render frame ``index``'s scene through any ``camera`` (e.g. its raw camera)."""
        instant = int(index) // 2
        arena = self.arena(self.arena_key(instant, epoch))
        players = self.players(arena, instant, epoch)
        rng = stream_rng(self.seed, stream, epoch, index)
        return render_frame(camera, arena, players, rng, self.appearance)

    def frame(self, index: int, epoch: int = 0) -> RenderResult:
        view = self.view(index, epoch)
        result = self.render_camera(view.camera, index, epoch)
        result.info["view"] = view
        return result
