"""
Multi-seed method comparisons: every (env, method, seed) run trained once, in parallel worker processes, resumable.

A run lives in ``OUTPUT/<algo>/<env>/<method>/seed_<k>/``:

- ``config.json``: everything it was trained from (constructor arguments, budget, evaluation settings, versions)
- ``tb/``: its tensorboard log (SB3's ``train/...``, ``rollout/...``, ``eval/mean_reward`` and, from
  ``LearningRateLogger``, ``lr/...`` and ``adama/...`` at every gradient step)
- ``evaluations.csv``: the periodic deterministic evaluations (mean team return over the evaluation episodes)
- ``progress.json``: at every evaluation, the env steps done, steps per second, the latest evaluation return and
  an estimate of the time left (null until the process has a rate: at the start, and where it continues a checkpoint)
- ``checkpoint/`` (and ``checkpoint.prev/``) while it trains: every ``checkpoint_freq`` env steps, everything to
  continue from (:mod:`sb3_adama.experiments.checkpoints`); removed once the run is finished; and
  ``checkpoint.portable/`` where ``python -m sb3_adama.experiments portable`` made one: a small copy that another
  machine continues from (its replay buffer rebuilt from the recorded actions)
- ``model.zip``: the final model
- ``done.json``: its summary, written last: a run with it is finished and never trained again; a run folder
  without it is an interrupted run: when the command runs again it continues from its last good checkpoint (and
  gives the same evaluations and final model as a run straight through), or, without one, starts again (unless the
  folder holds a finished run's ``model.zip``: a lost ``done.json``, refused).

``OUTPUT/results.csv`` (every evaluation of every finished run) and ``OUTPUT/summary.csv`` (one line per finished
run) are rebuilt from those files whenever a run finishes.

This module trains: :func:`run_one` (one run, continued from its checkpoint) and :func:`run_experiments` (many, in
worker processes). What a run is and how a comparison's runs are planned is :mod:`~sb3_adama.experiments.spec`; what
a run records, :mod:`~sb3_adama.experiments.recording`; its checkpoints, :mod:`~sb3_adama.experiments.checkpoints`.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import json
import os
import pathlib
import queue
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_adama.envs.registry import is_mpe, make_env
from sb3_adama.experiments.checkpoints import (
    ReplayableEnv,
    find_checkpoint,
    load_buffer,
    remove_checkpoints,
    replay_buffer,
    restore_env,
    write_checkpoint,
)
from sb3_adama.experiments.config import algorithm_class, with_action_noise
from sb3_adama.experiments.processes import (  # noqa: F401  (available_cores is also imported from here)
    SPAWN,
    available_cores,
    sigterm_as_interrupt,
    worker_pool,
)
from sb3_adama.experiments.recording import (  # noqa: F401  (the results files' fields, also imported from here)
    EVALUATION_FIELDS,
    RESULT_FIELDS,
    SUMMARY_FIELDS,
    EvaluationRecorder,
    ProgressReporter,
    collect_results,
    read_summary,
    write_atomic,
)
from sb3_adama.experiments.spec import (  # noqa: F401
    DEFAULT_CHECKPOINT_FREQ,
    RunSpec,
    check_finished,
    config_settings,
    finished_without_summary,
    plan_runs,
    settings_differ,
)
from sb3_adama.version import __version__

# Evaluation episodes start from the same states for every method and seed of a comparison.
EVAL_SEED = 1_000_000


def package_versions() -> dict[str, str]:
    """The installed versions of the packages a run's envs and training come from (those that are installed)."""
    import importlib.metadata

    versions = {}
    for package in ("stable-baselines3", "gymnasium", "pettingzoo", "mpe2", "mujoco", "gymnasium-robotics", "numpy"):
        try:
            versions[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            pass
    return versions


def _make_env(spec: RunSpec, n_envs: int, seed: int) -> VecEnv:
    return make_env(spec.env_id, n_envs, seed, dict(spec.env_kwargs))


def _new_model(spec: RunSpec, env: VecEnv, device: str, tensorboard_log: str | None = None) -> Any:
    """The run's model, untrained, on ``env``: its algorithm with its constructor arguments and action noise."""
    kwargs = with_action_noise(spec.constructor_kwargs(), int(np.prod(env.action_space.shape)))
    return algorithm_class(spec.algo)(
        env=env, tensorboard_log=tensorboard_log, seed=spec.seed, device=device, verbose=0, **kwargs
    )


def check_constructible(specs: Sequence[RunSpec]) -> None:
    """
    Build the model of every distinct setting of ``specs`` once (seeds aside), before any run starts or any folder
    is compared or written: a typo in a hyperparameter or a controller argument is then one ``ValueError`` naming
    the run, not a traceback from a worker after the runs' folders were made. A budget that ends before learning
    starts is warned about on stderr.
    """
    checked = set()
    for spec in specs:
        settings = spec.settings()
        settings.pop("seed")
        key = json.dumps(settings, sort_keys=True)
        if key in checked:
            continue
        checked.add(key)
        env = _make_env(spec, 1, spec.seed)
        try:
            model = _new_model(spec, env, device="cpu")
        except (TypeError, ValueError, AssertionError) as error:
            raise ValueError(f"{spec.name}: {spec.algo.upper()} refuses these settings: {error}") from error
        finally:
            env.close()
        if spec.timesteps <= model.learning_starts:
            print(
                f"warning: {spec.name}: its budget of {spec.timesteps:,} env steps ends before learning starts "
                f"(learning_starts={model.learning_starts:,}): it will take no gradient step, and its results are "
                "an untrained policy's. Give more --timesteps, or a smaller learning_starts (--hyperparams).",
                file=sys.stderr,
            )


class RunBusyError(RuntimeError):
    """The run is being trained by another process (another command on the same output folder)."""


@contextlib.contextmanager
def _training_lock(spec: RunSpec, wait: bool = False):
    """
    Hold the run's lock while training it: yields None when it is ours, else the holder's pid as it wrote it
    (with ``wait``, it blocks until the holder lets go, and is then ours).
    The lock file lies beside the run's folder (``.seed_0.lock``), so that starting the run again, which deletes
    the folder, keeps it; the operating system releases it when its process ends, however it ends. Without POSIX
    locks (Windows), nothing guards the run.
    """
    try:
        import fcntl
    except ImportError:
        yield None
        return
    path = spec.path.parent / f".{spec.path.name}.lock"
    while True:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a+") as file:
            try:
                fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                file.seek(0)
                holder = file.read().strip() or "unknown"
                if not wait:
                    yield holder
                    return
                print(f"{spec.name}: waiting for process {holder}, which is training it", file=sys.stderr, flush=True)
                fcntl.flock(file, fcntl.LOCK_EX)
            try:
                if not path.exists() or os.stat(path).st_ino != os.fstat(file.fileno()).st_ino:
                    continue  # the file was deleted (with its folder) after we opened it: lock the one there now
                file.seek(0)
                file.truncate()
                file.write(str(os.getpid()))
                file.flush()
                yield None
                return
            finally:
                fcntl.flock(file, fcntl.LOCK_UN)


def run_one(
    spec: RunSpec, report: Callable[..., None] | None = None, wait: bool = False
) -> dict[str, Any]:
    """
    Train one run, unless it is finished: then return its summary. An interrupted run continues from its last
    good checkpoint (it says so on stderr, and why it passed over a checkpoint it could not use); without one, its
    folder is deleted and it starts again. A run that another process is training (two commands on one output
    folder) raises :class:`RunBusyError` and is left to it, unless ``wait``.

    :param spec: the run
    :param report: called with increments of env steps and the latest evaluation return while training (for a
        progress bar); a continued run's steps before its checkpoint come first, with ``continued=True``
    :param wait: when another process trains the run, wait for it to let go, then return the run's summary if it
        finished, else go on from its last checkpoint (a grid's re-queued trial, whose first worker may still be at
        it)
    :return: the run's summary (what ``done.json`` holds)
    """
    if spec.is_done():
        return _finished_summary(spec)
    with _training_lock(spec, wait) as holder:
        if holder is not None:
            raise RunBusyError(f"{spec.name} is being trained by another process (pid {holder}): left to it")
        if spec.is_done():  # finished by another process while this one waited for the lock
            return _finished_summary(spec)
        # Another command on the same output may have begun the run since this one checked its settings.
        differ = settings_differ(spec)
        if differ:
            raise ValueError(
                f"{spec.path} was begun with other settings ({', '.join(differ)}), by another command on this output: "
                "its checkpoints are kept. Rerun with its settings (its config.json, or its checkpoints' state.json "
                "where that is lost), or use another --output (a grid search: another --study-name)."
            )
        why = finished_without_summary(spec)
        if why is not None:
            raise ValueError(
                f"{spec.path} holds a finished run ({why}) whose done.json is gone: put done.json back, or delete "
                "the folder to train the run again."
            )
        return _train(spec, report)


def _finished_summary(spec: RunSpec) -> dict[str, Any]:
    """A finished run's summary, after checking it was trained with ``spec``'s settings (another command's may not)."""
    differ = settings_differ(spec)
    if differ:
        raise ValueError(
            f"{spec.path} was finished with other settings ({', '.join(differ)}), by another command on this "
            "output: it is kept as it is. Use another --output for these settings (a grid search: another "
            "--study-name)."
        )
    return read_summary(spec.path)


def _train(spec: RunSpec, report: Callable[..., None] | None) -> dict[str, Any]:
    """:func:`run_one`'s training, under the run's lock."""
    settings = spec.settings()
    checkpoint = None
    if spec.path.exists():
        checkpoint, reasons = find_checkpoint(spec.path, settings)
        for reason in reasons:
            print(f"{spec.name}: {reason}", file=sys.stderr)
        if checkpoint is not None:
            print(
                f"{spec.name}: continuing from {checkpoint.num_timesteps:,} of {spec.timesteps:,} steps"
                + (f" ({checkpoint.path.name}/)" if reasons else ""),
                file=sys.stderr,
            )
        elif reasons:
            print(f"{spec.name}: starting again from scratch", file=sys.stderr)
        elif any(spec.path.iterdir()):
            print(f"{spec.name}: no checkpoint to continue from: starting again from scratch", file=sys.stderr)
    if checkpoint is None:
        shutil.rmtree(spec.path, ignore_errors=True)
        spec.path.mkdir(parents=True)
    if checkpoint is None or config_settings(spec.path) is None:
        # A run continued after its config.json was lost gets it back (its checkpoint was of these settings).
        config = {"settings": settings, "sb3_adama": __version__, "torch": th.__version__, **package_versions()}
        write_atomic(spec.path / "config.json", json.dumps(config, indent=2))

    # Every copy of a DummyVecEnv replays from a seed and its episode's actions, so that a checkpoint restores it.
    env = make_env(spec.env_id, spec.n_envs, spec.seed, dict(spec.env_kwargs), wrapper=ReplayableEnv)
    # The MPE scenarios run every evaluation episode at once, one per copy of a batched env.
    eval_env = _make_env(spec, spec.eval_episodes if is_mpe(spec.env_id) else 1, EVAL_SEED)
    from sb3_adama.common.callbacks import LearningRateLogger

    # The run's own folder, also for a run continued in another place (a model keeps the path it was made with).
    tb_log = str(spec.path / "tb") if spec.tensorboard else None
    if checkpoint is None:
        model = _new_model(spec, env, spec.device, tb_log)
    elif checkpoint.portable:
        # The buffer is rebuilt by stepping the new env through the recorded actions, which also puts the env where
        # the checkpoint's was.
        model = algorithm_class(spec.algo).load(
            checkpoint.path / "model.zip", env=env, device=spec.device, force_reset=False, tensorboard_log=tb_log
        )
        differ = replay_buffer(model, env, checkpoint, spec.seed)
        if differ:
            print(
                f"{spec.name}: the replayed transitions differ from the recorded ones ({', '.join(differ)}): this "
                "machine rounds the env's arithmetic otherwise. Training goes on from the replayed ones, no longer "
                "bit for bit the run that was checkpointed.",
                file=sys.stderr,
            )
    else:
        env = restore_env(env, _read_pickle(checkpoint.path / "env.pkl"))
        model = algorithm_class(spec.algo).load(
            checkpoint.path / "model.zip", env=env, device=spec.device, force_reset=False, tensorboard_log=tb_log
        )
        load_buffer(model.replay_buffer, checkpoint.path / "buffer.npz")
    record = checkpoint.state["record"] if checkpoint is not None else None
    recorder = EvaluationRecorder(
        eval_env, spec.eval_freq, spec.eval_episodes, spec.path / "evaluations.csv", EVAL_SEED, spec.timesteps, record
    )
    callbacks: list[BaseCallback] = [recorder]
    if spec.tensorboard:
        callbacks.append(LearningRateLogger(log_freq=spec.log_freq))
    if report is not None:
        callbacks.append(ProgressReporter(report, spec.timesteps // 100, recorder))
    # Training in pieces that end at the checkpoints: learn() loops while the env steps are below its target, so
    # pieces with targets rising to the budget run the very loop one call would (checkpoints change no result).
    first = checkpoint is None
    while first or model.num_timesteps < spec.timesteps:
        target = spec.timesteps
        if spec.checkpoint_freq > 0:
            target = min(target, (model.num_timesteps // spec.checkpoint_freq + 1) * spec.checkpoint_freq)
        model.learn(
            target - (0 if first else model.num_timesteps),
            callback=callbacks,
            tb_log_name=spec.method,
            reset_num_timesteps=first,
        )
        first = False
        if spec.checkpoint_freq > 0 and model.num_timesteps < spec.timesteps:
            write_checkpoint(spec.path, model, env, recorder.state(), settings)
    recorder.final_evaluation()
    wall_time = recorder.elapsed()
    if spec.save_model:
        model.save(spec.path / "model.zip")
    env.close()
    eval_env.close()

    final, returns = recorder.records[-1], [record["mean_return"] for record in recorder.records]
    summary = {
        "algo": spec.algo,
        "env": spec.env_id,
        "method": spec.method,
        "seed": spec.seed,
        "timesteps": int(model.num_timesteps),
        "episodes": recorder.episodes,
        "n_updates": int(model._n_updates),
        "final_mean_return": final["mean_return"],
        "final_std_return": final["std_return"],
        "best_mean_return": max(returns),
        "wall_time_s": round(wall_time, 2),
    }
    write_atomic(spec.path / "done.json", json.dumps(summary, indent=2))
    remove_checkpoints(spec.path)
    return summary


def _read_pickle(path: pathlib.Path) -> Any:
    import cloudpickle

    with path.open("rb") as file:
        return cloudpickle.load(file)


# ---------------------------------------------------------------------------------------------- many runs


_progress: Any = None  # in a worker process: the queue its runs report env steps to


def _init_worker(progress: Any) -> None:
    global _progress
    _progress = progress


def _run_in_worker(spec: RunSpec, index: int) -> dict[str, Any]:
    return run_one(spec, report=lambda steps, latest, continued=False: _progress.put((index, steps, latest, continued)))


def check_output_folder(output: str | pathlib.Path) -> None:
    """A ``ValueError`` before anything trains unless ``output`` is (or can be made) a folder one can write to."""
    path = pathlib.Path(output)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write_check_"):
            pass
    except OSError as error:
        raise ValueError(
            f"The output {str(path)!r} is not a folder the runs can be written to ({error.strerror or error}): "
            "give --output a folder of your own (it is made if missing)."
        ) from None


# Said once by a one-worker command that meets a run another process trains, when nothing capped its threads.
_SHARED_CORES_WARNING = (
    "warning: {name} is being trained by another process on this output, and this command's runs use torch "
    "threads on all {cores} cores beside it: two trainings spreading their threads over the same cores slow each "
    "other many times. Start each with OMP_NUM_THREADS=<its share of the cores> (two commands on two cores: "
    "OMP_NUM_THREADS=1), or run them as one command with --workers."
)


def run_experiments(
    specs: Sequence[RunSpec],
    output: str | pathlib.Path,
    workers: int | None = None,
    progress_bar: bool = True,
) -> list[dict[str, Any]]:
    """
    Train every run that is not finished, ``workers`` at a time, each in its own process with
    ``cores // workers`` torch threads (one with ``workers=1``: in this process), then rebuild the results files.

    :param specs: the runs (see :func:`plan_runs`)
    :param output: the folder holding ``results.csv`` and ``summary.csv``
    :param workers: processes training at once (default: one per available core)
    :param progress_bar: show a progress bar of env steps over all runs
    :return: the summaries of the runs finished, in the order of ``specs``; raises ``RuntimeError`` at the end
        if some runs failed (the others are kept), and ``ValueError`` before training anything if a setting's model
        cannot be built (:func:`check_constructible`)
    """
    from tqdm import tqdm

    cores = available_cores()
    workers = cores if workers is None else workers
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}.")
    check_constructible(specs)
    check_finished(specs)
    check_output_folder(output)
    threads = max(1, cores // workers)
    pending = [(i, spec) for i, spec in enumerate(specs) if not spec.is_done()]
    summaries: dict[int, dict[str, Any]] = {}
    failures: list[tuple[RunSpec, BaseException]] = []
    busy_runs: list[str] = []
    bar = tqdm(
        total=sum(spec.timesteps for _, spec in pending),
        unit="step",
        unit_scale=True,
        disable=not progress_bar or not pending,
        desc=f"{len(pending)} of {len(specs)} runs to train",
        file=sys.stderr,
    )

    def finished(index: int, summary: dict[str, Any]) -> None:
        summaries[index] = summary
        try:
            collect_results(output)
        except ValueError:
            pass  # a damaged record of another run: the files are rebuilt at the end, where it is said which
        bar.set_postfix_str(f"done: {specs[index].name} ({summary['final_mean_return']:.3g})")

    try:
        with sigterm_as_interrupt():  # `kill <pid>` stops like Ctrl-C: the workers with it
            if workers == 1 or len(pending) <= 1:
                # One run at a time: it gets every core.
                previous = th.get_num_threads()
                th.set_num_threads(cores)
                try:
                    for index, spec in pending:
                        try:
                            finished(index, run_one(spec, report=_progress_report(bar, spec.name)))
                        except RunBusyError as busy:
                            if not busy_runs and cores > 1 and not os.environ.get("OMP_NUM_THREADS"):
                                print(_SHARED_CORES_WARNING.format(name=spec.name, cores=cores), file=sys.stderr)
                            busy_runs.append(str(busy))
                        except Exception as error:  # noqa: BLE001  (the other runs go on; reported at the end)
                            failures.append((spec, error))
                finally:
                    th.set_num_threads(previous)
            else:
                _run_in_pool(specs, pending, workers, threads, bar, finished, failures, busy_runs)
    except KeyboardInterrupt:
        bar.close()
        print(
            f"Interrupted: {len(summaries)} run(s) finished in this call. Run the same command again to resume: "
            "unfinished runs continue from their last checkpoint (or start again without one).",
            file=sys.stderr,
        )
        raise
    bar.close()
    damaged = None
    try:
        collect_results(output)
    except ValueError as error:  # a finished run's record is damaged: the results files are left as they were
        damaged = error
    for message in busy_runs:
        print(message, file=sys.stderr)
    if failures:
        lines = "\n".join(f"  {spec.name}: {type(error).__name__}: {error}" for spec, error in failures)
        if damaged is not None:
            lines += f"\n  and the results files were not rebuilt: {damaged}"
        raise RuntimeError(f"{len(failures)} run(s) failed (the others are kept; rerun to retry them):\n{lines}")
    if damaged is not None:
        raise damaged
    for index, spec in enumerate(specs):
        if index not in summaries and spec.is_done():
            summaries[index] = read_summary(spec.path)
    return [summaries[i] for i in sorted(summaries)]


def _run_in_pool(
    specs: Sequence[RunSpec],
    pending: list[tuple[int, RunSpec]],
    workers: int,
    threads: int,
    bar: Any,
    finished: Callable[[int, dict[str, Any]], None],
    failures: list[tuple[RunSpec, BaseException]],
    busy_runs: list[str],
) -> None:
    progress = SPAWN.Queue()
    with worker_pool(workers, threads, _init_worker, (progress,)) as pool:
        futures = {pool.submit(_run_in_worker, spec, index): index for index, spec in pending}
        while futures:
            done, _ = concurrent.futures.wait(futures, timeout=0.5, return_when="FIRST_COMPLETED")
            _drain(progress, bar, specs)
            for future in done:
                index = futures.pop(future)
                try:
                    finished(index, future.result())
                except RunBusyError as busy:
                    busy_runs.append(str(busy))
                except Exception as error:  # noqa: BLE001
                    failures.append((specs[index], error))
        _drain(progress, bar, specs)


def _progress_report(bar: Any, name: str) -> Callable[..., None]:
    """
    A run's report to the progress bar: its env steps (the bar's rate and time left follow), its latest return. The
    steps a continued run trained before its checkpoint (``continued``) move the bar without entering its rate.
    """

    def report(steps: int, latest: float | None, continued: bool = False) -> None:
        if bar.disable:  # --no-progress-bar: a disabled tqdm keeps no counts
            return
        if continued:
            # tqdm's rate counts from `initial` and from the last printed count: both move with the bar.
            bar.initial += steps
            bar.last_print_n += steps
            bar.n += steps
            bar.refresh()
        else:
            bar.update(steps)
        if latest is not None:
            bar.set_postfix_str(f"{name}: eval {latest:.4g}", refresh=False)

    return report


def _drain(progress: Any, bar: Any, specs: Sequence[RunSpec]) -> None:
    while True:
        try:
            index, steps, latest, continued = progress.get_nowait()
        except queue.Empty:
            return
        _progress_report(bar, specs[index].name)(steps, latest, continued)
