"""kalicalib: basketball court registration from broadcast frames (KaliCalib, MMSports 2022).

Data flow: image → heatmaps → keypoints → homography → camera. The court model
(:mod:`kalicalib.court`), camera geometry (:mod:`kalicalib.camera`), homographies
(:mod:`kalicalib.homography`) and the official metric (:mod:`kalicalib.metric`) sit underneath.
"""

__version__ = "0.1.0"

from .camera import Camera  # noqa: E402
from .court import FIBA, NBA, NCAA, PAPER_GRID, UNIFORM_GRID, CourtSpec, KeypointGrid  # noqa: E402
from .errors import DegenerateGeometryError, InputError, KalicalibError  # noqa: E402
from .homography import estimate_homography, homography_to_camera  # noqa: E402

__all__ = ["Camera", "CourtSpec", "KeypointGrid", "FIBA", "NBA", "NCAA", "PAPER_GRID",
           "UNIFORM_GRID", "KalicalibError", "InputError", "DegenerateGeometryError",
           "estimate_homography", "homography_to_camera"]
