"""Image → :class:`Registration`: preprocess → network(s) → post-processing.

``Registrar.from_checkpoint()`` loads the bundled model (or ``.pt`` / ``.onnx`` files; with
several, the others are *experts* whose likelihoods are pooled with the first network's,
:mod:`.choose`). ``register`` / ``register_batch`` take BGR images of any size and record
each stage's time in ``Registration.timings_ms``. An unsure registration
(``second_opinion_below``) gets a second opinion: the mirrored image's reading, scored with
the first reading's likelihood, the more confident kept (when both fall back, the mean of
the readings, then a looser RANSAC threshold). ``mirror_average`` reads every image and
its mirror and registers the mean heatmaps.

An adapted model (``kalicalib adapt``) names the weights it started from (meta ``rescue``),
loaded as its *rescue*: an image the adapted weights fall back on or are unsure of
(``rescue_below``) is registered by the starting weights too, and the result the painted
lines support better is kept (:attr:`Registration.line_alignment`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ..camera import Camera
from ..court import CourtSpec, KeypointGrid, court_named
from ..errors import InputError
from ..heatmaps import HEATMAP_STRIDE
from ..network.inputs import normalize_rgb
from ..network.meta import ModelMeta, weights_path
from ..views import recentred, resize_image
from .backends import load_backend
from .fit import RegistrationConfig
from .keypoints import softmax
from .likelihood import LikelihoodMaps
from .postprocess import register_heatmaps
from .result import Registration


class Registrar:
    """Image → :class:`Registration` with a trained network.

    Preprocessing: resize to the network's ``input_size`` (as in training,
    :func:`kalicalib.views.resize_image`), BGR → RGB, ImageNet normalisation; keypoints are
    mapped back to the original image size.

    The court (``grid.court``) sets the frame and units of every output; one network serves
    every court of the same grid layout (:meth:`for_court`), ``trained_courts`` says which
    ones its weights were trained on.
    """

    def __init__(self, network, grid: KeypointGrid, input_size,
                 config: RegistrationConfig = RegistrationConfig(),
                 fallback_camera: Camera | None = None, imagenet_normalize: bool = True,
                 trained_courts: tuple[str, ...] | None = None,
                 rescue: "Registrar | None" = None, rescue_note: str | None = None,
                 experts: "list[Registrar] | None" = None):
        """``network``: a callable (B, 3, H, W) float32 → (B, C, H/4, W/4) logits;
        ``rescue``: a registrar of the same court for the images this one falls back on or
        is unsure of (``config.rescue_below``);
        ``rescue_note``: why a rescue the weights name is not used;
        ``experts``: registrars of other networks of the same grid whose readings of every
        image are pooled with this one's in the likelihood (a product of experts:
        their scores add, ``config.search``); their own post-processing is not run."""
        self.network = network
        self.imagenet_normalize = imagenet_normalize
        self.grid = grid
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.config = config
        self.fallback_camera = fallback_camera
        self.trained_courts = tuple(trained_courts or (grid.court.name,))
        self.rescue, self.rescue_note = rescue, rescue_note
        self.experts = list(experts or [])

    @classmethod
    def from_meta(cls, network, meta: dict, config: RegistrationConfig = RegistrationConfig(),
                  where: str = "checkpoint") -> "Registrar":
        """Build from a network and a weights file's ``meta`` mapping (grid, input_size,
        optional mean_camera and normalize: ``"imagenet"`` (default) or ``"none"``)."""
        parsed = ModelMeta.from_dict({"net": {}, **meta}, where)
        return cls(network, parsed.grid, parsed.input_size, config, parsed.mean_camera,
                   parsed.normalize == "imagenet", parsed.courts)

    @classmethod
    def from_checkpoint(cls, path=None, device: str = "cpu", backend: str | None = None,
                        config: RegistrationConfig = RegistrationConfig(),
                        court: CourtSpec | str | None = None, rescue: bool = True,
                        precision: str | None = None) -> "Registrar":
        """Load a checkpoint (``.pt``) or an exported ``.onnx`` file (default: bundled model).

        ``path`` may be a list of weights files: the first one's network registers, the
        others are pooled with it as experts (same grid layout required).

        ``backend`` is ``"torch"``, ``"onnx"`` or ``"auto"``; by default ``"auto"`` for a
        checkpoint on CPU (onnxruntime, int8 when its check passed; torch on a GPU) and
        ``"onnx"`` for an ``.onnx`` file. ``precision`` (``"int8"`` or ``"fp32"``) defaults to
        int8 where ``auto`` runs a checkpoint on CPU (:mod:`~kalicalib.registration.backends`).
        ``court`` (a :class:`CourtSpec` or ``"fiba"``, ``"nba"``, ``"ncaa"``; default the
        weights' grid court) is the court registered. ``rescue``: load the starting weights
        an adapted model names (meta ``rescue``) as its rescue; a missing file leaves
        ``rescue_note`` saying so.
        """
        if isinstance(path, (list, tuple)):
            if not path:
                raise InputError("weights: no file given")
            first = cls.from_checkpoint(path[0], device, backend, config, court, rescue,
                                        precision)
            for other in path[1:]:
                expert = cls.from_checkpoint(other, device, backend, config, court, False,
                                             precision)
                if expert.grid.n_channels != first.grid.n_channels:
                    raise InputError(f"{other}: {expert.grid.n_channels} channels, the first "
                                     f"network has {first.grid.n_channels}")
                first.experts.append(expert)
            return first
        path = weights_path(path)
        if not path.is_file():
            raise InputError(f"{path}: weights not found")
        network = load_backend(path, backend, device, precision)
        registrar = cls.from_meta(network, network.meta, config, str(path))
        reference = network.meta.get("rescue")
        if rescue and reference:
            start = weights_path(reference)
            if start.is_file():
                registrar.rescue = cls.from_checkpoint(
                    start, device, backend if backend in (None, "auto") else None, config,
                    rescue=False, precision=precision if backend in (None, "auto") else None)
            else:
                registrar.rescue_note = (f"{start}, the starting weights {path.name} names, is "
                                         "missing: its fallbacks are not rescued")
        return registrar if court is None else registrar.for_court(court)

    def with_config(self, config: RegistrationConfig) -> "Registrar":
        """The same network and model with other post-processing settings."""
        return Registrar(self.network, self.grid, self.input_size, config, self.fallback_camera,
                         self.imagenet_normalize, self.trained_courts,
                         self.rescue and self.rescue.with_config(config), self.rescue_note,
                         [e.with_config(config) for e in self.experts])

    def for_court(self, court: CourtSpec | str) -> "Registrar":
        """The same network registering ``court``: its grid (same channel layout) from that
        court's own dimensions, every output in its frame. The fallback camera is the
        weights' mean camera moved to face that court's centre."""
        court = court_named(court) if isinstance(court, str) else court
        fallback = self.fallback_camera
        if fallback is not None and court != self.grid.court:
            fallback = recentred(fallback, court, self.grid.court)
        return Registrar(self.network, replace(self.grid, court=court), self.input_size,
                         self.config, fallback, self.imagenet_normalize, self.trained_courts,
                         self.rescue and self.rescue.for_court(court), self.rescue_note,
                         [e.for_court(court) for e in self.experts])

    def fast(self) -> "Registrar":
        """This network alone: no experts pooled (``--fast``)."""
        return Registrar(self.network, self.grid, self.input_size, self.config,
                         self.fallback_camera, self.imagenet_normalize, self.trained_courts,
                         self.rescue, self.rescue_note)

    @property
    def court_trained(self) -> bool:
        """Whether the weights were trained on the registered court (else a FIBA-trained
        network reads another court through the shared grid layout, less accurately)."""
        return self.grid.court.name in self.trained_courts

    @property
    def court_note(self) -> str | None:
        """What a command tells its user when the weights were not trained on this court."""
        if self.court_trained:
            return None
        return (f"the weights are trained on {', '.join(self.trained_courts)} only: the "
                f"{self.grid.court.name} court is read through the shared grid layout, less "
                "accurately")

    def preprocess(self, images) -> np.ndarray:
        """List of (H, W, 3) BGR uint8 images → (B, 3, h, w) float32 network input."""
        batch = []
        for i, image in enumerate(images):
            image = np.asarray(image)
            if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
                raise InputError(f"image {i}: expected (H, W, 3) uint8 BGR, got "
                                 f"{image.shape} {image.dtype}")
            resized = resize_image(image, self.input_size)
            batch.append(normalize_rgb(cv2.cvtColor(resized, cv2.COLOR_BGR2RGB),
                                       self.imagenet_normalize))
        return np.stack(batch).astype(np.float32, copy=False)

    def register(self, image_bgr) -> Registration:
        """Register one (H, W, 3) BGR uint8 image."""
        return self.register_batch([image_bgr])[0]

    def register_batch(self, images) -> list[Registration]:
        """Register a list of BGR images (sizes may differ) in one network call."""
        if len(images) == 0:
            return []
        return self.register_reading(images, self.read_batch(images))

    def read_batch(self, images, x: np.ndarray | None = None,
                   preprocess_ms: float = 0.0) -> "NetworkReading":
        """The network's reading of ``images`` in one call (with ``mirror_average`` also of
        their mirrors): :meth:`register_batch` up to the post-processing, so that a caller
        can overlap it with other batches' post-processing (:meth:`register_reading`).
        ``x``: the images already preprocessed (:meth:`preprocess`), which took
        ``preprocess_ms`` per image."""
        t0 = time.perf_counter()
        if x is None:
            x = self.preprocess(images)
            preprocess_ms = 1e3 * (time.perf_counter() - t0) / len(images)
        t1 = time.perf_counter()
        logits = np.asarray(self.network(x))
        t2 = time.perf_counter()
        w, h = self.input_size
        expected = (len(images), self.grid.n_channels, h // HEATMAP_STRIDE, w // HEATMAP_STRIDE)
        if logits.shape != expected:
            raise InputError(f"network: output shape {logits.shape}, expected {expected} for "
                             f"{w}x{h} inputs")
        t_mirror = time.perf_counter()
        mirror = self._mirrored_probs(images) if self.config.mirror_average else None
        mirror_ms = 1e3 * (time.perf_counter() - t_mirror) / len(images)
        return NetworkReading(logits, preprocess_ms, 1e3 * (t2 - t1) / len(images), mirror,
                              mirror_ms)

    def register_reading(self, images, reading: "NetworkReading") -> list[Registration]:
        """Register ``images`` from the network's reading of them (:meth:`read_batch`): the
        post-processing, the second opinions (one network call for the batch's unsure
        images) and the rescue."""
        t_experts = time.perf_counter()
        pooled = self._expert_maps(images)
        experts_ms = 1e3 * (time.perf_counter() - t_experts) / len(images)
        out, first = [], []  # the first readings stay for a second opinion
        mirror = reading.mirror
        for k, (image, lg) in enumerate(zip(images, reading.logits)):
            t3 = time.perf_counter()
            probs = softmax(lg, axis=0)
            t4 = time.perf_counter()
            first.append(probs)
            if mirror is not None:
                probs = 0.5 * (probs + mirror[k])
            reg = self._register(probs, image, experts=pooled[k])
            reg.timings_ms = {"preprocess": reading.preprocess_ms,
                              "network": reading.network_ms,
                              "softmax": 1e3 * (t4 - t3), **reg.timings_ms}
            if mirror is not None:
                reg.timings_ms["mirror"] = reading.mirror_ms
            if self.experts:
                reg.timings_ms["experts"] = experts_ms
            out.append(reg)
        return self._rescued(self._second_opinions(out, images, first, mirror, pooled), images)

    def _expert_maps(self, images) -> list[list[LikelihoodMaps]]:
        """Per image, the experts' readings as likelihood maps (empty lists without
        experts or with the search off)."""
        if not self.experts or not self.config.search.enabled:
            return [[] for _ in images]
        per_image: list[list[LikelihoodMaps]] = [[] for _ in images]
        for expert in self.experts:
            logits = np.asarray(expert.network(expert.preprocess(images)))
            for k, lg in enumerate(logits):
                per_image[k].append(LikelihoodMaps.from_probs(
                    softmax(lg, axis=0), expert.grid.n_keypoints))
        return per_image

    def _rescued(self, out: list[Registration], images) -> list[Registration]:
        """``out`` with each registration that falls back or is below
        ``config.rescue_below`` compared with the rescue's registration of the image: the
        rescue's is kept when it is ok and these weights fell back or its line alignment is
        higher (:attr:`Registration.line_alignment`; the confidence where either has none).
        The rescue's answer is noted either way."""
        asked = [i for i, r in enumerate(out)
                 if not r.ok or r.confidence < self.config.rescue_below]
        if self.rescue is None or not asked:
            return out
        t0 = time.perf_counter()
        answers = self.rescue.register_batch([images[i] for i in asked])
        ms = 1e3 * (time.perf_counter() - t0) / len(asked)
        for i, other in zip(asked, answers):
            mine = out[i]
            taken = other.ok and (not mine.ok or _better_evidence(other, mine))
            why = (f"these weights fell back: {mine.reason}" if not mine.ok
                   else f"these weights: {_describe(mine)}")
            note = (f"the starting weights: {other.status}"
                    f"{', ' + _describe(other) if other.ok else ''} ({why}); "
                    f"{'the starting weights are' if taken else 'these weights are'} kept")
            out[i] = replace(other if taken else mine, rescue=note,
                             timings_ms={**mine.timings_ms, "rescue": ms})
        return out

    def _second_opinions(self, out: list[Registration], images, first, mirror, pooled=None
                         ) -> list[Registration]:
        """``out`` with each unsure registration replaced by the most confident of it and its
        alternatives. ``first``: each image's first reading (softmax heatmaps); ``mirror``:
        with mirror averaging, each image's mirrored reading (``out`` registered their mean),
        and the alternatives are each reading alone. Otherwise the alternative is the
        mirrored image's reading, and when that falls back too (``config.mean_on_fallback``)
        the mean of the two readings, and when that does, each of the three at the looser
        ``config.last_try_ransac_px``. With the search on, each alternative reading is
        scored together with the first reading's likelihood and the experts' (``pooled``)."""
        unsure = [i for i, r in enumerate(out) if self._unsure(r)]
        if not unsure:
            return out
        t0 = time.perf_counter()
        if mirror is None:
            mirrored = dict(zip(unsure, self._mirrored_probs([images[i] for i in unsure])))
        network_ms = 1e3 * (time.perf_counter() - t0) / len(unsure)
        for i in unsure:
            t1 = time.perf_counter()
            if mirror is not None:
                names = ("the image alone", "the mirrored image alone")
                readings = [first[i], mirror[i]]
            else:
                names, readings = ("the mirrored image",), [mirrored[i]]
            experts = self._alternative_experts(first[i], pooled[i] if pooled else [])
            alternatives = [self._register(p, images[i], experts=experts) for p in readings]
            if (mirror is None and self.config.mean_on_fallback
                    and not any(r.ok for r in (out[i], *alternatives))):
                mean = 0.5 * (first[i] + mirrored[i])
                names += ("the mean of both readings",)
                alternatives.append(self._register(mean, images[i], experts=experts))
                if self.config.last_try_ransac_px > 0 and not alternatives[-1].ok:
                    names, alternatives = self._last_try(
                        images[i], [first[i], mirrored[i], mean], names, alternatives, experts)
            ms = network_ms + 1e3 * (time.perf_counter() - t1)
            out[i] = self._most_confident(out[i], alternatives, names, ms)
        return out

    def _register(self, probs: np.ndarray, image: np.ndarray,
                  config: RegistrationConfig | None = None, experts=None) -> Registration:
        return register_heatmaps(probs, self.grid, (image.shape[1], image.shape[0]),
                                 config or self.config, self.fallback_camera, image_bgr=image,
                                 experts=experts)

    def _alternative_experts(self, first_probs, pooled) -> list[LikelihoodMaps]:
        """What an alternative reading is scored with besides its own heatmaps: the first
        reading's and the experts' (none with the search off)."""
        if not self.config.search.enabled:
            return []
        return [LikelihoodMaps.from_probs(first_probs, self.grid.n_keypoints), *pooled]

    def _last_try(self, image, readings, names, alternatives, experts=None):
        """``names`` and ``alternatives`` with each reading (first, mirrored, mean)
        registered again at the looser ``config.last_try_ransac_px`` added."""
        looser = self.config.last_try_ransac_px
        config = replace(self.config, voting_thresholds_px=(
            looser, *self.config.voting_thresholds_px))
        names += tuple(f"{name}, RANSAC up to {looser:g} px" for name in (
            "the image", "the mirrored image", "the mean of both readings"))
        return names, alternatives + [self._register(p, image, config, experts)
                                      for p in readings]

    def _unsure(self, reg: Registration) -> bool:
        below = self.config.second_opinion_below
        return below > 0 and (not reg.ok or reg.confidence < below)

    def _mirrored_probs(self, images) -> list[np.ndarray]:
        """The network's reading of the mirror images of ``images``, flipped back and
        relabelled: (C, h, w) softmax heatmaps of each original image."""
        logits = np.asarray(self.network(self.preprocess([cv2.flip(im, 1) for im in images])))
        relabel = np.append(self.grid.mirror_permutation, self.grid.n_channels - 1)
        # heatmap column j sits at input x = 4j + 1.5: the mirror of column j is w − 1 − j
        return [np.ascontiguousarray(softmax(lg, axis=0)[relabel, :, ::-1]) for lg in logits]

    @staticmethod
    def _most_confident(first: Registration, others: list[Registration], names, ms: float
                        ) -> Registration:
        """The most confident of an image's registrations (ties: the first), noting the
        second opinion in it; ``names`` say where each of ``others`` comes from."""
        kept = max([first, *others], key=lambda r: r.confidence)
        heard = "; ".join(f"{name}: {r.status}, confidence {r.confidence:.3f}"
                          for name, r in zip(names, others))
        chosen = next((name for name, r in zip(names, others) if r is kept), "the first")
        note = (f"{heard} (the first: {first.status}, confidence {first.confidence:.3f}); "
                f"{chosen} is kept")
        timings = {**first.timings_ms, "second_opinion": ms}
        return replace(kept, second_opinion=note, timings_ms=timings)


@dataclass
class NetworkReading:
    """The network's reading of a batch (:meth:`Registrar.read_batch`): ``logits``
    (B, C, h, w); with mirror averaging, ``mirror``: each image's mirrored reading, (C, h, w)
    softmax heatmaps; the stages' times per image in ms."""

    logits: np.ndarray
    preprocess_ms: float = 0.0
    network_ms: float = 0.0
    mirror: list | None = None
    mirror_ms: float = 0.0


def _better_evidence(other: Registration, mine: Registration) -> bool:
    """Whether ``other``'s line alignment is higher than ``mine``'s (their confidences when
    either has none)."""
    a, b = other.line_alignment, mine.line_alignment
    return other.confidence > mine.confidence if a is None or b is None else a > b


def _describe(reg: Registration) -> str:
    alignment = reg.line_alignment
    return (f"confidence {reg.confidence:.3f}"
            + ("" if alignment is None else f", line alignment {alignment:.3f}"))
