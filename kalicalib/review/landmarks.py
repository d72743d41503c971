"""Named floor points of a court that a person can find in a frame: corners, where lines
meet, the ends of the free-throw lines. All on the floor (z = 0), in court cm."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..court import FIBA, CourtSpec


@lru_cache(maxsize=8)
def court_landmarks(court: CourtSpec = FIBA) -> tuple[tuple[str, float, float], ...]:
    """``(name, x_cm, y_cm)`` of every landmark, left half then right half then the centre.

    "far" is the sideline at y = 0 (away from the main cameras), "near" the one at y = width;
    "left" the baseline at x = 0.
    """
    L, W = court.length_cm, court.width_cm
    mid, half_key = W / 2, court.key_width_cm / 2
    side = court.three_point_side_cm
    meet_y = mid - side  # the arc meets its straight lines this far from the middle
    meet_x = court.basket_from_baseline_cm + np.sqrt(max(
        court.three_point_radius_cm ** 2 - meet_y ** 2, 0.0))
    half = [
        ("far corner", 0.0, 0.0),
        ("near corner", 0.0, W),
        ("baseline × far three-point line", 0.0, side),
        ("baseline × near three-point line", 0.0, W - side),
        ("baseline × far lane line", 0.0, mid - half_key),
        ("baseline × near lane line", 0.0, mid + half_key),
        ("free-throw line, far end", court.key_length_cm, mid - half_key),
        ("free-throw line, near end", court.key_length_cm, mid + half_key),
        ("free-throw circle, far point", court.key_length_cm,
         mid - court.free_throw_circle_radius_cm),
        ("free-throw circle, near point", court.key_length_cm,
         mid + court.free_throw_circle_radius_cm),
        ("free-throw circle, top", court.key_length_cm + court.free_throw_circle_radius_cm,
         mid),
        ("three-point arc, top", court.basket_from_baseline_cm + court.three_point_radius_cm,
         mid),
        ("three-point arc × far straight line", float(meet_x), side),
        ("three-point arc × near straight line", float(meet_x), W - side),
    ]
    out = []
    for name, x, y in half:
        out.append((f"left {name}", float(x), float(y)))
    for name, x, y in half:
        out.append((f"right {name}", float(L - x), float(y)))
    out += [("centre line × far sideline", L / 2, 0.0),
            ("centre line × near sideline", L / 2, W),
            ("centre circle, far point", L / 2, mid - court.centre_circle_radius_cm),
            ("centre circle, near point", L / 2, mid + court.centre_circle_radius_cm),
            ("centre circle, left point", L / 2 - court.centre_circle_radius_cm, mid),
            ("centre circle, right point", L / 2 + court.centre_circle_radius_cm, mid)]
    kept: list[tuple[str, float, float]] = []
    for name, x, y in out:  # NCAA's free-throw circle meets its lane's ends: listed once
        if all(abs(x - a) + abs(y - b) > 1.0 for _, a, b in kept):
            kept.append((name, float(x), float(y)))
    return tuple(kept)
