"""Registration: softmax heatmaps → keypoints → homography → camera, with a trained network.

The stages, in the order the data flows:

- :mod:`.keypoints` — heatmaps → one sub-pixel keypoint and score per channel;
- :mod:`.fit` — keypoints → RANSAC homography → plausibility → camera (``RegistrationConfig``);
- :mod:`.vote`, :mod:`.refine` — hypotheses judged by the painted lines, and the fit refined
  against them (:mod:`.linefit`: the point-to-line least squares);
- :mod:`.calibrate` — the full camera beyond the floor: principal point and focal length
  (:mod:`.backboards`: the scan for the member whose backboards and rims lie on the image,
  scored by :mod:`.offfloor`; :mod:`.camerafit`: least squares
  of the whole camera), lens k1 (:mod:`.lens`);
- :mod:`.fallback` — the mean camera returned when no fit is plausible;
- :mod:`.postprocess` — the chain above for one image (:func:`register_heatmaps`);
- :mod:`.result` — :class:`Registration`, what a user gets, and its JSON;
- :mod:`.backends`, :mod:`.registrar` — the network runtimes and :class:`Registrar`
  (preprocess → network → postprocess).
"""

from .fallback import MEAN_P_960x540, average_camera, mean_camera
from .fit import RegistrationConfig, plausibility_distance_cm
from .keypoints import Keypoints, decode_keypoints, softmax
from .postprocess import register_heatmaps
from .registrar import Registrar
from .result import Registration

__all__ = ["Registrar", "Registration", "RegistrationConfig", "register_heatmaps",
           "mean_camera", "average_camera", "MEAN_P_960x540", "plausibility_distance_cm",
           "Keypoints", "decode_keypoints", "softmax"]
