"""``kalicalib review``: look at a registered video or image batch, correct the frames that
are wrong, and feed the corrections back (``video --corrections``, ``adapt --labels``).

:mod:`.landmarks` (named court points), :mod:`.fit` (a correction's homography, camera and
line alignment), :mod:`.corrections` (``corrections.json``: locked, merged by frame, atomic)
and :mod:`.data` (what a ``video`` or ``predict`` folder holds, and its frames) need no web
stack; :mod:`.app` (the FastAPI application) needs the ``review`` extra.
"""
