"""Static int8 quantisation of an exported network, accepted only after a check against fp32.

The recipe (:data:`RECIPE`): onnxruntime's ``quant_pre_process`` (shape inference and graph
optimisation), then ``quantize_static`` in the QDQ format with per-channel int8 weights and
uint8 activations, calibrated (min/max) on :data:`CALIBRATION_FRAMES` frames rendered by the
synthetic engine at the network's input size with a fixed seed, so the same checkpoint gives
the same int8 model everywhere.

The check (:func:`check_int8`) reads :data:`CHECK_FRAMES` other rendered frames (the held-out
appearance families, another seed) with both models and compares (1) the heatmaps: the share
of heatmap cells whose most likely channel (a keypoint or the background) is the same;
(2) the logits: the RMS of their difference relative to fp32's spread; (3) the
registrations: the official metric's error of each frame against its exact camera,
registered from each model's heatmaps by the default post-processing (one reading: no
second opinion). The int8 model is accepted when every figure is within :class:`Int8Tolerances` of fp32's.
"""

from __future__ import annotations

import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError, one_line, optional_import
from ..metric import per_image_errors_cm
from ..network.inputs import normalize_rgb
from ..network.meta import ModelMeta
from ..synthetic import AppearanceConfig, SyntheticRenderer
from ..views import resize_image
from .fit import RegistrationConfig
from .keypoints import softmax
from .postprocess import register_heatmaps

CALIBRATION_FRAMES = 32
CALIBRATION_SEED = 42_001
CHECK_FRAMES = 12
CHECK_SEED = 42_002
CALIBRATION_BATCH = 8  # frames per calibration run
RECIPE = {"quantisation": "onnxruntime quantize_static, QDQ, per-channel int8 weights, "
                          "uint8 activations, min/max calibration, quant_pre_process first",
          "calibration_frames": CALIBRATION_FRAMES, "calibration_seed": CALIBRATION_SEED,
          "check_frames": CHECK_FRAMES, "check_seed": CHECK_SEED, "version": 1}


@dataclass(frozen=True)
class Int8Tolerances:
    """How close to fp32 the int8 model must stay on the check frames.

    ``min_argmax_agreement``: share of heatmap cells with the same most likely channel;
    ``max_logit_error``: RMS of the logits' difference over the RMS of fp32's logits about
    their per-cell mean (argmax agreement alone misses a model whose cells mostly keep one
    dominant channel, e.g. one calibrated on blank frames); the registration errors
    (official metric, cm) may exceed fp32's by a factor plus a slack:
    ``mean ≤ fp32 mean × mean_factor + mean_slack_cm``, likewise the median.
    """

    min_argmax_agreement: float = 0.90
    max_logit_error: float = 0.35
    mean_factor: float = 1.10
    mean_slack_cm: float = 5.0
    median_factor: float = 1.10
    median_slack_cm: float = 2.0


TOLERANCES = Int8Tolerances()


def _inputs(images, meta: ModelMeta) -> np.ndarray:
    """BGR images → (B, 3, H, W) float32 network inputs, as the registrar prepares them."""
    return np.stack([normalize_rgb(cv2.cvtColor(resize_image(image, meta.input_size),
                                                cv2.COLOR_BGR2RGB),
                                   meta.normalize == "imagenet") for image in images])


def _meta(meta: dict) -> ModelMeta:
    return ModelMeta.from_dict({"net": {}, **meta}, "int8 quantisation")


def calibration_batches(meta: dict, frames: int = CALIBRATION_FRAMES,
                        seed: int = CALIBRATION_SEED) -> list[np.ndarray]:
    """Rendered frames (training looks) as network inputs: batches (b, 3, H, W) float32."""
    parsed = _meta(meta)
    renderer = SyntheticRenderer(seed, parsed.input_size, frames_per_arena=8)
    images = [renderer.frame(i).image for i in range(frames)]
    return [_inputs(images[i:i + CALIBRATION_BATCH], parsed)
            for i in range(0, len(images), CALIBRATION_BATCH)]


def check_set(meta: dict, frames: int = CHECK_FRAMES, seed: int = CHECK_SEED):
    """``(images, cameras)``: rendered frames of the held-out looks and their exact cameras."""
    renderer = SyntheticRenderer(seed, _meta(meta).input_size,
                                 appearance=AppearanceConfig(families="holdout"),
                                 frames_per_arena=4)
    results = [renderer.frame(i) for i in range(frames)]
    return [r.image for r in results], [r.camera for r in results]


def quantize_int8(fp32_onnx: bytes, batches: list[np.ndarray]) -> bytes:
    """The static int8 QDQ model of the serialised fp32 model ``fp32_onnx``, calibrated on
    ``batches`` of network inputs; the model's metadata (the weights' meta) is kept."""
    onnx = optional_import("onnx", "kalicalib[onnx]")
    quantization = optional_import("onnxruntime.quantization", "kalicalib[onnx]")
    shape_inference = optional_import("onnxruntime.quantization.shape_inference",
                                      "kalicalib[onnx]")

    source = onnx.load_from_string(fp32_onnx)
    input_name = source.graph.input[0].name

    class Reader(quantization.CalibrationDataReader):
        def __init__(self):
            self._batches = iter(batches)

        def get_next(self):
            batch = next(self._batches, None)
            return None if batch is None else {input_name: batch}

    with tempfile.TemporaryDirectory(prefix="kalicalib-int8-") as tmp:
        fp32_path, pre_path, int8_path = (Path(tmp) / n for n in ("fp32.onnx", "pre.onnx",
                                                                  "int8.onnx"))
        fp32_path.write_bytes(fp32_onnx)
        shape_inference.quant_pre_process(str(fp32_path), str(pre_path))
        quantization.quantize_static(
            str(pre_path), str(int8_path), Reader(),
            quant_format=quantization.QuantFormat.QDQ, per_channel=True,
            activation_type=quantization.QuantType.QUInt8,
            weight_type=quantization.QuantType.QInt8,
            calibrate_method=quantization.CalibrationMethod.MinMax)
        model = onnx.load(str(int8_path))
    kept = {p.key for p in model.metadata_props}
    for prop in source.metadata_props:
        if prop.key not in kept:
            model.metadata_props.add(key=prop.key, value=prop.value)
    return model.SerializeToString()


