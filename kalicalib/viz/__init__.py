"""Drawing: overlays of court lines and registrations (:mod:`.overlay`), figures (:mod:`.figures`).

Every function takes an image and returns a new one (BGR uint8), in the manner of
``annotate(scene, detections) -> image``."""

from .figures import sample_figure, tile
from .overlay import draw_caption, draw_court, draw_points, overlay_image, project_polyline

__all__ = ["draw_court", "draw_points", "draw_caption", "overlay_image", "project_polyline",
           "sample_figure", "tile"]
