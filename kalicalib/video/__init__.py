"""Video: frames in (:mod:`.io`), shot cuts (:mod:`.cuts`), following the court from frame
to frame (:mod:`.follow`: :mod:`.lines` and :mod:`.tracking`), keyframes fused through the
chain (:mod:`.anchor`), one camera per shot (:mod:`.shot`), and the streaming
:class:`VideoRegistrar` (:mod:`.registrar`)."""

from .io import Frame, FrameSource, VideoWriter
from .registrar import FrameRegistration, VideoConfig, VideoRegistrar

__all__ = ["Frame", "FrameSource", "VideoWriter", "FrameRegistration", "VideoConfig",
           "VideoRegistrar"]
