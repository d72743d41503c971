"""Drawing: overlays of court lines and registrations (:mod:`.overlay`), figures (:mod:`.figures`),
a top-down minimap with a camera's field of view and tracked points (:mod:`.minimap`).

Every function that draws onto an image returns a new one (BGR uint8), in the manner of
``annotate(scene, detections) -> image``."""

from .figures import sample_figure, tile
from .minimap import MinimapAnnotator, MinimapStyle, court_to_minimap, draw_minimap
from .overlay import draw_caption, draw_court, draw_points, overlay_image, project_polyline

__all__ = ["draw_court", "draw_points", "draw_caption", "overlay_image", "project_polyline",
           "sample_figure", "tile", "draw_minimap", "court_to_minimap", "MinimapStyle",
           "MinimapAnnotator"]
