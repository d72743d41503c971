"""Global search of the likelihood: score a dictionary of cameras, climb from the best few.

:func:`search_homographies` is a hypothesis generator like RANSAC voting: every frame it
scores every dictionary camera (:mod:`.dictionary`, one vectorised lookup per network), keeps
the best ``SearchConfig.starts`` that are distinct (their floor footprints differ by more than
``distinct_cm`` in the official metric's terms), moves each to the best of its neighbours
(the floor shifted by up to 3 m, zoomed by ±15 %: the dictionary is sparse where views are
tight) and maximises the score locally from each (:func:`.climb.climb`, Levenberg–Marquardt on
the 8 free entries of the floor homography), first over the maps blurred by
``climb_sigmas_hm`` (a wider basin: a dictionary camera is seldom within a disk of the truth),
then over the maps themselves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..court import KeypointGrid
from ..errors import check_config
from ..metric import pairwise_errors_cm
from .climb import climb
from .dictionary import CameraDictionary, load_dictionary, normalised_from_image
from .likelihood import KEYPOINT_FLOOR, LikelihoodMaps, heatmap_from_image, project_floor


@dataclass(frozen=True)
class SearchConfig:
    """Settings of the global search.

    Attributes:
        enabled: run the search (``--no-search``: the voting hypotheses alone).
        starts: distinct dictionary cameras maximised locally.
        shortlist: best-scoring dictionary entries the distinct starts are taken from.
        prefilter: entries a first look (every ``PREFILTER_EVERY``-th keypoint) keeps
            for the scan; 0 scans the whole dictionary.
        distinct_cm: two starts are distinct when the official metric between them (at
            960×540) exceeds this.
        scan_sigma_hm: blur (heatmap cells) of the soft maps the dictionary is scanned with.
        climb_sigmas_hm: the soft maps' blurs of the first climbs, widest first, before
            the climb on the likelihood itself.
        max_evaluations: residual evaluations per climb stage.
        neighbour_shifts_cm, neighbour_zooms: before its climbs, each start is replaced
            by the best, on the scan's soft maps, of itself and its neighbours: its floor
            shifted by every pair of these offsets along the court's axes and zoomed by
            each factor about the image centre (empty: no neighbours). The dictionary
            is sparse where views are tight, and a climb's basin is a few cells wide.
        start_share: a start must score at least this share of the best known hypothesis
            on the scan's soft maps (:func:`search_homographies`).
        switch_ratio, line_weight: the chooser's rule (:mod:`.choose`): another hypothesis
            replaces voting's when its likelihood is at least ``switch_ratio`` × voting's
            and its likelihood + ``line_weight`` × line alignment is the highest.
        keep_within_cm: voting's choice, when refined against the painted lines, also
            stands when the best hypothesis is within this (official metric) of it: near
            the optimum the likelihood is flat and the lines fit finer.
        refine_guard: a refinement of a switched-to hypothesis is dropped when it lowers
            the likelihood by more than this share of it.
        margin_scale: the confidence is multiplied by ``m / (m + margin_scale)``, m the
            likelihood margin to the best distant hypothesis.
    """

    enabled: bool = True
    starts: int = 2
    shortlist: int = 64
    prefilter: int = 1024
    distinct_cm: float = 50.0
    scan_sigma_hm: float = 4.0
    climb_sigmas_hm: tuple[float, ...] = (2.0,)
    max_evaluations: int = 15
    neighbour_shifts_cm: tuple[float, ...] = (150.0, 300.0)
    neighbour_zooms: tuple[float, ...] = (0.85, 1.0, 1.18)
    start_share: float = 0.5
    switch_ratio: float = 1.0
    line_weight: float = 0.0
    keep_within_cm: float = 10.0
    refine_guard: float = 0.25
    margin_scale: float = 100.0

    def __post_init__(self):
        check_config([
            (self.switch_ratio >= 1, f"switch_ratio must be ≥ 1, got {self.switch_ratio}"),
            (self.line_weight >= 0, "line_weight must be ≥ 0"),
            (self.keep_within_cm >= 0, "keep_within_cm must be ≥ 0"),
            (self.margin_scale > 0, "margin_scale must be positive"),
            (self.starts >= 1, f"starts must be ≥ 1, got {self.starts}"),
            (self.shortlist >= self.starts, "shortlist must be ≥ starts"),
            (self.prefilter == 0 or self.prefilter >= self.shortlist,
             "prefilter must be 0 or ≥ shortlist"),
            (self.scan_sigma_hm > 0, "scan_sigma_hm must be positive"),
            (all(s > 0 for s in self.climb_sigmas_hm), "climb_sigmas_hm must be positive"),
            (self.max_evaluations >= 1, "max_evaluations must be ≥ 1"),
            (all(z > 0 for z in self.neighbour_zooms), "neighbour_zooms must be positive"),
        ], "search config")


SCAN_EVERY = 2  # the scan reads every other grid keypoint: a coarse look, half the cost
# a first look reads every sixth, and only its best SearchConfig.prefilter entries are read
PREFILTER_EVERY = 6
_PREPARED: dict = {}


def prepared_for(grid: KeypointGrid, maps: LikelihoodMaps) -> "PreparedDictionary":
    """The default dictionary of ``grid``'s court laid out for ``maps``' heatmap size
    (loaded or built once per process; :func:`.dictionary.load_dictionary`)."""
    key = (grid.court.name, grid.rows, grid.cols, maps.input_size, maps.stride)
    if key not in _PREPARED:
        _PREPARED[key] = PreparedDictionary(load_dictionary(grid), maps)
    return _PREPARED[key]


class PreparedDictionary:
    """A dictionary's lookups laid out for one network's heatmaps (built once per
    process): (G / ``every``, N) float32 cell coordinates of every ``every``-th grid
    keypoint, stacked for :meth:`LikelihoodMaps.sum_lookups`."""

    def __init__(self, dictionary: CameraDictionary, maps_like: LikelihoodMaps,
                 every: int = SCAN_EVERY):
        self.dictionary = dictionary
        self.shape_hm = maps_like.shape_hm
        self.keypoints = keypoints = np.arange(0, dictionary.points.shape[1], every)
        all_cells = dictionary.cells(maps_like.input_size, maps_like.stride)
        cells = all_cells[:, keypoints]
        self.xs, self.ys = maps_like.lookup_coordinates(cells[..., 0].T, cells[..., 1].T,
                                                        keypoints)
        first = np.arange(0, dictionary.points.shape[1], PREFILTER_EVERY)
        cells = all_cells[:, first]
        self.first_xs, self.first_ys = maps_like.lookup_coordinates(
            cells[..., 0].T, cells[..., 1].T, first)

    def scores_of(self, maps: LikelihoodMaps, H_court_to_image, grid: KeypointGrid, image_size
                  ) -> np.ndarray:
        """(n,) other homographies (court → image px) scored as the scan scores the
        dictionary: on the same keypoints."""
        A = heatmap_from_image(image_size, maps.input_size, maps.stride)
        points = project_floor(A @ np.asarray(H_court_to_image, float),
                               grid.grid_points_cm[self.keypoints])
        return maps.score_points(points, self.keypoints, keypoint_floor=-np.inf)

    def scores(self, maps: LikelihoodMaps, index: np.ndarray | None = None) -> np.ndarray:
        """(N,) the score of every dictionary camera under ``maps`` (of those of ``index``)."""
        if maps.shape_hm != self.shape_hm:
            raise ValueError("maps of another heatmap size than the prepared dictionary")
        if index is None:
            return maps.sum_lookups(self.xs, self.ys)
        return maps.sum_lookups(self.xs, self.ys, columns=index)

    def first_look(self, maps: LikelihoodMaps) -> np.ndarray:
        """(N,) :meth:`scores` on every ``PREFILTER_EVERY``-th keypoint: what picks the
        entries :meth:`scores` reads."""
        if maps.shape_hm != self.shape_hm:
            raise ValueError("maps of another heatmap size than the prepared dictionary")
        return maps.sum_lookups(self.first_xs, self.first_ys)


def search_homographies(experts: list[LikelihoodMaps], grid: KeypointGrid, image_size,
                        config: SearchConfig = SearchConfig(), known=()) -> list[np.ndarray]:
    """The search's hypotheses: (3, 3) court → image-pixel homographies (``H[2, 2] = 1``),
    best start first; the dictionary is :func:`prepared_for` each expert's scan maps.

    ``known``: homographies other generators already propose (court → image px). A start
    must be distinct from them too, and score at least ``config.start_share`` of the best
    of them on the scan's soft maps: on a frame voting read right no dictionary camera comes
    near, and the search costs its scan alone."""
    coarse = [e.soft(config.scan_sigma_hm) for e in experts]
    prepared = [prepared_for(grid, c) for c in coarse]
    dictionary = prepared[0].dictionary
    n = len(dictionary)
    index = np.arange(n)
    if 0 < config.prefilter < n:
        first = sum(p.first_look(e) for p, e in zip(prepared, coarse))
        index = np.sort(np.argpartition(-first, config.prefilter)[:config.prefilter])
    total = np.full(n, -np.inf)
    total[index] = sum(p.scores(e, index) for p, e in zip(prepared, coarse))
    norm = normalised_from_image(image_size)
    known_nu = [norm @ np.asarray(H, float) for H in known]
    bar = -np.inf
    if known_nu:
        known_scores = sum(p.scores_of(e, np.stack(known), grid, image_size)
                           for p, e in zip(prepared, coarse))
        bar = config.start_share * float(np.max(known_scores))
    order = np.argsort(-total)[: config.shortlist]
    order = order[total[order] >= bar]
    starts = _distinct(dictionary, order, known_nu, config)
    out = []
    for index in starts:
        H_nu = dictionary.homographies[index].astype(np.float64)
        if config.neighbour_shifts_cm:
            H_nu = _best_neighbour(H_nu, prepared, coarse, grid, image_size, config)
        for sigma in config.climb_sigmas_hm:
            H_nu = climb(H_nu, [e.soft(sigma) for e in experts], grid, config.max_evaluations)
        H_nu = climb(H_nu, experts, grid, config.max_evaluations, KEYPOINT_FLOOR)
        H = np.linalg.solve(norm, H_nu)
        out.append(H / H[2, 2])
    return out


def _best_neighbour(H_nu: np.ndarray, prepared: list, coarse: list, grid: KeypointGrid,
                    image_size, config: SearchConfig) -> np.ndarray:
    """The best on the scan's maps of ``H_nu`` (court → normalised image) and its neighbours
    (:attr:`SearchConfig.neighbour_shifts_cm`, :attr:`SearchConfig.neighbour_zooms`)."""
    shifts = np.unique(np.r_[0.0, config.neighbour_shifts_cm, -np.asarray(
        config.neighbour_shifts_cm, float)])
    zooms = np.unique(np.r_[1.0, config.neighbour_zooms])
    dx, dy, z = (a.ravel() for a in np.meshgrid(shifts, shifts, zooms, indexing="ij"))
    T = np.tile(np.eye(3), (len(dx), 1, 1))  # court shift: X → X + d
    T[:, 0, 2], T[:, 1, 2] = dx, dy
    S = T.copy()  # zoom about the normalised image's centre (0.5, 0.5)
    S[:, 0, 0] = S[:, 1, 1] = z
    S[:, 0, 2] = S[:, 1, 2] = 0.5 * (1.0 - z)
    candidates = S @ H_nu @ T
    H_px = np.linalg.solve(normalised_from_image(image_size), candidates)
    scores = sum(p.scores_of(e, H_px, grid, image_size) for p, e in zip(prepared, coarse))
    best = candidates[int(np.argmax(scores))]
    return best / best[2, 2]


def _distinct(dictionary: CameraDictionary, order: np.ndarray, known_nu: list, config: SearchConfig
              ) -> list[int]:
    """The first ``config.starts`` of ``order`` that differ pairwise, and from every
    ``known_nu`` (court → normalised image), by ``distinct_cm``."""
    if len(order) == 0:
        return []
    to_960 = np.linalg.inv(normalised_from_image((960, 540)))
    H = dictionary.homographies_px((960, 540), order)
    if known_nu:
        H = np.concatenate([to_960 @ np.stack(known_nu), H])
    P = np.concatenate([H[:, :, :2], np.zeros((len(H), 3, 1)), H[:, :, 2:]], axis=2)
    far = pairwise_errors_cm(P, 960, 540) > config.distinct_cm
    n_known = len(known_nu)
    kept: list[int] = list(range(n_known))
    picked: list[int] = []
    for i in range(n_known, len(H)):
        if all(far[i, j] for j in kept):
            kept.append(i)
            picked.append(int(order[i - n_known]))
            if len(picked) == config.starts:
                break
    return picked
