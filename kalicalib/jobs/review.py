"""``kalicalib review DIR``: the results of ``video`` or ``predict`` in the browser, with
corrections saved to ``DIR/corrections.json`` (:mod:`kalicalib.review`)."""

from __future__ import annotations

import socket
import sys

from ..errors import InputError
from ..review.app import serve
from ..review.data import ReviewFolder


def run(args) -> int:
    """Serve until Ctrl-C; exit 2 on a folder that holds no results or a busy port."""
    if args.port > 65535:
        raise InputError(f"--port {args.port}: must be at most 65535")
    folder = ReviewFolder.open(args.dir)
    with socket.socket(socket.AF_INET6 if ":" in args.host else socket.AF_INET) as probe:
        try:
            probe.bind((args.host, args.port))
        except OSError as exc:
            raise InputError(f"--host {args.host} --port {args.port}: cannot listen there "
                             f"({exc.strerror})") from None
    kind = f"{len(folder.frames)} frames" if folder.kind == "video" else \
        f"{len(folder.frames)} images"
    print(f"reviewing {folder.root} ({folder.kind}: {kind}) at "
          f"http://{args.host}:{args.port}/  (Ctrl-C stops)", file=sys.stderr)
    if folder.video_note:
        print(f"note: {folder.video_note}", file=sys.stderr)
    serve(folder, host=args.host, port=args.port)
    return 0
