"""The 3-D scene around the floor: advertising boards, stands with crowd, backboards, players.

An :class:`Arena` (floor texture, boards, stands, colours) is reused by many frames; the
:class:`Players` of an instant are shared by its two cameras. World cm, +z down.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..court import FIBA, CourtSpec, backboards_cm, rims_cm
from .appearance import AppearanceConfig, jitter, random_colour
from .drawing import (Target, blend_plane, draw_polyline, draw_polylines, fill_polygon,
                      fill_polygons, warp_plane)
from .floor import FloorTexture, build_floor
from .textures import SKINS_BGR, board_texture, crowd_texture, led_board_texture


@dataclass
class Arena:
    """Everything of an arena that does not change between frames."""

    floor: FloorTexture
    board_texture: np.ndarray | None
    crowd_texture: np.ndarray | None
    board_far_cm: float  # boards stand this far outside the far sideline
    board_end_cm: float  # ... and outside the baselines
    board_height_cm: float
    stand_gap_cm: float
    stand_slope_deg: float
    stand_depth_cm: float
    wall_bgr: tuple
    background_bgr: tuple
    team_bgr: tuple
    backboards: bool
    support_bgr: tuple
    court: CourtSpec = field(default=FIBA)
    gloss: float = 0.0  # opacity of the boards' reflection in the floor


def build_arena(rng: np.random.Generator, appearance: AppearanceConfig,
                court: CourtSpec = FIBA) -> Arena:
    """A random arena: floor, boards, stands, team colours."""
    floor = build_floor(rng, appearance, court)
    kit = dict(saturation=(0.9, 1.0), value=(0.95, 1.0)) if appearance.holdout else dict(
        value=(0.4, 1.0))
    team = (random_colour(rng, **kit), random_colour(rng, **kit))
    if rng.uniform() < 0.5 and not appearance.holdout:
        team = ((235, 235, 235), team[1])
    boards = led_board_texture if appearance.holdout else board_texture
    return Arena(
        floor=floor,
        board_texture=boards(rng) if appearance.boards else None,
        crowd_texture=(crowd_texture(rng, team, dark=appearance.holdout)
                       if appearance.stands else None),
        board_far_cm=rng.uniform(150, 350),
        board_end_cm=rng.uniform(200, 450),
        board_height_cm=rng.uniform(80, 100),
        stand_gap_cm=rng.uniform(100, 300),
        stand_slope_deg=rng.uniform(25, 38),
        stand_depth_cm=rng.uniform(1200, 2500),
        wall_bgr=jitter((45, 40, 40), rng, 25),
        background_bgr=jitter((30, 30, 35), rng, 20),
        team_bgr=team,
        backboards=appearance.backboards,
        support_bgr=jitter((rng.choice([30, 200]),) * 3, rng, 25),
        court=court,
        gloss=float(rng.uniform(0.1, 0.3)) if rng.uniform() < 0.6 else 0.0,
    )


# ---------------------------------------------------------------- surroundings
def draw_surroundings(target: Target, arena: Arena) -> None:
    """Stands (far, left, right) then boards, back to front."""
    L, W = arena.court.length_cm, arena.court.width_cm
    yb, xb = -arena.board_far_cm, arena.board_end_cm
    h = arena.board_height_cm
    if arena.crowd_texture is not None:
        slope = np.deg2rad(arena.stand_slope_deg)
        d = arena.stand_depth_cm
        gap = arena.stand_gap_cm
        run, rise = d * np.cos(slope), d * np.sin(slope)
        y0, xl, xr = yb - gap, -xb - gap, L + xb + gap
        tex = arena.crowd_texture
        # far stand over the whole far side, end stands from the far stand to the near side
        warp_plane(target, tex, [xl - run, y0, -h], [xr - xl + 2 * run, 0, 0],
                   [0, -run, -rise])
        for x_edge, sign in ((xl, -1), (xr, 1)):
            warp_plane(target, tex, [x_edge, y0, -h], [0, W + 2500, 0], [sign * run, 0, -rise])
        top = -h - rise
        wall = np.array([[xl - run, y0 - run, top], [xr + run, y0 - run, top],
                         [xr + run, y0 - run, top - 2500], [xl - run, y0 - run, top - 2500]])
        fill_polygon(target, wall, arena.wall_bgr)
        # the front faces of the stands under the first row
        for face in (np.array([[xl, y0, 0], [xr, y0, 0], [xr, y0, -h], [xl, y0, -h]]),
                     np.array([[xl, y0, 0], [xl, W + 2500, 0], [xl, W + 2500, -h], [xl, y0, -h]]),
                     np.array([[xr, y0, 0], [xr, W + 2500, 0], [xr, W + 2500, -h], [xr, y0, -h]])):
            fill_polygon(target, face, arena.wall_bgr)
    if arena.board_texture is not None:
        tex = arena.board_texture
        warp_plane(target, tex, [-xb, yb, -h], [L + 2 * xb, 0, 0], [0, 0, h])
        # end boards read left to right from inside the court
        warp_plane(target, tex[:, :700], [-xb, W + 300, -h], [0, yb - W - 300, 0], [0, 0, h])
        warp_plane(target, tex[:, 700:1400], [L + xb, yb, -h], [0, W + 300 - yb, 0], [0, 0, h])
        if arena.gloss > 0:  # mirror images below the floor plane (z → −z)
            blend_plane(target, tex, [-xb, yb, h], [L + 2 * xb, 0, 0], [0, 0, -h], arena.gloss)
            blend_plane(target, tex[:, :700], [-xb, W + 300, h], [0, yb - W - 300, 0],
                        [0, 0, -h], arena.gloss)
            blend_plane(target, tex[:, 700:1400], [L + xb, yb, h], [0, W + 300 - yb, 0],
                        [0, 0, -h], arena.gloss)


# ---------------------------------------------------------------- players
@dataclass
class Player:
    foot_cm: np.ndarray  # (2,) floor position
    height_cm: float
    jersey_bgr: tuple
    skin_bgr: tuple
    shoe_bgr: tuple
    stride_cm: float  # feet apart
    arm_spread: float
    hair_bgr: tuple = (20, 20, 25)
    number: int = 0

    @property
    def anchor_cm(self) -> np.ndarray:
        """The 3-D point whose depth orders drawing (the hips)."""
        return np.array([self.foot_cm[0], self.foot_cm[1], -100.0])

    def draw(self, target: Target) -> None:
        draw_player(target, self)


@dataclass
class Ball:
    centre_cm: np.ndarray  # (3,) world point, z < 0 above the floor
    radius_cm: float = 12.0
    colour_bgr: tuple = (30, 110, 210)

    @property
    def anchor_cm(self) -> np.ndarray:
        return self.centre_cm

    def draw(self, target: Target) -> None:
        t = np.linspace(0, 2 * np.pi, 64, endpoint=False)  # round to a fraction of a pixel
        cam = target.camera
        right, down = cam.R[0], cam.R[1]  # a disc facing the camera
        ring = self.centre_cm + self.radius_cm * (np.cos(t)[:, None] * right
                                                  + np.sin(t)[:, None] * down)
        fill_polygon(target, ring, self.colour_bgr)


def sample_players(rng: np.random.Generator, arena: Arena, max_players: int
                   ) -> list[Player | Ball]:
    """0–``max_players`` players crowded around one half of the court, and often a ball."""
    L, W = arena.court.length_cm, arena.court.width_cm
    n = int(rng.integers(0, max_players + 1))
    centre_x = rng.uniform(0.15, 0.85) * L
    items: list[Player | Ball] = []
    for i in range(n):
        x = float(np.clip(rng.normal(centre_x, 500), -100, L + 100))
        y = float(rng.uniform(-80, W + 80))
        referee = i == n - 1 and n > 4
        jersey = (60, 60, 60) if referee else arena.team_bgr[i % 2]
        items.append(Player(np.array([x, y]), rng.uniform(180, 215), jitter(jersey, rng, 12),
                            SKINS_BGR[rng.integers(len(SKINS_BGR))],
                            jitter((25, 25, 25) if rng.uniform() < 0.6 else (230, 230, 230), rng),
                            rng.uniform(10, 45), rng.uniform(0, 1),
                            jitter((20, 20, 25), rng, 15), int(rng.integers(0, 100))))
    if n and rng.uniform() < 0.7:
        holder = items[int(rng.integers(n))]
        offset = rng.normal(0, 40, 2)
        items.append(Ball(np.array([holder.foot_cm[0] + offset[0], holder.foot_cm[1] + offset[1],
                                    -rng.uniform(15, 260)])))
    return items


def _quad(a, b, half_a, half_b, side) -> np.ndarray:
    """A vertical-ish quad between 3-D points a (top) and b (bottom) of given half widths."""
    return np.array([a - side * half_a, a + side * half_a, b + side * half_b, b - side * half_b])


def draw_player(target: Target, p: Player) -> None:
    """A standing figure in the plane facing the camera; shadow first, then body parts."""
    C = target.camera.C
    to_cam = np.array([C[0] - p.foot_cm[0], C[1] - p.foot_cm[1], 0.0])
    to_cam /= np.linalg.norm(to_cam) + 1e-9
    side = np.array([-to_cam[1], to_cam[0], 0.0])
    s = p.height_cm / 200.0
    base = np.array([p.foot_cm[0], p.foot_cm[1], 0.0])
    up = np.array([0, 0, -1.0]) * s
    if not _maybe_visible(target, np.array([base - 80 * side, base + 80 * side + 200 * up])):
        return

    t = np.linspace(0, 2 * np.pi, 16)
    shadow = base + np.stack([45 * s * np.cos(t), 25 * s * np.sin(t) + 10, 0 * t], 1)
    fill_polygon(target, shadow, (10, 10, 10), alpha=0.35, occludes=False)

    hip = base + 100 * up
    polys, colours = [], []

    def add(poly, colour):
        polys.append(poly)
        colours.append(colour)

    for k in (-1, 1):
        foot = base + side * k * p.stride_cm / 2
        knee = base + 50 * up + side * k * p.stride_cm / 4
        add(_quad(hip + side * k * 10 * s, knee, 9 * s, 7 * s, side), p.skin_bgr)
        add(_quad(knee, foot, 7 * s, 6 * s, side), p.skin_bgr)
        add(_quad(foot + 6 * up, foot, 8 * s, 9 * s, side), p.shoe_bgr)
    add(_quad(hip + 5 * up, hip - 28 * up, 22 * s, 24 * s, side), p.jersey_bgr)
    shoulder = base + 152 * up
    add(_quad(shoulder, hip, 23 * s, 20 * s, side), p.jersey_bgr)
    for k in (-1, 1):
        top = shoulder + side * k * 21 * s
        hand = base + 88 * up + side * k * (25 + 25 * p.arm_spread) * s
        add(_quad(top, hand, 6 * s, 5 * s, side), p.skin_bgr)
    add(_quad(shoulder + 10 * up, shoulder, 5 * s, 5 * s, side), p.skin_bgr)
    head_c = base + 173 * up
    add(head_c + np.stack([11 * s * np.cos(t), 0 * t, 13 * s * np.sin(t)], 1) @ np.stack(
        [side, [0, 1.0, 0], [0, 0, 1.0]]), p.skin_bgr)
    top = np.linspace(0, np.pi, 9)  # the upper half of the head outline
    hair = head_c + np.stack([12 * s * np.cos(top), 0 * top, -14 * s * np.sin(top)], 1) @ np.stack(
        [side, [0, 1.0, 0], [0, 0, 1.0]])
    add(hair, p.hair_bgr)
    fill_polygons(target, polys, colours)
    _jersey_number(target, p, (shoulder + hip) / 2, shoulder, hip)


def _pinhole(target: Target, points_cm: np.ndarray) -> np.ndarray | None:
    """(N, 2) pinhole pixels of world points, or None if any is behind the camera."""
    cam = points_cm @ target.camera.R.T + target.camera.T
    if np.any(cam[:, 2] < 10.0):
        return None
    uv = cam @ target.camera.K.T
    return uv[:, :2] / uv[:, 2:3]


def _maybe_visible(target: Target, box_cm: np.ndarray) -> bool:
    """Whether the screen rectangle spanned by two 3-D corners can touch the image."""
    px = _pinhole(target, box_cm)
    if px is None:
        return True  # partly behind the camera: let the clipped drawing decide
    w, h = target.size
    lo, hi = px.min(axis=0), px.max(axis=0)
    return bool(hi[0] >= 0 and hi[1] >= 0 and lo[0] < w and lo[1] < h)


def _jersey_number(target: Target, p: Player, centre, top, bottom) -> None:
    """The player's number on the torso, where the torso is tall enough to read it."""
    pts = _pinhole(target, np.array([centre, top, bottom]))
    if pts is None:
        return
    height = float(np.linalg.norm(pts[1] - pts[2]))
    if height < 14:
        return
    scale = height / 60.0
    text = str(p.number)
    thick = max(1, int(round(scale * 2)))
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_DUPLEX, scale, thick)
    ink = (20, 20, 20) if sum(p.jersey_bgr) > 400 else (240, 240, 240)
    org = (int(round(pts[0, 0] - tw / 2)), int(round(pts[0, 1] + th / 2)))
    cv2.putText(target.image, text, org, cv2.FONT_HERSHEY_DUPLEX, scale, ink, thick, cv2.LINE_AA)


