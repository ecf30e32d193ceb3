"""
Worker processes that stop with the command that started them: the one pool the package trains in (the runs of a
comparison, the workers of a grid search).

``kill <pid>`` (SIGTERM) on a command that trains in worker processes stops the workers the way Ctrl-C does, and a
worker whose parent is gone by other means (``kill -9``, a crash) stops within a second instead of training on
unseen: what it was training is an interrupted run, trained again when the command runs again.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator

# Workers are spawned, never forked: a forked copy of a process holding torch's or OpenMP's threads can deadlock.
SPAWN = multiprocessing.get_context("spawn")


def available_cores() -> int:
    """
    The cores the runs may use: those of this process's affinity, or fewer where ``OMP_NUM_THREADS`` says so (a
    run started beside other work, e.g. ``OMP_NUM_THREADS=1`` next to another training, must not spread its torch
    threads over cores that are busy: OpenMP's threads then spin against each other and training slows many times).
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 1
    requested = os.environ.get("OMP_NUM_THREADS", "")
    if requested.isdigit() and int(requested) > 0:
        cores = min(cores, int(requested))
    return cores


# The message of the KeyboardInterrupt that SIGTERM raises within :func:`sigterm_as_interrupt`.
SIGTERM_MESSAGE = f"stopped by signal {int(signal.SIGTERM)}"


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises ``KeyboardInterrupt`` in the main thread (elsewhere this does nothing)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(SIGTERM_MESSAGE)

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


def _start_pool_worker(parent: int, threads: int, initializer: Callable[..., None] | None, initargs: tuple) -> None:
    start_worker(parent, threads)
    if initializer is not None:
        initializer(*initargs)


def terminate_workers(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """Stop the pool's workers now, whatever they are doing (their runs are interrupted runs)."""
    if hasattr(pool, "terminate_workers"):  # Python >= 3.14
        pool.terminate_workers()
        return
    for process in list((pool._processes or {}).values()):
        process.terminate()


@contextlib.contextmanager
def worker_pool(
    workers: int, threads: int, initializer: Callable[..., None] | None = None, initargs: tuple = ()
) -> Iterator[concurrent.futures.ProcessPoolExecutor]:
    """
    A pool of ``workers`` spawned processes, each started by :func:`start_worker` with ``threads`` torch threads
    (and its BLAS and OpenMP as many), then ``initializer(*initargs)``. Leaving the block normally waits for the
    submitted work; leaving it by an exception (Ctrl-C, SIGTERM within :func:`sigterm_as_interrupt`, an error)
    cancels what has not started and stops the workers instead of waiting for them.
    """
    # Spawned processes inherit the environment: their BLAS and OpenMP read it before any code of ours runs. The
    # parent's own values come back when the pool is done.
    variables = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
    saved = {variable: os.environ.get(variable) for variable in variables}
    for variable in variables:
        os.environ.setdefault(variable, str(threads))
    try:
        with concurrent.futures.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=SPAWN,
            initializer=_start_pool_worker,
            initargs=(os.getpid(), threads, initializer, initargs),
        ) as pool:
            try:
                yield pool
            except BaseException:
                try:
                    terminate_workers(pool)  # first: shutting down forgets the pool's processes
                finally:
                    pool.shutdown(wait=False, cancel_futures=True)
                raise
    finally:
        for variable, value in saved.items():
            if value is None:
                os.environ.pop(variable, None)
            else:
                os.environ[variable] = value
