"""``kalicalib batch``: many videos and folders of images, on one machine or a Ray cluster.

:mod:`.items` turns inputs and manifests into checked items, :mod:`.worker` runs one item
as its single command does, :mod:`.local` and :mod:`.ray_engine` are the two engines that
schedule workers and retry the items of dead ones, and :mod:`.runner` skips finished items
and writes the summary. See docs/BATCH.md.
"""