def fill_box(target: Target, lo_cm, hi_cm, colour) -> None:
    """An axis-aligned box (world corners ``lo`` < ``hi``), faces far to near, shaded."""
    lo, hi = np.asarray(lo_cm, float), np.asarray(hi_cm, float)
    faces = []
    for axis in range(3):
        for value, sign in ((lo[axis], -1), (hi[axis], 1)):
            if axis == 2 and sign == 1:
                continue  # the bottom lies on the floor
            a, b = [k for k in range(3) if k != axis]
            quad = np.zeros((4, 3))
            quad[:, axis] = value
            quad[:, a] = [lo[a], hi[a], hi[a], lo[a]]
            quad[:, b] = [lo[b], lo[b], hi[b], hi[b]]
            shade = 1.15 if axis == 2 else (0.8 if axis == 0 else 1.0)
            faces.append((quad, tuple(int(min(255, c * shade)) for c in colour)))
    cam = target.camera
    faces.sort(key=lambda f: -float(cam.R[2] @ f[0].mean(axis=0) + cam.T[2]))
    for quad, shaded in faces:
        fill_polygon(target, quad, shaded)


def draw_backboard(target: Target, arena: Arena, left: bool) -> None:
    """Support, glass board with frame and target box, rim and net."""
    court = arena.court
    name = "left" if left else "right"
    board = backboards_cm(court)[f"backboard_{name}"][:4]
    rim = rims_cm(court)[f"rim_{name}"]
    x_board = board[0, 0]
    back = -1 if left else 1
    y = court.width_cm / 2
    pole_x = (-130.0 if left else court.length_cm + 130.0)
    # the stanchion: padded base, pole, arm to the board
    xs = sorted((pole_x - 40 * back, pole_x + 30 * back))
    fill_box(target, [xs[0], y - 45, -90], [xs[1], y + 45, 0], arena.support_bgr)
    draw_polyline(target, np.array([[pole_x, y, -100], [pole_x, y, -330]]),
                  arena.support_bgr, 14)
    draw_polyline(target, np.array([[pole_x, y, -330], [x_board + 10 * back, y, -330]]),
                  arena.support_bgr, 10)
    fill_polygon(target, board, (225, 225, 225), alpha=0.35)
    draw_polyline(target, np.vstack([board, board[:1]]), (240, 240, 240), 5)
    z0 = board[0, 2]
    box = np.array([[x_board, y - 29.5, z0 - 15], [x_board, y + 29.5, z0 - 15],
                    [x_board, y + 29.5, z0 - 60], [x_board, y - 29.5, z0 - 60]])
    draw_polyline(target, np.vstack([box, box[:1]]), (245, 245, 245), 5)
    # net: lines from the ring down to a narrower ring
    centre = rim.mean(axis=0)
    low = centre + (rim - centre) * 0.6 + [0, 0, 40]
    net = [np.array([rim[i], low[i]]) for i in range(0, len(rim) - 1, 4)]
    draw_polylines(target, net + [low], (235, 235, 235), 1.5)
    draw_polyline(target, rim, (30, 90, 230), 2.5, min_px=1)


