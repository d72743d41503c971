"""The web application of ``kalicalib review`` (FastAPI): one page and its JSON API.

=====================================  ==================================================
``GET /``                              the page (``static/index.html``, app.js, style.css)
``GET /api/info``                      folder kind, court lines and landmarks (court cm)
``GET /api/timeline``                  per frame: shot, cut, source, confidence, alignment
``GET /api/frames/{i}``                the camera's court lines projected (px), the field
                                       of view and ``--points`` players (court cm)
``GET /api/frames/{i}/image``          the frame as JPEG
``POST /api/frames/{i}/fit``           fit landmarks → camera, lines, alignment (not saved)
``GET|POST /api/corrections``          the saved corrections; save one (refitted here)
``DELETE /api/corrections/{i}``        remove one
``GET /files/{path}``                  a file of the folder (never outside it)
=====================================  ==================================================

Errors are JSON ``{"detail": message}`` with a 4xx status; an unexpected failure is a 500
with a one-line message, never a traceback.
"""

from __future__ import annotations

import contextlib
import json
import threading
from pathlib import Path

import numpy as np
import uvicorn
from fastapi import FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field
from starlette.middleware.trustedhost import TrustedHostMiddleware

from ..challenge import camera_to_entry
from ..court import all_polylines_cm, court_markings_cm
from ..errors import KalicalibError, one_line
from ..registration.refine import LineSearch
from ..viz.minimap import clip_polygon, field_of_view_cm
from ..viz.overlay import project_polyline
from .corrections import FILE_NAME, delete_correction, read_corrections, save_correction
from .data import UNSURE_BELOW, ReviewFolder
from .fit import fit_correction
from .landmarks import court_landmarks

STATIC = Path(__file__).parent / "static"
MAX_POINTS = 64


class Points(BaseModel):
    """Landmarks placed in one frame: court cm and image px, in the same order."""

    court_points_cm: list[tuple[float, float]] = Field(max_length=MAX_POINTS)
    image_points_px: list[tuple[float, float]] = Field(max_length=MAX_POINTS)
    landmarks: list[str] | None = Field(default=None, max_length=MAX_POINTS)


class SavedPoints(Points):
    frame: int = Field(ge=0)


def _round(points: np.ndarray, digits: int = 2) -> list:
    return np.round(np.asarray(points, float), digits).tolist()


