"""Solving a shot's cameras from its fused homographies: one centre per shot (from a
person's corrections alone when it has some), per frame rotation and focal length smoothed
(:mod:`.shot`) — offline over the whole shot, online causally (:class:`OnlineShot`)."""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..errors import KalicalibError
from ..homography import homography_to_camera
from .anchor import Keyframe, _to_court_many, extend_chain, frame_grid_px
from .shot import (ConstantVelocityFilter, ShotConfig, _noise, fit_centre, from_parameters,
                   rotation_and_focal, rotations_and_focals, shot_camera, smooth,
                   smooth_homographies, to_parameters)


def frame_camera(H: np.ndarray | None, size) -> Camera | None:
    if H is None:
        return None
    try:
        return homography_to_camera(H, size)
    except KalicalibError:
        return None


def smoothed_homography_cameras(Hs: list, size, chain_ids) -> list[Camera | None]:
    out: list[Camera | None] = [None] * len(Hs)
    for chain in sorted(set(chain_ids)):
        idx = [t for t in range(len(Hs)) if chain_ids[t] == chain and Hs[t] is not None]
        if idx:
            for t, H in zip(idx, smooth_homographies([Hs[t] for t in idx], size)):
                out[t] = frame_camera(H, size)
    return out


def shot_cameras(Hs: list, keys: list[Keyframe], size, config: ShotConfig, chain_ids
                  ) -> list[Camera | None]:
    """Cameras of a shot's fused homographies: one centre, smoothed rotation and focal.
    A shot with a person's correction takes its centre from the corrections alone."""
    given = [k for k in keys if k.corrected and k.network]
    keys = given or keys
    try:
        C = fit_centre([k.H for k in keys], [k.confidence for k in keys], size)
    except KalicalibError:
        return [frame_camera(H, size) for H in Hs]
    out: list[Camera | None] = [None] * len(Hs)
    for chain in sorted(set(chain_ids)):
        idx = [t for t in range(len(Hs)) if chain_ids[t] == chain and Hs[t] is not None]
        if not idx:
            continue
        H_chain = np.stack([Hs[t] for t in idx])
        Rs, fs = rotations_and_focals(H_chain, C, size)
        params = to_parameters(list(Rs), fs, Rs[0])
        Rs_s, fs_s = from_parameters(smooth(params, config), Rs[0])
        cameras = [shot_camera(R, f, C, size) for R, f in zip(Rs_s, fs_s)]
        for t, camera in zip(idx, within_tolerance(cameras, H_chain, size, config)):
            out[t] = camera
    return out


def within_tolerance(cameras: list[Camera], Hs: np.ndarray, size, config: ShotConfig
            ) -> list[Camera | None]:
    """Each camera when it reproduces its frame's fused homography H on the floor within
    ``config.tolerance_cm``; else the frame's own floor-exact camera (the shot's centre does
    not explain this frame, e.g. a lone wrong keyframe of its own chain)."""
    px = frame_grid_px(size, (4, 3))
    a = _to_court_many(np.stack([c.floor_homography for c in cameras]), px)
    b = _to_court_many(Hs, px)
    with np.errstate(invalid="ignore"):
        gap = np.nanmean(np.linalg.norm(a - b, axis=2), axis=1)
    return [c if g <= config.tolerance_cm else frame_camera(H, size)
            for c, g, H in zip(cameras, gap, Hs)]


class OnlineShot:
    """The causal state of the current shot: chain, centre (refitted as keyframes arrive)
    and one forward filter per chain."""

    def __init__(self, config: ShotConfig):
        self.config = config
        self._chains: list = []
        self._n_keys, self.C = 0, None
        self._filter, self._chain_id, self._R_ref = None, None, None

    def chains(self, buffer):
        """The chain transforms of ``buffer``, extended by the frames added since last call."""
        for r in buffer[len(self._chains):]:
            extend_chain(self._chains, r.step)
        return self._chains

    def camera(self, H, keys, size, chain_id) -> Camera | None:
        if H is None:
            return None
        if len(keys) != self._n_keys and self._n_keys < self.config.freeze_after_keyframes:
            try:
                self.C = fit_centre([k.H for k in keys], [k.confidence for k in keys], size)
            except KalicalibError:
                self.C = None
            self._n_keys = len(keys)
        if self.C is None:
            return frame_camera(H, size)
        R, f = rotation_and_focal(H, self.C, size)
        if self._filter is None or chain_id != self._chain_id:
            self._filter = ConstantVelocityFilter(*_noise(self.config))
            self._chain_id, self._R_ref = chain_id, R
        params = self._filter.update(to_parameters([R], [f], self._R_ref)[0])
        Rs, fs = from_parameters(params[None], self._R_ref)
        return within_tolerance([shot_camera(Rs[0], fs[0], self.C, size)], H[None], size, self.config)[0]