def cpu_session(data: bytes):
    """An onnxruntime CPU session of serialised model ``data``, set as the backend sets
    its own (idle threads do not spin)."""
    ort = optional_import("onnxruntime", "kalicalib[onnx]")
    options = ort.SessionOptions()
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])


def _logits(session, x: np.ndarray, batch: int = 4) -> np.ndarray:
    name = session.get_inputs()[0].name
    return np.concatenate([session.run(None, {name: x[i:i + batch]})[0]
                           for i in range(0, len(x), batch)])


def check_int8(fp32_onnx: bytes, int8_onnx: bytes, meta: dict,
               tolerances: Int8Tolerances | None = None) -> dict:
    """Compare the two serialised models on :func:`check_set`; returns the check as stored in
    the cache entry: the figures, the tolerances, ``accepted`` and, when refused, ``reason``."""
    tolerances = tolerances or TOLERANCES
    images, cameras = check_set(meta)
    parsed = _meta(meta)
    x = _inputs(images, parsed)
    readings = {"fp32": _logits(cpu_session(fp32_onnx), x),
                "int8": _logits(cpu_session(int8_onnx), x)}
    ref, low = readings["fp32"], readings["int8"]
    agreement = float(np.mean(ref.argmax(1) == low.argmax(1)))
    background = ref.shape[1] - 1  # the last channel: no keypoint
    keypoint_cells = ref.argmax(1) != background
    keypoint_agreement = (float(np.mean(low.argmax(1)[keypoint_cells] == ref.argmax(1)[
        keypoint_cells])) if keypoint_cells.any() else None)
    spread = np.sqrt(np.mean((ref - ref.mean(axis=1, keepdims=True)) ** 2))
    logit_error = float(np.sqrt(np.mean((low - ref) ** 2)) / max(float(spread), 1e-12))
    w, h = parsed.input_size
    truth = np.stack([c.P for c in cameras])
    config = RegistrationConfig()
    errors = {}
    for name, logits in readings.items():
        P = [register_heatmaps(softmax(lg, axis=0), parsed.grid, (w, h), config,
                               parsed.mean_camera, image_bgr=image).camera.P
             for image, lg in zip(images, logits)]
        errors[name] = per_image_errors_cm(np.stack(P), truth, w, h)
    figures = {"argmax_agreement": agreement, "keypoint_cell_argmax_agreement":
               keypoint_agreement, "logit_error": logit_error, "frames": len(images),
               **{f"{name}_{stat}_cm": float(getattr(np, stat)(e))
                  for name, e in errors.items() for stat in ("mean", "median")}}
    limits = {"argmax_agreement": tolerances.min_argmax_agreement,
              "logit_error": tolerances.max_logit_error,
              "int8_mean_cm": figures["fp32_mean_cm"] * tolerances.mean_factor
              + tolerances.mean_slack_cm,
              "int8_median_cm": figures["fp32_median_cm"] * tolerances.median_factor
              + tolerances.median_slack_cm}
    failed = []
    if not agreement >= limits["argmax_agreement"]:
        failed.append(f"heatmap argmax agreement {agreement:.3f} < "
                      f"{limits['argmax_agreement']:.3f}")
    if not logit_error <= limits["logit_error"]:
        failed.append(f"logit error {logit_error:.3f} > {limits['logit_error']:.3f}")
    for stat in ("mean", "median"):
        value, limit = figures[f"int8_{stat}_cm"], limits[f"int8_{stat}_cm"]
        if not value <= limit:
            failed.append(f"{stat} registration error {value:.1f} cm > {limit:.1f} cm "
                          f"(fp32 {figures[f'fp32_{stat}_cm']:.1f} cm)")
    check = {**figures, "limits": limits, "tolerances": asdict(tolerances),
             "accepted": not failed}
    if failed:
        check["reason"] = "; ".join(failed) + f" on {len(images)} rendered check frames"
    return check


def build_int8(fp32_onnx: bytes, meta: dict) -> tuple[bytes | None, dict]:
    """Quantise and check: ``(int8 model or None when refused, the check)``."""
    try:
        int8 = quantize_int8(fp32_onnx, calibration_batches(meta))
    except InputError:
        raise
    except Exception as exc:  # onnxruntime's quantiser raises many kinds
        return None, {"accepted": False, "reason": f"quantisation failed ({one_line(exc)})"}
    check = check_int8(fp32_onnx, int8, meta)
    return (int8 if check["accepted"] else None), check


__all__ = ["cpu_session", "Int8Tolerances", "TOLERANCES", "RECIPE", "calibration_batches",
           "check_set", "quantize_int8", "check_int8", "build_int8"]