def create_app(folder, compute_alignment: bool = True, host: str = "127.0.0.1") -> FastAPI:
    """The application for one output folder (see the module docstring).

    ``compute_alignment``: measure each video frame's line alignment in a background thread
    while the server runs (the timeline fills in as it goes). ``host``: the address served;
    requests naming another host are refused (a web page elsewhere cannot reach the server
    through a name it controls).
    """
    data = folder if isinstance(folder, ReviewFolder) else ReviewFolder.open(folder)
    root = data.root
    stop = threading.Event()
    searches: dict[int, LineSearch] = {}
    search_lock = threading.Lock()

    @contextlib.asynccontextmanager
    async def lifespan(_app):
        worker = None
        if compute_alignment:
            worker = threading.Thread(target=data.compute_alignments, args=(stop,), daemon=True)
            worker.start()
        yield
        stop.set()

    app = FastAPI(title="kalicalib review", lifespan=lifespan, docs_url=None, redoc_url=None,
                  openapi_url=None)
    if host not in ("0.0.0.0", "::"):
        app.add_middleware(TrustedHostMiddleware,
                           allowed_hosts=sorted({host, "127.0.0.1", "localhost", "testserver"}))
    app.state.folder = data

    @app.exception_handler(KalicalibError)
    async def _input_error(_request: Request, exc: KalicalibError):
        return JSONResponse({"detail": one_line(exc, 400)}, status_code=422)

    @app.exception_handler(RequestValidationError)
    async def _bad_request(_request: Request, exc: RequestValidationError):
        parts = [f"{'.'.join(str(p) for p in e.get('loc', ()))}: {e.get('msg', '')}"
                 for e in exc.errors()[:3]]
        return JSONResponse({"detail": "malformed request: " + "; ".join(parts)},
                            status_code=422)

    @app.exception_handler(Exception)
    async def _unexpected(_request: Request, exc: Exception):
        return JSONResponse({"detail": f"internal error: {type(exc).__name__}: "
                             f"{one_line(exc, 200)}"}, status_code=500)

    def record(frame: int):
        r = data.by_frame.get(frame)
        if r is None:
            raise HTTPException(404, f"frame {frame}: not in this folder "
                                     f"({len(data.frames)} frames)")
        return r

    def search_of(frame: int) -> LineSearch:
        with search_lock:
            if frame not in searches:
                if len(searches) >= 4:
                    searches.pop(next(iter(searches)))
                searches[frame] = LineSearch(data.image(frame), data.court)
            return searches[frame]

    def drawing(camera, size) -> dict:
        lines = []
        for name, poly in all_polylines_cm(data.court).items():
            kind = "rim" if name.startswith(("rim", "backboard")) else "line"
            for piece in project_polyline(camera, poly, size):
                lines.append({"kind": kind, "px": _round(piece)})
        L, W = data.court.length_cm, data.court.width_cm
        fov = field_of_view_cm(camera, size)
        if len(fov):
            fov = clip_polygon(fov, -400.0, -400.0, L + 400.0, W + 400.0)
        return {"lines": lines, "fov_cm": _round(fov, 1),
                "camera_cm": _round(camera.C, 1)}

    def corrections() -> dict[int, dict]:
        path = root / FILE_NAME
        if not path.exists():
            return {}
        read_corrections(path)  # checked: a broken file is a 422 naming it
        return {e["frame"]: e for e in json.loads(path.read_text())["corrections"]}

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html", media_type="text/html")

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/api/info")
    def info():
        markings = court_markings_cm(data.court)
        return {"kind": data.kind, "folder": str(root), "court": data.court.name,
                "court_size_cm": [data.court.length_cm, data.court.width_cm],
                "court_lines_cm": [_round(p[:, :2], 1) for p in markings.values()],
                "landmarks": [{"name": n, "x_cm": x, "y_cm": y}
                              for n, x, y in court_landmarks(data.court)],
                "frames": len(data.frames), "image_size": list(data.image_size),
                "fps": data.fps, "video_note": data.video_note, "unsure_below": UNSURE_BELOW,
                "has_points": bool(data.points)}

    @app.get("/api/timeline")
    def timeline():
        saved = corrections()
        frames = [{**r.summary(), "corrected": r.frame in saved} for r in data.frames]
        return {"frames": frames,
                "alignment_done": all(f["alignment"] is not None for f in frames)}

    @app.get("/api/frames/{frame}")
    def frame_view(frame: int):
        r = record(frame)
        size = r.camera.image_size
        saved = corrections().get(frame)
        out = {**r.summary(), "image_size": list(size), **drawing(r.camera, size),
               "points_cm": data.points_cm(frame, r.camera), "correction": saved}
        if saved is not None:
            fit = fit_correction(saved["court_points_cm"], saved["image_points_px"], size)
            out["correction_drawing"] = drawing(fit.camera, size)
        return out

    @app.get("/api/frames/{frame}/image")
    def frame_image(frame: int):
        record(frame)
        return Response(data.jpeg(frame), media_type="image/jpeg",
                        headers={"Cache-Control": "max-age=3600"})

    @app.post("/api/frames/{frame}/fit")
    def fit(frame: int, points: Points):
        r = record(frame)
        size = r.camera.image_size
        result = fit_correction(points.court_points_cm, points.image_points_px, size,
                                search_of(frame))
        return {**result.as_dict(), **drawing(result.camera, size)}

    @app.get("/api/corrections")
    def list_corrections():
        return {"file": str(root / FILE_NAME), "corrections": list(corrections().values())}

    @app.post("/api/corrections")
    def save(points: SavedPoints):
        r = record(points.frame)
        size = r.camera.image_size
        result = fit_correction(points.court_points_cm, points.image_points_px, size,
                                search_of(points.frame))
        entry = {"frame": r.frame, "time_s": r.time_s, "image": r.image,
                 "image_size": list(size), "landmarks": points.landmarks,
                 "court_points_cm": _round(points.court_points_cm, 3),
                 "image_points_px": _round(points.image_points_px, 3),
                 **result.as_dict(), "previous_camera": camera_to_entry(r.camera),
                 "previous_source": r.source}
        entries = save_correction(root, data.header, entry)
        saved = next(e for e in entries if e["frame"] == r.frame)
        return {"saved": saved, "count": len(entries), "file": str(root / FILE_NAME)}

    @app.delete("/api/corrections/{frame}")
    def remove(frame: int):
        record(frame)
        if not delete_correction(root, frame):
            raise HTTPException(404, f"frame {frame}: has no saved correction")
        return {"deleted": frame}

    @app.get("/files/{path:path}")
    def folder_file(path: str):
        target = (root / path).resolve()
        if not target.is_relative_to(root) or any(p.startswith(".") for p in
                                                  target.relative_to(root).parts):
            raise HTTPException(403, f"{path!r}: outside the folder served")
        if not target.is_file():
            raise HTTPException(404, f"{path!r}: no such file in the folder")
        return FileResponse(target)

    return app


def serve(folder, host: str = "127.0.0.1", port: int = 8765, log_level: str = "warning",
          ready=None) -> None:
    """Run the review server until interrupted (uvicorn)."""
    app = create_app(folder, host=host)
    config = uvicorn.Config(app, host=host, port=port, log_level=log_level)
    server = uvicorn.Server(config)
    if ready is not None:
        ready(server)
    server.run()
