"""The synthetic data engine: broadcast basketball frames with exact ground-truth cameras.

Poses (:mod:`.poses`: a sampler of real-like rigs and challenge crops, real pose pools) →
an arena (:mod:`.floor`, :mod:`.scene`) → a frame (:mod:`.render`, :mod:`.lens`,
:mod:`.photometry`) → files (:mod:`.job`, :mod:`.instants`) or a torch Dataset
(:mod:`.source`, imported lazily so that rendering never needs torch).
"""

from .appearance import AppearanceConfig
from .poses import PoseConfig, PosePool, PoseSampler, View
from .render import RenderResult, SyntheticRenderer, render_frame

__all__ = ["AppearanceConfig", "PoseConfig", "PosePool", "PoseSampler", "View",
           "RenderResult", "SyntheticRenderer", "render_frame", "SyntheticFrames"]


def __getattr__(name):
    # SyntheticFrames is a torch Dataset when torch is installed: import it (and torch) only
    # when asked for, so that rendering stays torch-free and quick to start
    if name == "SyntheticFrames":
        from .source import SyntheticFrames

        return SyntheticFrames
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