def draw_scene_objects(target: Target, arena: Arena, players: list) -> None:
    """Backboards, players and the ball, far to near (depth along the optical axis)."""
    items = []
    cam = target.camera
    if arena.backboards:
        for left, x in ((True, 0.0), (False, arena.court.length_cm)):
            items.append((float(cam.R[2] @ np.array([x, arena.court.width_cm / 2, -300]) + cam.T[2]),
                          lambda left=left: draw_backboard(target, arena, left)))
    for item in players:
        depth = float(cam.R[2] @ item.anchor_cm + cam.T[2])
        items.append((depth, lambda item=item: item.draw(target)))
    for _, draw in sorted(items, key=lambda it: -it[0]):
        draw()


def measure_ball(image_white: np.ndarray, image_black: np.ndarray):
    """(centre px, diameter px) of a rendered ball, as a detector would report them.

    From two renders of one scene that differ only in the ball's colour (white, then black;
    ``Ball.colour_bgr``), so every visible ball pixel differs whatever lies behind it: the
    pixels that differ by more than half, less what cv2.fillPoly adds to a disc of that size
    (it covers every pixel its outline touches; measured on a disc drawn the same way).
    None when the ball is hidden.
    """
    diff = np.abs(image_white.astype(int) - image_black.astype(int)).sum(axis=2)
    if (diff > 30).sum() < 12:
        return None
    v, u = np.nonzero(diff > 0.5 * np.median(diff[diff > 30]))
    diameter = 2 * np.sqrt(len(u) / np.pi)
    size = int(diameter) + 20
    disc = np.zeros((size, size), np.uint8)
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    outline = size / 2 + diameter / 2 * np.stack([np.cos(t), np.sin(t)], 1)
    cv2.fillPoly(disc, [np.round(outline * 16).astype(np.int32)], 255, cv2.LINE_AA, 4)
    growth = 2 * np.sqrt((disc > 127).sum() / np.pi) - diameter
    return np.array([u.mean(), v.mean()]), diameter - growth
