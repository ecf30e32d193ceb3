"""
Multi-seed method comparisons: every (env, method, seed) run trained once, in parallel worker processes, resumable.

A run lives in ``OUTPUT/<algo>/<env>/<method>/seed_<k>/``:

- ``config.json``: everything it was trained from (constructor arguments, budget, evaluation settings, versions)
- ``tb/``: its tensorboard log (SB3's ``train/...``, ``rollout/...``, ``eval/mean_reward`` and, from
  ``LearningRateLogger``, ``lr/...`` and ``adama/...`` at every gradient step)
- ``evaluations.csv``: the periodic deterministic evaluations (mean team return over the evaluation episodes)
- ``progress.json``: at every evaluation, the env steps done, steps per second, the latest evaluation return and
  an estimate of the time left
- ``checkpoint/`` (and ``checkpoint.prev/``) while it trains: every ``checkpoint_freq`` env steps, everything to
  continue from (:mod:`sb3_adama.experiments.checkpoints`); removed once the run is finished
- ``model.zip``: the final model
- ``done.json``: its summary, written last: a run with it is finished and never trained again; a run folder
  without it is an interrupted run: when the command runs again it continues from its last good checkpoint (and
  gives the same evaluations and final model as a run straight through), or, without one, starts again.

``OUTPUT/results.csv`` (every evaluation of every finished run) and ``OUTPUT/summary.csv`` (one line per finished
run) are rebuilt from those files whenever a run finishes.
"""

from __future__ import annotations

import concurrent.futures
import copy
import csv
import dataclasses
import json
import multiprocessing
import os
import pathlib
import queue
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv

from sb3_adama.envs.registry import env_tag, is_mpe, make_env
from sb3_adama.experiments.checkpoints import (
    ReplayableEnv,
    find_checkpoint,
    load_buffer,
    remove_checkpoints,
    restore_env,
    write_checkpoint,
)
from sb3_adama.experiments.config import algorithm_class
from sb3_adama.experiments.methods import get_method
from sb3_adama.experiments.processes import exit_with_parent, sigterm_as_interrupt
from sb3_adama.version import __version__

EVALUATION_FIELDS = ("timesteps", "episodes", "mean_return", "std_return", "eval_episodes", "wall_time_s")
RESULT_FIELDS = ("algo", "env", "method", "seed", *EVALUATION_FIELDS)
SUMMARY_FIELDS = (
    "algo", "env", "method", "seed", "timesteps", "episodes", "n_updates", "final_mean_return", "final_std_return",
    "best_mean_return", "wall_time_s",
)  # fmt: skip
# Evaluation episodes start from the same states for every method and seed of a comparison.
EVAL_SEED = 1_000_000
# Env steps between two checkpoints of a run (a MuJoCo run of 3e5 steps at ~100 steps/s: one every ~8 minutes).
DEFAULT_CHECKPOINT_FREQ = 50_000


@dataclasses.dataclass
class RunSpec:
    """
    One training run.

    :param algo: ``"maddpg"`` or ``"dop"``
    :param env_id: registered Gymnasium id
    :param method: a name of :data:`sb3_adama.experiments.methods.METHODS`
    :param seed: seed of the model, its env and its exploration
    :param directory: the run's folder
    :param timesteps: training budget in env steps
    :param eval_freq: evaluate every this many env steps (and before training, and at the end)
    :param eval_episodes: evaluation episodes per evaluation
    :param n_envs: env copies stepped together (the MPE scenarios as one batched vector env)
    :param env_kwargs: the env's arguments
    :param model_kwargs: the constructor arguments: the config entry's with the method's changes
    :param controller_overrides: controller arguments replacing some in ``model_kwargs`` (the grid search's rates)
    :param tensorboard: write the tensorboard log
    :param save_model: save the final model
    :param log_freq: ``LearningRateLogger``'s frequency, in gradient steps
    :param device: torch device
    :param checkpoint_freq: write a checkpoint every this many env steps (0: none). Not a setting of the results:
        a run gives the same results whatever it is, interrupted or not.
    """

    algo: str
    env_id: str
    method: str
    seed: int
    directory: str
    timesteps: int
    eval_freq: int
    eval_episodes: int
    n_envs: int = 1
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    model_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    controller_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    tensorboard: bool = True
    save_model: bool = True
    log_freq: int = 1
    device: str = "auto"
    checkpoint_freq: int = DEFAULT_CHECKPOINT_FREQ

    @property
    def path(self) -> pathlib.Path:
        return pathlib.Path(self.directory)

    @property
    def name(self) -> str:
        return f"{self.algo}/{env_tag(self.env_id)}/{self.method}/seed_{self.seed}"

    def constructor_kwargs(self) -> dict[str, Any]:
        """The algorithm's arguments (other than env, seed, device, logging): ``model_kwargs`` with the overrides."""
        # A copy: the algorithm keeps (and fills in) the dicts it is given, such as policy_kwargs.
        kwargs = copy.deepcopy(self.model_kwargs)
        kwargs["lr_controller_kwargs"] = {**kwargs.get("lr_controller_kwargs", {}), **self.controller_overrides}
        return kwargs

    def settings(self) -> dict[str, Any]:
        """What defines the run's results (not where it runs or what it saves), as JSON values."""
        return jsonable(
            {
                "algo": self.algo,
                "env": self.env_id,
                "method": self.method,
                "seed": self.seed,
                "timesteps": self.timesteps,
                "eval_freq": self.eval_freq,
                "eval_episodes": self.eval_episodes,
                "n_envs": self.n_envs,
                "env_kwargs": self.env_kwargs,
                "model_kwargs": self.constructor_kwargs(),
            }
        )

    def is_done(self) -> bool:
        return (self.path / "done.json").is_file()


