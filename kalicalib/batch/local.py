"""``--engine local``: a pool of worker processes on this machine.

Each worker is a fresh interpreter (``spawn``) holding one :class:`~.worker.ItemWorker`,
so it loads its network once and then runs item after item, one at a time, sent over its
own pipe. A worker that dies (killed, out of memory, a crash in native code) is replaced,
and only the item it was running is tried again — ``retries`` times at most, each try
continuing from what the item had already written (``kalicalib video`` resumes).
"""

from __future__ import annotations

import multiprocessing
from collections import deque
from multiprocessing.connection import wait
from typing import Iterator

from .items import BatchItem
from .worker import ItemWorker, WorkerConfig


def _serve(conn, config: WorkerConfig) -> None:
    """A worker process: ``(index, item)`` in, ``(index, row)`` out, until ``None``."""
    worker = ItemWorker(config)
    try:
        while (task := conn.recv()) is not None:
            index, item = task
            conn.send((index, worker.run(item)))
    except (EOFError, BrokenPipeError, KeyboardInterrupt):  # the batch ended or was stopped
        return


class _Slot:
    """One worker process and the task it runs."""

    def __init__(self, context, config: WorkerConfig):
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_serve, args=(child, config), daemon=True)
        self.process.start()
        child.close()
        self.task: tuple[int, int] | None = None  # (index, attempt)

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.process.join(timeout=5)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()


class LocalEngine:
    """``workers`` processes on this machine; see the module docstring."""

    name = "local"

    def __init__(self, workers: int = 1, retries: int = 2, tick_s: float = 2.0):
        self.workers, self.retries, self.tick_s = workers, retries, tick_s

    def map(self, items: list[BatchItem], config: WorkerConfig
            ) -> Iterator[tuple[int, dict] | None]:
        """``(index, row)`` of each item as it finishes (``row["attempts"]`` set), and
        ``None`` every ``tick_s`` seconds without one (for progress)."""
        context = multiprocessing.get_context("spawn")
        todo = deque((i, 1) for i in range(len(items)))
        slots = [_Slot(context, config) for _ in range(min(self.workers, len(items)))]
        try:
            while todo or any(s.task for s in slots):
                for k, slot in enumerate(slots):
                    if slot.task is None and todo:
                        task = todo.popleft()
                        try:
                            slot.conn.send((task[0], items[task[0]]))
                            slot.task = task
                        except OSError:  # it died idle: not the item's fault
                            todo.appendleft(task)
                            slots[k] = _Slot(context, config)
                busy = [s for s in slots if s.task]
                if not busy:
                    continue
                ready = wait([s.conn for s in busy] + [s.process.sentinel for s in busy],
                             timeout=self.tick_s)
                if not ready:
                    yield None
                    continue
                for k, slot in enumerate(slots):
                    if slot.task is None or not (slot.conn in ready
                                                 or slot.process.sentinel in ready):
                        continue
                    index, attempt = slot.task
                    message = _receive(slot.conn)
                    if message is not None:
                        slot.task = None
                        yield index, {**message[1], "attempts": attempt}
                        continue
                    code = slot.process.exitcode if not slot.process.is_alive() else None
                    slot.process.join(timeout=5)
                    slots[k] = _Slot(context, config)  # the dead worker's replacement
                    if attempt <= self.retries:
                        todo.appendleft((index, attempt + 1))
                    else:
                        yield index, died(items[index], attempt,
                                          f"exit code {slot.process.exitcode or code}")
        finally:
            for slot in slots:
                slot.stop()


def _receive(conn):
    """The worker's answer, or None when its pipe broke (the worker died)."""
    try:
        return conn.recv() if conn.poll() else None
    except (EOFError, OSError):
        return None


def died(item: BatchItem, attempts: int, why: str) -> dict:
    """The row of an item whose worker died on every try."""
    return {"item": item.name, "input": item.path, "kind": item.kind, "status": "error",
            "frames": None, "seconds": None, "frames_per_s": None, "mean_confidence": None,
            "fallbacks": None, "cuts": None, "frames_this_run": 0, "attempts": attempts,
            "worker_peak_rss_mb": None,
            "error": f"its worker died on each of {attempts} tries ({why})"}
