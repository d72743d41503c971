"""Sources of (image, camera) frames — real DeepSportRadar views and synthetic renders —
behind one interface, :class:`~kalicalib.datasets.base.FrameSource`."""
