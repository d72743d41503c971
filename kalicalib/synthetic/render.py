"""The frame renderer: floor texture warp, 3-D surroundings, lens, photometry.

Frames are rendered straight at the view size with the view camera (``K' = A K``), not
cut from a raw frame. The floor is one ``cv2.warpPerspective`` of a cached texture through
``camera.floor_homography @ court_from_texture``; the region above the horizon is never
touched by it because the floor quad is clipped to the near plane before projection.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..camera import Camera
from ..court import FIBA, CourtSpec
from ..errors import DegenerateGeometryError
from ..views import px_per_m_at
from .appearance import AppearanceConfig
from .drawing import Target, warp_plane
from .floor import FloorTexture
from .lens import distort, distortion_map, pinhole_canvas
from .photometry import apply_photometry, draw_score_bar, jpeg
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
    column = (t * np.asarray(bgr, np.float32)).astype(np.uint8)
    return np.ascontiguousarray(np.broadcast_to(column[:, None, :], (h, w, 3)))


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


def render_frame(camera: Camera, arena: Arena, players: list, rng: np.random.Generator,
                 appearance: AppearanceConfig) -> RenderResult:
    """Render one frame of ``arena`` seen by ``camera`` (image_size required).

    ``rng`` drives the per-frame photometry only; the scene is fixed by ``arena``/``players``.
    """
    if camera.image_size is None:
        raise DegenerateGeometryError("render_frame: the camera has no image_size")
    maps = None
    canvas_cam = camera
    if camera.has_distortion:
        mx, my = distortion_map(camera)
        canvas_cam, mx, my = pinhole_canvas(camera, mx, my)
        maps = (mx, my)
    target = Target(_background(canvas_cam.image_size, arena.background_bgr),
                    np.full(canvas_cam.image_size[::-1], 255, np.uint8), canvas_cam)
    draw_floor(target, arena.floor)
    draw_surroundings(target, arena)
    draw_scene_objects(target, arena, players)
    image, mask = target.image, target.mask
    if maps is not None:
        image, mask = distort(image, mask, *maps)
    image, blur = apply_photometry(image, rng, appearance)
    if appearance.score_bar and rng.uniform() < 0.4:
        draw_score_bar(image, mask, rng, arena.team_bgr)
    if appearance.jpeg and rng.uniform() < 0.6:
        image = jpeg(image, rng)
    return RenderResult(image, camera, mask > 0,
                        {"blur_px": blur, "line_bgr": arena.floor.line_bgr})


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

    def __init__(self, seed: int = 0, size: tuple[int, int] = (960, 540),
                 poses: PosePool | PoseSampler | None = None,
                 appearance: AppearanceConfig = AppearanceConfig(),
                 frames_per_arena: int = 32, arena_pool: int | None = None,
                 cache_size: int = 8, court: CourtSpec = FIBA):
        self.seed, self.size, self.appearance, self.court = int(seed), tuple(size), appearance, court
        lens = appearance.lens_distortion_probability if appearance.lens_distortion else 0.0
        config = PoseConfig(lens_probability=lens, k1_range=appearance.k1_range)
        self.poses = poses if poses is not None else PoseSampler(seed, size, config)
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
