"""
Worker processes that stop with the command that started them.

``kill <pid>`` (SIGTERM) on a command that trains in worker processes stops the workers the way Ctrl-C does, and a
worker whose parent is gone by other means (``kill -9``, a crash) stops within a second instead of training on
unseen: what it was training is an interrupted run, trained again when the command runs again.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterator


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises ``KeyboardInterrupt`` in the main thread (elsewhere this does nothing)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(f"stopped by signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def exit_with_parent(parent: int, poll_seconds: float = 0.5) -> None:
    """
    In a worker process: end the process as soon as its parent is gone.

    :param parent: the pid of the process that started this one, as it saw it (``os.getpid()`` there: a parent
        that died while this process was starting is noticed too)
    """

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_seconds)
        os._exit(1)  # no cleanup to wait for: the run's folder is an interrupted run

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def start_worker(parent: int, threads: int) -> None:
    """
    The start of every worker process the package spawns (runs, grid trials): stop with the parent (see
    :func:`exit_with_parent`) and train with ``threads`` torch threads, its share of the cores.
    """
    import torch as th

    exit_with_parent(parent)
    th.set_num_threads(threads)
