"""Three overlapping stages in order: load in a thread, infer in the caller's, finish in a thread.

``predict`` decodes and preprocesses the next batch of images while the network reads the
current one and the previous one is post-processed and written: onnxruntime and torch release
the GIL while they compute, and so do OpenCV's decoders, so on a 2-core machine the stages
share the cores instead of waiting for each other. Items pass through each stage in input
order, so the outputs are those of running the stages one after another.
"""

from __future__ import annotations

import queue
import threading
from typing import Callable, Iterable

_DONE = object()
_POLL_S = 0.1


def pipelined(items: Iterable, load: Callable, infer: Callable, finish: Callable,
              depth: int = 2) -> None:
    """``finish(infer(load(item)))`` for every item, in order, the three stages overlapping.

    ``depth``: results waiting between two stages (bounds memory). An exception in any stage
    stops the others (the finisher completes the item it holds) and is raised here; so is a
    KeyboardInterrupt of the calling thread.
    """
    loaded: queue.Queue = queue.Queue(depth)
    inferred: queue.Queue = queue.Queue(depth)
    stop = threading.Event()
    errors: list[BaseException] = []

    def put(q: queue.Queue, value) -> bool:
        while not stop.is_set():
            try:
                q.put(value, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def get(q: queue.Queue):
        while not stop.is_set():
            try:
                return q.get(timeout=_POLL_S)
            except queue.Empty:
                continue
        return _DONE

    def loader():
        try:
            for item in items:
                if stop.is_set() or not put(loaded, load(item)):
                    return
            put(loaded, _DONE)
        except BaseException as exc:  # handed to the caller's thread
            errors.append(exc)
            stop.set()

    def finisher():
        try:
            while (value := get(inferred)) is not _DONE:
                finish(value)
        except BaseException as exc:
            errors.append(exc)
            stop.set()

    threads = [threading.Thread(target=loader, name="kalicalib-load", daemon=True),
               threading.Thread(target=finisher, name="kalicalib-finish", daemon=True)]
    for thread in threads:
        thread.start()
    try:
        while (value := get(loaded)) is not _DONE:
            if not put(inferred, infer(value)):
                break
        put(inferred, _DONE)
        while threads[1].is_alive():  # a timed join, so that Ctrl-C reaches this thread
            threads[1].join(_POLL_S)
    finally:
        stop.set()
        for thread in threads:
            thread.join()
    if errors:
        raise errors[0]


__all__ = ["pipelined"]
