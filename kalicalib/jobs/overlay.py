"""``kalicalib overlay``: a camera's court lines over an image."""

from __future__ import annotations

from ..challenge import camera_from_entry
from ..court import court_named
from ..files import load_json, read_image, write_image
from ..viz import draw_court


def run(args) -> int:
    """``kalicalib overlay``."""
    image = read_image(args.image)
    entry = load_json(args.camera, "camera JSON")
    if isinstance(entry, list):  # a one-view challenge file is accepted too
        views = [e for e in entry if isinstance(e, dict) and "P" in e]
        entry = views[0] if len(views) == 1 else entry
    camera = camera_from_entry(entry, str(args.camera), (image.shape[1], image.shape[0]))
    write_image(args.out, draw_court(image, camera, court_named(args.court), thickness=args.thickness))
    print(f"overlay written to {args.out}")
    return 0
