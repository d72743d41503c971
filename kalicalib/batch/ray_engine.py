"""``--engine ray``: Ray actors, each holding a loaded registrar, on a local or joined cluster.

Without an ``address`` (and no Ray already running in this process) ``ray.init()`` starts a
local cluster of this machine's cores and stops it at the end; ``address="auto"`` or
``"HOST:PORT"`` joins a running cluster (``ray start --head`` …), ``"ray://HOST:10001"``
through Ray Client. Every actor asks for an equal share of the cluster's CPUs (at most one
each) or, with ``device="cuda"``, of its GPUs, so any number of workers is scheduled. The
inputs and the output folder must be paths every node sees (a shared file system). An
actor that dies is replaced and its item tried again, ``retries`` times at most.
"""

from __future__ import annotations

import importlib

from typing import Iterator

from ..errors import InputError, one_line
from .items import BatchItem
from .local import died
from .worker import ItemWorker, WorkerConfig

EXTRA = "pip install 'kalicalib[ray]' torch==2.13.0"


def import_ray():
    """The ``ray`` module, or a one-line error naming the extra."""
    try:
        return importlib.import_module("ray")
    except ImportError:
        raise InputError(f"--engine ray needs Ray, which is not installed ({EXTRA})") from None


class _Actor:
    """A Ray actor around one :class:`~.worker.ItemWorker`."""

    def __init__(self, config: WorkerConfig):
        self.worker = ItemWorker(config)

    def run(self, item: BatchItem) -> dict:
        return self.worker.run(item)


class RayEngine:
    """``workers`` Ray actors (default: one per CPU, or per GPU with ``device="cuda"``)."""

    name = "ray"

    def __init__(self, workers: int | None = None, retries: int = 2,
                 address: str | None = None, device: str = "cpu", tick_s: float = 2.0):
        self.workers, self.retries = workers, retries
        self.address, self.device, self.tick_s = address, device, tick_s

    def map(self, items: list[BatchItem], config: WorkerConfig
            ) -> Iterator[tuple[int, dict] | None]:
        """``(index, row)`` of each item as it finishes (``row["attempts"]`` set), and
        ``None`` every ``tick_s`` seconds without one (for progress)."""
        ray = import_ray()
        started = not ray.is_initialized()
        if started:
            try:
                ray.init(address=self.address, include_dashboard=False,
                         logging_level="WARNING")
            except Exception as exc:  # ConnectionError, ValueError … of a bad address
                raise InputError(f"--address {self.address!r}: cannot start or join a Ray "
                                 f"cluster ({one_line(exc)})") from None
        try:
            yield from self._map(ray, items, config)
        finally:
            if started:
                ray.shutdown()

    def _map(self, ray, items, config) -> Iterator[tuple[int, dict]]:
        resources = ray.cluster_resources()
        cuda = self.device == "cuda"
        units = resources.get("GPU" if cuda else "CPU", 0)
        if units <= 0:
            raise InputError(f"--device {self.device}: the Ray cluster has no "
                             f"{'GPU' if cuda else 'CPU'}")
        n = min(self.workers or max(1, int(units)), len(items))
        share = {"num_gpus": min(1.0, units / n), "num_cpus": 0} if cuda else \
            {"num_cpus": min(1.0, units / n)}
        actor_class = ray.remote(_Actor).options(max_restarts=0, **share)
        actors = [actor_class.remote(config) for _ in range(n)]
        todo = [(i, 1) for i in range(len(items))][::-1]
        running: dict = {}  # object ref → (actor slot, index, attempt)
        try:
            while todo or running:
                busy = {slot for slot, _, _ in running.values()}
                for slot in range(n):
                    if slot not in busy and todo:
                        index, attempt = todo.pop()
                        ref = actors[slot].run.remote(items[index])
                        running[ref] = (slot, index, attempt)
                ready, _ = ray.wait(list(running), num_returns=1, timeout=self.tick_s)
                if not ready:
                    yield None
                    continue
                ref = ready[0]
                slot, index, attempt = running.pop(ref)
                try:
                    yield index, {**ray.get(ref), "attempts": attempt}
                except ray.exceptions.RayTaskError as exc:  # raised inside run: no retry
                    yield index, {**died(items[index], attempt, ""), "error": one_line(exc)}
                except ray.exceptions.RayError as exc:  # the actor died
                    ray.kill(actors[slot], no_restart=True)
                    actors[slot] = actor_class.remote(config)
                    if attempt <= self.retries:
                        todo.append((index, attempt + 1))
                    else:
                        yield index, died(items[index], attempt, type(exc).__name__)
        finally:
            for actor in actors:
                ray.kill(actor, no_restart=True)
