"""kalicalib: basketball court registration from broadcast frames (KaliCalib, MMSports 2022).

Data flow: image → heatmaps → keypoints → homography → camera. The geometry underneath —
the court model (:mod:`.court`), cameras (:mod:`.camera`), homographies (:mod:`.homography`),
the official metric (:mod:`.metric`) — needs neither torch nor onnxruntime; the network
(:mod:`.network`) and training (:mod:`.training`) need torch, and :class:`Registrar` needs
the runtime of the weights it loads.
"""

from importlib.metadata import PackageNotFoundError, version as _dist_version

try:  # the one source of the version: pyproject.toml, through the installed package's metadata
    __version__ = _dist_version("kalicalib")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

from .camera import Camera  # noqa: E402
from .court import FIBA, NBA, NCAA, PAPER_GRID, UNIFORM_GRID, CourtSpec, KeypointGrid  # noqa: E402
from .errors import DegenerateGeometryError, InputError, KalicalibError  # noqa: E402
from .homography import estimate_homography, homography_to_camera  # noqa: E402
from .registration import Registrar, Registration, RegistrationConfig  # noqa: E402

__all__ = ["Camera", "CourtSpec", "KeypointGrid", "FIBA", "NBA", "NCAA", "PAPER_GRID",
           "UNIFORM_GRID", "KalicalibError", "InputError", "DegenerateGeometryError",
           "estimate_homography", "homography_to_camera", "Registrar", "Registration",
           "RegistrationConfig"]