def jsonable(value: Any) -> Any:
    """Constructor arguments as JSON values: classes by their import path, tuples as lists."""
    if isinstance(value, dict):
        return {str(key): jsonable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(item) for item in value]
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)


def check_finished(specs: Sequence[RunSpec]) -> None:
    """Raise ``ValueError`` if a finished run in the output was trained with other settings than asked for now."""
    conflicts = []
    for spec in specs:
        if spec.is_done():
            stored = json.loads((spec.path / "config.json").read_text())["settings"]
            current = spec.settings()
            if stored != current:
                keys = sorted(key for key in set(stored) | set(current) if stored.get(key) != current.get(key))
                conflicts.append(f"{spec.path} ({', '.join(keys)})")
    if conflicts:
        raise ValueError(
            f"{len(conflicts)} finished run(s) were trained with other settings than these, e.g. "
            f"{'; '.join(conflicts[:3])}. Finished runs are never trained again: use another --output, or delete them."
        )


# ---------------------------------------------------------------------------------------------- one run


class EvaluationRecorder(BaseCallback):
    """
    Deterministic evaluation before training, every ``eval_freq`` env steps and at the end: the mean and std of
    the team return over ``eval_episodes`` episodes (SB3's ``evaluate_policy``), from the same initial states each
    time; appended to a CSV file and logged as ``eval/mean_reward`` (x: env steps).

    :param eval_env: the evaluation env
    :param eval_freq: env steps between evaluations
    :param eval_episodes: episodes per evaluation
    :param path: the CSV file (created with a header)
    :param eval_seed: the evaluation env is re-seeded with it before every evaluation
    :param budget: the run's env steps in all (for the time-left estimate of ``progress.json``)
    :param state: what :meth:`state` returned at a checkpoint, to continue from (the CSV is rewritten from it)
    """

    def __init__(
        self,
        eval_env: VecEnv,
        eval_freq: int,
        eval_episodes: int,
        path: pathlib.Path,
        eval_seed: int,
        budget: int = 0,
        state: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.eval_env = eval_env
        self.eval_freq = eval_freq
        self.eval_episodes = eval_episodes
        self.path = path
        self.eval_seed = eval_seed
        self.budget = budget
        state = state or {}
        self.episodes = int(state.get("episodes", 0))
        self.records: list[dict[str, float]] = list(state.get("records", []))
        self._next = int(state.get("next", 0))
        # Wall time counts the time trained before an interruption, not the time stopped.
        self._elapsed_before = float(state.get("elapsed", 0.0))
        self._start = time.time()
        self._steps_at_start = int(state.get("timesteps", 0))
        with self.path.open("w", newline="") as file:
            writer = csv.writer(file)
            writer.writerow(EVALUATION_FIELDS)
            writer.writerows([record[key] for key in EVALUATION_FIELDS] for record in self.records)

    def state(self) -> dict[str, Any]:
        """The recorder's state (JSON values), to continue from at a checkpoint."""
        return {
            "episodes": self.episodes, "records": self.records, "next": self._next, "elapsed": self.elapsed(),
            "timesteps": int(self.num_timesteps),
        }  # fmt: skip

    def elapsed(self) -> float:
        return self._elapsed_before + time.time() - self._start

    def _on_training_start(self) -> None:
        if not self.records:
            self._evaluate()

    def _on_step(self) -> bool:
        self.episodes += int(np.sum(self.locals["dones"]))
        if self.num_timesteps >= self._next:
            self._evaluate()
        return True

    def final_evaluation(self) -> None:
        """The evaluation at the end of training, unless the last one was at these env steps."""
        if not self.records or self.records[-1]["timesteps"] != self.num_timesteps:
            self._evaluate()

    def _evaluate(self) -> None:
        self.eval_env.seed(self.eval_seed)
        mean, std = evaluate_policy(
            self.model, self.eval_env, n_eval_episodes=self.eval_episodes, deterministic=True, warn=False
        )
        record = {
            "timesteps": self.num_timesteps,
            "episodes": self.episodes,
            "mean_return": float(mean),
            "std_return": float(std),
            "eval_episodes": self.eval_episodes,
            "wall_time_s": round(self.elapsed(), 3),
        }
        self.records.append(record)
        with self.path.open("a", newline="") as file:
            csv.writer(file).writerow([record[key] for key in EVALUATION_FIELDS])
        self.logger.record("eval/mean_reward", float(mean))
        self.logger.dump(self.num_timesteps)
        self._next = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
        self._write_progress(record)

    def _write_progress(self, record: dict[str, float]) -> None:
        """``progress.json`` beside the CSV: how far the run is, how fast it goes, its latest return, time left."""
        seconds = time.time() - self._start
        rate = (self.num_timesteps - self._steps_at_start) / seconds if seconds > 0 else 0.0
        left = max(self.budget - self.num_timesteps, 0)
        progress = {
            "timesteps": int(self.num_timesteps),
            "budget": int(self.budget),
            "steps_per_second": round(rate, 1),
            "latest_eval_return": record["mean_return"],
            "eta_seconds": round(left / rate) if rate > 0 else None,
            "updated": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }
        _write_atomic(self.path.with_name("progress.json"), json.dumps(progress, indent=2))


class ProgressReporter(BaseCallback):
    """
    Hands the env steps done so far to ``report`` (as increments), about every hundredth of the budget, with the
    latest evaluation return of ``recorder`` (None before the first).
    """

    def __init__(
        self, report: Callable[[int, float | None], None], every: int, recorder: EvaluationRecorder | None = None
    ) -> None:
        super().__init__()
        self.report = report
        self.recorder = recorder
        self.every = max(1, every)
        self._reported = 0

    def _on_step(self) -> bool:
        if self.num_timesteps - self._reported >= self.every:
            self.report(self.num_timesteps - self._reported, self._latest())
            self._reported = self.num_timesteps
        return True

    def _on_training_end(self) -> None:
        if self.num_timesteps > self._reported:
            self.report(self.num_timesteps - self._reported, self._latest())
            self._reported = self.num_timesteps

    def _latest(self) -> float | None:
        records = self.recorder.records if self.recorder is not None else []
        return records[-1]["mean_return"] if records else None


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


def run_one(spec: RunSpec, report: Callable[[int, float | None], None] | None = None) -> dict[str, Any]:
    """
    Train one run, unless it is finished: then return its summary. An interrupted run continues from its last
    good checkpoint (it says so on stderr, and why it passed over a checkpoint it could not use); without one, its
    folder is deleted and it starts again.

    :param spec: the run
    :param report: called with increments of env steps and the latest evaluation return while training (for a
        progress bar)
    :return: the run's summary (what ``done.json`` holds)
    """
    if spec.is_done():
        return json.loads((spec.path / "done.json").read_text())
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
    if checkpoint is None:
        shutil.rmtree(spec.path, ignore_errors=True)
        spec.path.mkdir(parents=True)
        config = {"settings": settings, "sb3_adama": __version__, "torch": th.__version__, **package_versions()}
        (spec.path / "config.json").write_text(json.dumps(config, indent=2))

    # Every copy of a DummyVecEnv replays from a seed and its episode's actions, so that a checkpoint restores it.
    env = make_env(spec.env_id, spec.n_envs, spec.seed, dict(spec.env_kwargs), wrapper=ReplayableEnv)
    # The MPE scenarios run every evaluation episode at once, one per copy of a batched env.
    eval_env = _make_env(spec, spec.eval_episodes if is_mpe(spec.env_id) else 1, EVAL_SEED)
    from sb3_adama.common.callbacks import LearningRateLogger

    algorithm = algorithm_class(spec.algo)
    if checkpoint is None:
        model = algorithm(
            env=env,
            tensorboard_log=str(spec.path / "tb") if spec.tensorboard else None,
            seed=spec.seed,
            device=spec.device,
            verbose=0,
            **spec.constructor_kwargs(),
        )
    else:
        env = restore_env(env, _read_pickle(checkpoint.path / "env.pkl"))
        model = algorithm.load(checkpoint.path / "model.zip", env=env, device=spec.device, force_reset=False)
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
    _write_atomic(spec.path / "done.json", json.dumps(summary, indent=2))
    remove_checkpoints(spec.path)
    return summary


def _read_pickle(path: pathlib.Path) -> Any:
    import cloudpickle

    with path.open("rb") as file:
        return cloudpickle.load(file)


def _write_atomic(path: pathlib.Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------------------- results files


def finished_runs(output: str | pathlib.Path) -> list[pathlib.Path]:
    """Folders of the finished runs under ``output``, sorted."""
    return sorted(path.parent for path in pathlib.Path(output).glob("*/*/*/seed_*/done.json"))


def collect_results(output: str | pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """
    Rebuild ``output/results.csv`` (every evaluation of every finished run) and ``output/summary.csv`` (one row
    per finished run) from the run folders.

    :return: the two paths
    """
    output = pathlib.Path(output)
    rows, summaries = [], []
    for run_dir in finished_runs(output):
        summary = json.loads((run_dir / "done.json").read_text())
        summaries.append(summary)
        with (run_dir / "evaluations.csv").open(newline="") as file:
            for row in csv.DictReader(file):
                rows.append({**{key: summary[key] for key in ("algo", "env", "method", "seed")}, **row})
    results, summary_path = output / "results.csv", output / "summary.csv"
    _write_csv(results, RESULT_FIELDS, rows)
    _write_csv(summary_path, SUMMARY_FIELDS, summaries)
    return results, summary_path


def _write_csv(path: pathlib.Path, fields: Sequence[str], rows: list[dict[str, Any]]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------------------- many runs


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


_progress: Any = None  # in a worker process: the queue its runs report env steps to


def _init_worker(parent: int, threads: int, progress: Any) -> None:
    global _progress
    exit_with_parent(parent)
    th.set_num_threads(threads)
    _progress = progress


def _run_in_worker(spec: RunSpec, index: int) -> dict[str, Any]:
    return run_one(spec, report=lambda steps, latest: _progress.put((index, steps, latest)))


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
        if some runs failed (the others are kept)
    """
    from tqdm import tqdm

    check_finished(specs)
    cores = available_cores()
    workers = workers or cores
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}.")
    threads = max(1, cores // workers)
    pending = [(i, spec) for i, spec in enumerate(specs) if not spec.is_done()]
    summaries: dict[int, dict[str, Any]] = {}
    failures: list[tuple[RunSpec, BaseException]] = []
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
        collect_results(output)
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
                        except Exception as error:  # noqa: BLE001  (the other runs go on; reported at the end)
                            failures.append((spec, error))
                finally:
                    th.set_num_threads(previous)
            else:
                _run_in_pool(specs, pending, workers, threads, bar, finished, failures)
    except KeyboardInterrupt:
        bar.close()
        print(
            f"Interrupted: {len(summaries)} run(s) finished in this call. Run the same command again to resume: "
            "unfinished runs continue from their last checkpoint (or start again without one).",
            file=sys.stderr,
        )
        raise
    bar.close()
    collect_results(output)
    for index, spec in enumerate(specs):
        if index not in summaries and spec.is_done():
            summaries[index] = json.loads((spec.path / "done.json").read_text())
    if failures:
        lines = "\n".join(f"  {spec.name}: {type(error).__name__}: {error}" for spec, error in failures)
        raise RuntimeError(f"{len(failures)} run(s) failed (the others are kept; rerun to retry them):\n{lines}")
    return [summaries[i] for i in sorted(summaries)]


def _run_in_pool(
    specs: Sequence[RunSpec],
    pending: list[tuple[int, RunSpec]],
    workers: int,
    threads: int,
    bar: Any,
    finished: Callable[[int, dict[str, Any]], None],
    failures: list[tuple[RunSpec, BaseException]],
) -> None:
    # Each worker's BLAS and OpenMP get `threads` threads too (spawned processes inherit the environment).
    for variable in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(variable, str(threads))
    context = multiprocessing.get_context("spawn")
    progress = context.Queue()
    with concurrent.futures.ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_init_worker, initargs=(os.getpid(), threads, progress)
    ) as pool:
        futures = {pool.submit(_run_in_worker, spec, index): index for index, spec in pending}
        try:
            while futures:
                done, _ = concurrent.futures.wait(futures, timeout=0.5, return_when="FIRST_COMPLETED")
                _drain(progress, bar, specs)
                for future in done:
                    index = futures.pop(future)
                    try:
                        finished(index, future.result())
                    except Exception as error:  # noqa: BLE001
                        failures.append((specs[index], error))
            _drain(progress, bar, specs)
        except BaseException:
            # Interrupted (Ctrl-C, SIGTERM): the workers' runs are stopped, not waited for.
            for future in futures:
                future.cancel()
            _terminate_workers(pool)
            raise


def _terminate_workers(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    if hasattr(pool, "terminate_workers"):  # Python >= 3.14
        pool.terminate_workers()
        return
    for process in list((pool._processes or {}).values()):
        process.terminate()


def _progress_report(bar: Any, name: str) -> Callable[[int, float | None], None]:
    """A run's report to the progress bar: its env steps (the bar's rate and time left follow), its latest return."""

    def report(steps: int, latest: float | None) -> None:
        bar.update(steps)
        if latest is not None:
            bar.set_postfix_str(f"{name}: eval {latest:.4g}", refresh=False)

    return report


def _drain(progress: Any, bar: Any, specs: Sequence[RunSpec]) -> None:
    while True:
        try:
            index, steps, latest = progress.get_nowait()
        except queue.Empty:
            return
        _progress_report(bar, specs[index].name)(steps, latest)


def plan_runs(
    algo: str,
    env_ids: Sequence[str],
    methods: dict[str, Sequence[str]],
    seeds: Sequence[int],
    output: str | pathlib.Path,
    conf_file: str | pathlib.Path | None = None,
    timesteps: int | None = None,
    eval_freq: int | None = None,
    eval_episodes: int = 10,
    n_envs: int | None = None,
    hyperparams: dict[str, Any] | None = None,
    **options: Any,
) -> list[RunSpec]:
    """
    The runs of a comparison, every method of every env with every seed, from a config's entries.

    :param algo: ``"maddpg"`` or ``"dop"``
    :param env_ids: registered env ids, each an entry of the config
    :param methods: the method names to run in each env, by env id
    :param seeds: the seeds
    :param output: the output folder (runs go to ``output/<algo>/<env>/<method>/seed_<k>``)
    :param conf_file: the rl-zoo config (default: the repository's ``zoo_configs/<algo>.yml``)
    :param timesteps: budget in env steps (default: the entry's ``n_timesteps``)
    :param eval_freq: env steps between evaluations (default: a fiftieth of the budget)
    :param eval_episodes: episodes per evaluation
    :param n_envs: env copies (default: the entry's ``n_envs``, else 1)
    :param hyperparams: constructor arguments replacing the entry's (``policy_kwargs`` may be a string, as in configs)
    :param options: other :class:`RunSpec` fields (``tensorboard``, ``save_model``, ``log_freq``, ``device``)
    """
    from sb3_adama.experiments.config import default_config, evaluate_kwargs_string, load_entry, split_entry

    conf_file = conf_file or default_config(algo)
    specs = []
    for env_id in env_ids:
        entry = split_entry(load_entry(conf_file, env_id))
        model_kwargs = dict(entry.model_kwargs)
        for key, value in (hyperparams or {}).items():
            if key in ("n_timesteps", "n_envs", "env_kwargs"):
                raise ValueError(f"Set {key} with its own option (--timesteps, --n-envs), not --hyperparams.")
            if key.endswith("_kwargs") and isinstance(value, str):
                value = evaluate_kwargs_string(value, key)
            model_kwargs[key] = value
        n_agents = _count_agents(env_id, entry.env_kwargs)
        budget = int(timesteps or entry.n_timesteps)
        frequency = int(eval_freq or max(1, budget // 50))
        if budget < 1 or frequency < 1 or eval_episodes < 1:
            raise ValueError("timesteps, eval_freq and eval_episodes must be >= 1.")
        for method in methods[env_id]:
            method_kwargs = get_method(method).model_kwargs(model_kwargs, n_agents)
            for seed in seeds:
                directory = pathlib.Path(output) / algo / env_tag(env_id) / method / f"seed_{seed}"
                specs.append(
                    RunSpec(
                        algo=algo,
                        env_id=env_id,
                        method=method,
                        seed=int(seed),
                        directory=str(directory),
                        timesteps=budget,
                        eval_freq=frequency,
                        eval_episodes=int(eval_episodes),
                        n_envs=int(n_envs or entry.n_envs),
                        env_kwargs=entry.env_kwargs,
                        model_kwargs=method_kwargs,
                        **options,
                    )
                )
    return specs


def _count_agents(env_id: str, env_kwargs: dict[str, Any]) -> int:
    """The env's number of agents (one copy built and closed)."""
    env = make_env(env_id, 1, None, dict(env_kwargs))
    try:
        return len(env.get_attr("agent_layout")[0]["agents"])
    finally:
        env.close()
