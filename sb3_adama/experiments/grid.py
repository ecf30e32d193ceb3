"""
The paper's grid search for Fixed lr (Jiang & Lu, AAMAS 2023, Section 4.1: l_c and ||l_a|| each from 0.001 to
0.01 in steps of 0.001, 100 pairs) as an Optuna study with a ``GridSampler``.

The study lives in an Optuna storage: an SQLite file by default, or any storage URL several workers (processes,
machines) share (PostgreSQL, MySQL, or a journal file ``*.log``). Each trial trains the method (``fixed`` by
default) with one pair for every seed and scores the pair by the mean of the runs' final evaluations. With an
RDB storage every running trial records a heartbeat; a trial whose worker died (killed, machine lost) goes stale,
is failed and re-queued by ``RetryHeartbeatStaleTrialCallback`` (formerly ``RetryFailedTrialCallback``), and
another worker trains it again. Finished trials are never lost, and running the command again resumes the study:
pairs that have no finished trial are trained, those whose every trial failed (an error, Ctrl-C) included.
Each worker exits when every pair has a finished trial.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import importlib.util
import itertools
import json
import logging
import math
import pathlib
import sys
import time
import warnings
from collections.abc import Sequence
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from sb3_adama.common.utils import optional_import
from sb3_adama.experiments.checkpoints import with_actor_floor
from sb3_adama.experiments.config import env_tag
from sb3_adama.experiments.processes import available_cores, sigterm_as_interrupt, worker_pool
from sb3_adama.experiments.runner import run_one
from sb3_adama.experiments.spec import RunSpec, jsonable

PARAMS = ("critic_lr", "actor_lr_norm")
PAPER_GRID = tuple(round(0.001 * k, 10) for k in range(1, 11))


def parse_grid(text: str) -> list[float]:
    """``"0.001:0.01:0.001"`` (start:stop:step, stop included) or ``"0.002,0.005,0.008"`` -> the values."""
    try:
        if ":" in text:
            start, stop, step = (float(part) for part in text.split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            count = math.floor((stop - start) / step + 1e-9) + 1
            values = [round(start + k * step, 10) for k in range(count)]
        else:
            values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ValueError(
            f"Cannot read the grid {text!r}: write start:stop:step (0.001:0.01:0.001) or a list (0.002,0.005)."
        ) from None
    if not values or any(not math.isfinite(v) or v <= 0 for v in values):
        raise ValueError(f"A grid holds learning rates > 0, got {text!r}.")
    return sorted(set(values))


@dataclasses.dataclass
class GridSearch:
    """
    One grid search: the runs of a trial are ``template`` with the pair's rates and each seed.

    :param template: the run settings (method, budget, evaluation, config arguments); seed and folder are replaced
    :param critic_lrs: the grid's l_c values
    :param actor_lr_norms: the grid's ||l_a|| values
    :param seeds: each pair is trained with every seed; its score is the mean final evaluation
    :param storage: an Optuna storage URL, or a journal file path ending in ``.log``
    :param study_name: the study's name in the storage
    :param output: trial runs go to ``output/<study_name>/lc<l_c>_la<||l_a||>/seed_<k>``
    :param heartbeat_interval: seconds between a running trial's heartbeats (RDB storages)
    :param grace_period: seconds without heartbeat after which a trial is stale (default: twice the interval)
    :param max_retry: how many times a stale trial is re-queued
    :param n_trials: trials one worker runs at most (default: until the grid is done)
    """

    template: RunSpec
    critic_lrs: Sequence[float]
    actor_lr_norms: Sequence[float]
    seeds: Sequence[int]
    storage: str
    study_name: str
    output: str
    heartbeat_interval: int = 30
    grace_period: int | None = None
    max_retry: int = 3
    n_trials: int | None = None

    @property
    def points(self) -> list[tuple[float, float]]:
        return list(itertools.product(self.critic_lrs, self.actor_lr_norms))

    def settings(self) -> dict[str, Any]:
        """What defines the study: the runs' settings but the searched rates (the config's own may change), the grid."""
        settings = {key: value for key, value in self.template.settings().items() if key != "seed"}
        for name in PARAMS:
            settings["model_kwargs"]["lr_controller_kwargs"].pop(name, None)
        grid = {"critic_lrs": self.critic_lrs, "actor_lr_norms": self.actor_lr_norms, "seeds": self.seeds}
        return jsonable({**settings, **grid})

    def run_spec(self, critic_lr: float, actor_lr_norm: float, seed: int) -> RunSpec:
        directory = (
            pathlib.Path(self.output) / self.study_name / f"lc{critic_lr:g}_la{actor_lr_norm:g}" / f"seed_{seed}"
        )
        return dataclasses.replace(
            self.template,
            seed=seed,
            directory=str(directory),
            controller_overrides={"critic_lr": critic_lr, "actor_lr_norm": actor_lr_norm},
        )


def _optuna() -> Any:
    return optional_import("optuna", "zoo", "the grid search")


def database_url(url: str) -> str:
    """
    ``postgresql://...`` for the PostgreSQL driver that is installed: SQLAlchemy reads a bare ``postgresql://`` as
    psycopg2; the ``postgres`` extra installs psycopg 3, whose URL is ``postgresql+psycopg://``.
    """
    if url.startswith("postgresql://") and importlib.util.find_spec("psycopg2") is None:
        if importlib.util.find_spec("psycopg") is None:
            raise ImportError(
                f'--storage {url!r} needs a PostgreSQL driver: pip install -e ".[postgres]" (psycopg) on every '
                "machine that runs a worker."
            )
        return "postgresql+psycopg://" + url[len("postgresql://") :]
    return url


def make_storage(
    url: str, heartbeat_interval: int | None = None, grace_period: int | None = None, max_retry: int = 3
) -> Any:
    """
    An Optuna storage for ``url``: a journal file for a path ending in ``.log`` (as rl-zoo reads ``--storage``),
    else an RDB storage (``sqlite:///path.db``, ``postgresql://...``, ``mysql://...``) with heartbeats every
    ``heartbeat_interval`` seconds and stale trials re-queued up to ``max_retry`` times.
    """
    optuna = _optuna()
    if url.endswith(".log"):
        pathlib.Path(url).parent.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(url))
    if "://" not in url:
        raise ValueError(
            f"--storage {url!r} is neither an Optuna storage URL (sqlite:///grid.db, postgresql://user@host/db, "
            "mysql://...) nor a journal file path ending in .log."
        )
    url = database_url(url)
    engine_kwargs: dict[str, Any] = {}
    if url.startswith("sqlite:///"):
        pathlib.Path(url[len("sqlite:///") :]).parent.mkdir(parents=True, exist_ok=True)
        # Several workers share the file: wait for its lock instead of failing at once.
        engine_kwargs["connect_args"] = {"timeout": 60}
    kwargs: dict[str, Any] = {"engine_kwargs": engine_kwargs}
    if heartbeat_interval is not None:
        retry = (
            getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None)
            or optuna.storages.RetryFailedTrialCallback
        )
        with warnings.catch_warnings():
            # Optuna marks its heartbeat as experimental (since 2.8); it is what makes a dead worker's trial retried.
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            callback = retry(max_retry=max_retry)
        # Optuna < 4.9 names the callback failed_trial_callback.
        callback_name = (
            "heartbeat_stale_trial_callback"
            if hasattr(optuna.storages, "RetryHeartbeatStaleTrialCallback")
            else "failed_trial_callback"
        )
        kwargs.update({"heartbeat_interval": heartbeat_interval, "grace_period": grace_period, callback_name: callback})
    from sqlalchemy.exc import ArgumentError, NoSuchModuleError, SQLAlchemyError


    def connect() -> Any:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(url, **kwargs)

    # Workers starting together race to create the tables of a new database: the losers try again, up to ten
    # times in all; the last try's error is the one raised.
    for attempt in range(1, 10):
        try:
            return _locked_from_the_start(connect())
        except (ArgumentError, NoSuchModuleError) as error:  # not a URL a database engine takes: no retry helps
            raise ValueError(
                f"--storage {url!r} is not a storage Optuna can open ({error}): give sqlite:///grid.db, "
                "postgresql://user@host/db, mysql://..., or a journal file path ending in .log."
            ) from None
        except SQLAlchemyError:
            time.sleep(0.2 * attempt)
    try:
        return _locked_from_the_start(connect())
    except SQLAlchemyError as error:
        raise ValueError(
            f"--storage {url!r} cannot be opened ({type(error).__name__}: {getattr(error, 'orig', None) or error}): "
            "check that its database server is running and reachable, or give another --storage."
        ) from None


def _locked_from_the_start(storage: Any) -> Any:
    """
    Make each transaction on a SQLite storage take the database's write lock when it begins (``BEGIN IMMEDIATE``),
    and return the storage. Python's sqlite3 begins a transaction only at its first write, so Optuna's read-then-set
    of a queued trial's state was not atomic: two workers could both read a re-queued trial as WAITING and both mark
    it RUNNING, train the same pair twice, and the second to finish failed to tell it ("Cannot tell a COMPLETE
    trial."). PostgreSQL and MySQL lock the row Optuna reads for update, and need nothing.
    """
    from sqlalchemy import event

    engine = storage.engine
    if engine.dialect.name != "sqlite":
        return storage

    @event.listens_for(engine, "connect")
    def _no_implicit_begin(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # sqlite3 leaves BEGIN to the listener below

    @event.listens_for(engine, "begin")
    def _begin_immediate(connection: Any) -> None:
        connection.exec_driver_sql("BEGIN IMMEDIATE")

    engine.dispose()  # connections opened before the listeners are opened again with them
    return storage


def _key(critic_lr: float, actor_lr_norm: float) -> tuple[float, float]:
    return round(float(critic_lr), 12), round(float(actor_lr_norm), 12)


@dataclasses.dataclass
class GridStatus:
    """Where a grid search stands: pairs by the states of their trials, and the trials waiting or running."""

    n_points: int
    complete: set[tuple[float, float]]
    unstarted: set[tuple[float, float]]
    failed_only: set[tuple[float, float]]
    n_waiting: int
    n_running: int

    @property
    def finished(self) -> bool:
        """Every pair has a finished (complete) trial."""
        return len(self.complete) == self.n_points


def grid_status(study: Any, points: Sequence[tuple[float, float]]) -> GridStatus:
    """Which pairs have a finished trial, which none at all, which only failed ones; how many trials wait or run."""
    states = _optuna().trial.TrialState
    by_point: dict[tuple[float, float], list[Any]] = {_key(*p): [] for p in points}
    n_waiting = n_running = 0
    for trial in study.get_trials(deepcopy=False):
        n_waiting += trial.state == states.WAITING
        n_running += trial.state == states.RUNNING
        if all(name in trial.params for name in PARAMS):
            key = _key(trial.params["critic_lr"], trial.params["actor_lr_norm"])
            if key in by_point:
                by_point[key].append(trial.state)
    complete = {key for key, s in by_point.items() if states.COMPLETE in s}
    unstarted = {key for key, s in by_point.items() if not s}
    failed_only = {
        key for key, s in by_point.items() if s and all(state in (states.FAIL, states.PRUNED) for state in s)
    }
    return GridStatus(len(by_point), complete, unstarted, failed_only, n_waiting, n_running)


def open_study(search: GridSearch, heartbeat: bool = True) -> Any:
    """Create the study, or load it and check that it is this grid search (the same settings)."""
    optuna = _optuna()
    storage = make_storage(
        search.storage, search.heartbeat_interval if heartbeat else None, search.grace_period, search.max_retry
    )
    sampler = optuna.samplers.GridSampler(
        {"critic_lr": list(search.critic_lrs), "actor_lr_norm": list(search.actor_lr_norms)}, seed=0
    )
    study = optuna.create_study(
        storage=storage, study_name=search.study_name, sampler=sampler, direction="maximize", load_if_exists=True
    )
    settings = search.settings()
    stored = study.user_attrs.get("sb3_adama_grid")
    # Recorded without an actor_floor: recorded while eq. (1) as written was AdaMa's default.
    before = None if stored is None else with_actor_floor(json.loads(stored), 0.0)
    if before is None:
        study.set_user_attr("sb3_adama_grid", json.dumps(settings))
    elif before != settings:
        keys = sorted(key for key in set(before) | set(settings) if before.get(key) != settings.get(key))
        raise ValueError(
            f"The study {search.study_name!r} in {search.storage} is a grid search with other settings "
            f"({', '.join(keys)}): "
            "pass the same settings to resume it, or another --study-name."
        )
    return study


def record_first_heartbeat(trial: Any) -> bool:
    """
    Record the trial's heartbeat now, when its storage keeps heartbeats, and say whether it did. A trial without any
    heartbeat is never stale: a worker killed before Optuna's heartbeat thread first wrote would leave its trial
    running forever, never re-queued, and the other workers waiting for it. (A study's storage is Optuna's cache
    around the RDB storage, which has ``get_heartbeat_interval()`` but no ``heartbeat_interval`` attribute.)
    """
    storage = trial.study._storage
    get_interval = getattr(storage, "get_heartbeat_interval", None)
    if get_interval is None or not get_interval() or not hasattr(storage, "record_heartbeat"):
        return False
    storage.record_heartbeat(trial._trial_id)
    return True


def _objective(search: GridSearch) -> Any:
    def objective(trial: Any) -> float:
        objective.trial_id = trial._trial_id  # for `work`, should the trial be failed as stale under this worker
        critic_lr = trial.suggest_float("critic_lr", min(search.critic_lrs), max(search.critic_lrs))
        actor_lr_norm = trial.suggest_float("actor_lr_norm", min(search.actor_lr_norms), max(search.actor_lr_norms))
        record_first_heartbeat(trial)
        print(f"trial {trial.number} started: critic_lr={critic_lr:g} actor_lr_norm={actor_lr_norm:g}", flush=True)
        # A trial re-queued while its first worker still trains it waits for that worker's run (it may only have
        # missed heartbeats) instead of training the same run twice.
        summaries = [run_one(search.run_spec(critic_lr, actor_lr_norm, seed), wait=True) for seed in search.seeds]
        score = sum(s["final_mean_return"] for s in summaries) / len(summaries)
        trial.set_user_attr("final_mean_returns", [s["final_mean_return"] for s in summaries])
        trial.set_user_attr("timesteps", sum(s["timesteps"] for s in summaries))
        trial.set_user_attr("episodes", sum(s["episodes"] for s in summaries))
        trial.set_user_attr("wall_time_s", round(sum(s["wall_time_s"] for s in summaries), 2))
        print(
            f"trial {trial.number} finished: critic_lr={critic_lr:g} actor_lr_norm={actor_lr_norm:g} score={score:.4g}",
            flush=True,
        )
        return score

    return objective


class _QuietInterrupt(logging.Filter):
    """
    Drops Optuna's report of a trial stopped by Ctrl-C (or ``kill``): a warning with the training loop's traceback,
    then "failed with value None". The command says itself that it was interrupted, and how to resume.
    """

    def __init__(self) -> None:
        super().__init__()
        self.trial: str | None = None

    def filter(self, record: logging.LogRecord) -> bool:
        exc_info = record.exc_info
        if exc_info and isinstance(exc_info, tuple) and exc_info[0] and issubclass(exc_info[0], KeyboardInterrupt):
            self.trial = record.getMessage().split(" failed", 1)[0]  # "Trial 3"
            return False
        return not (self.trial and record.getMessage() == f"{self.trial} failed with value None.")


_QUIET_INTERRUPT = _QuietInterrupt()


def work(search: GridSearch, progress_bar: bool = True) -> GridStatus:
    """
    One worker: train trials until every pair of the grid has a finished trial (or ``n_trials`` are done), then
    return the grid's status. While the only unfinished pairs run in other workers it waits, so that it can train
    again a trial whose worker died.
    """
    from tqdm import tqdm

    optuna = _optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    optimize_logger = logging.getLogger("optuna.study._optimize")
    if _QUIET_INTERRUPT not in optimize_logger.filters:
        optimize_logger.addFilter(_QUIET_INTERRUPT)
    study = open_study(search)
    points = search.points
    objective = _objective(search)
    heartbeat = not search.storage.endswith(".log")
    requeued: set[tuple[float, float]] = set()
    n_trials = 0
    status = grid_status(study, points)
    bar = tqdm(
        total=len(points),
        initial=len(status.complete),
        unit="pair",
        desc=search.study_name,
        disable=not progress_bar,
        file=sys.stderr,
    )
    try:
        while not status.finished and (search.n_trials is None or n_trials < search.n_trials):
            if status.unstarted or status.n_waiting:
                # One trial at a time, so that a pair is trained twice only when two workers race for the last one.
                objective.trial_id = None
                try:
                    study.optimize(objective, n_trials=1, catch=(Exception,), gc_after_trial=True)
                except (optuna.exceptions.UpdateFinishedTrialError, ValueError):
                    if not _taken_over(study, objective.trial_id):
                        raise
                    # This worker's heartbeats were late (a stalled or overloaded machine): another worker failed
                    # its trial as stale and re-queued the pair. The runs are saved; the re-queued trial reads them.
                    taken = study._storage.get_trial(objective.trial_id)
                    print(
                        f"trial {taken.number} was failed as stale while this worker trained it (its heartbeats were "
                        "late); its re-queued trial takes the saved runs"
                        if taken.state == optuna.trial.TrialState.FAIL
                        else f"trial {taken.number} was finished by another worker while this one trained it: its "
                        "runs are saved",
                        file=sys.stderr,
                        flush=True,
                    )
                n_trials += 1
            elif status.failed_only - requeued:
                for key in sorted(status.failed_only - requeued):
                    study.enqueue_trial(dict(zip(PARAMS, key)))
                    requeued.add(key)
            elif status.n_running and heartbeat:
                # Another worker's trial: it finishes, or its heartbeat stops and it is failed and re-queued.
                time.sleep(search.heartbeat_interval)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                    optuna.storages.fail_stale_trials(study)
            else:
                break
            status = grid_status(study, points)
            bar.update(len(status.complete) - bar.n)
    finally:
        bar.close()
    if not status.finished and status.n_running and not heartbeat:
        print(
            f"{status.n_running} trial(s) still running: a journal storage has no heartbeat, so the trial of a "
            "worker that died stays running. Once no worker is alive, rerun with --requeue-running to train it again.",
            file=sys.stderr,
        )
    return status


def _taken_over(study: Any, trial_id: int | None) -> bool:
    """
    Whether this worker's trial ``trial_id`` was finished by someone else before it could tell: failed as stale
    (its heartbeats late), or completed (by a worker that took the same queued trial, as two could on SQLite before
    its transactions took the lock at their start; kept for storages that may still let them).
    """
    if trial_id is None:
        return False
    return study._storage.get_trial(trial_id).state.is_finished()


def requeue_running(search: GridSearch) -> int:
    """Fail every running trial and queue its pair again (for storages without heartbeat, when no worker is alive)."""
    optuna = _optuna()
    study = open_study(search, heartbeat=False)
    count = 0
    for trial in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(trial.number, state=optuna.trial.TrialState.FAIL)
        if all(name in trial.params for name in PARAMS):
            study.enqueue_trial({name: trial.params[name] for name in PARAMS})
        count += 1
    return count


def _work_quietly(search: GridSearch) -> None:
    work(search, progress_bar=False)


def run_grid(search: GridSearch, workers: int = 1, progress_bar: bool = True) -> GridStatus:
    """
    Run the grid search with ``workers`` processes on this machine (one: in this process), each with
    ``cores // workers`` torch threads; more workers, here or on other machines, may join through the same storage.

    :return: the grid's status once this machine's workers are done
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}.")
    open_study(search)  # created (and checked) once, before the workers race for it
    if workers == 1:
        return work(search, progress_bar)
    from tqdm import tqdm

    study = open_study(search, heartbeat=False)
    bar = tqdm(total=len(search.points), unit="pair", desc=search.study_name, disable=not progress_bar, file=sys.stderr)
    threads = max(1, available_cores() // workers)
    restarts = 0
    try:
        while True:
            # `kill <pid>` stops the workers too, as Ctrl-C does.
            with sigterm_as_interrupt(), worker_pool(workers, threads) as pool:
                futures = [pool.submit(_work_quietly, search) for _ in range(workers)]
                while not all(future.done() for future in futures):
                    concurrent.futures.wait(futures, timeout=2.0)
                    bar.update(len(grid_status(study, search.points).complete) - bar.n)
            errors = [future.exception() for future in futures if future.exception() is not None]
            broken = [error for error in errors if isinstance(error, BrokenProcessPool)]
            if not broken or grid_status(study, search.points).finished or restarts >= search.max_retry:
                break
            # A worker died (killed, out of memory) and took the pool with it: the others' trials stopped too. Their
            # trials go stale and are trained again (their runs continue from their checkpoints) by new workers.
            restarts += 1
            print(
                f"a grid worker died ({broken[0]}); starting {workers} new workers ({restarts} of at most "
                f"{search.max_retry} restarts)",
                file=sys.stderr,
                flush=True,
            )
    finally:
        bar.close()
    if errors:
        unique = {f"{type(error).__name__}: {error}": error for error in errors}  # one line per distinct error
        reasons = "; ".join(unique)
        raise RuntimeError(f"{len(errors)} grid worker(s) failed ({reasons}); rerun the command to resume.")
    return grid_status(study, search.points)


def best_pair(study: Any) -> tuple[float, float, float]:
    """The best finished trial's (critic_lr, actor_lr_norm, score)."""
    trial = study.best_trial
    return trial.params["critic_lr"], trial.params["actor_lr_norm"], float(trial.value)


def write_trials_csv(study: Any, path: pathlib.Path) -> None:
    """One row per trial: number, state, the pair, the score, the training cost."""
    import csv

    path.parent.mkdir(parents=True, exist_ok=True)
    fields = ("number", "state", "critic_lr", "actor_lr_norm", "score", "timesteps", "episodes", "wall_time_s")
    with path.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(fields)
        for trial in study.get_trials(deepcopy=False):
            writer.writerow(
                [
                    trial.number,
                    trial.state.name,
                    trial.params.get("critic_lr"),
                    trial.params.get("actor_lr_norm"),
                    trial.value,
                    trial.user_attrs.get("timesteps"),
                    trial.user_attrs.get("episodes"),
                    trial.user_attrs.get("wall_time_s"),
                ]
            )


def default_study_name(algo: str, env_id: str, method: str) -> str:
    return f"{algo}-{env_tag(env_id)}-{method}-grid"
