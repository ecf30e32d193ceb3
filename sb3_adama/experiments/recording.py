"""
What a run records: its evaluations (:class:`EvaluationRecorder`, ``evaluations.csv`` and ``progress.json``), its
progress for a progress bar (:class:`ProgressReporter`), and the results files of a comparison rebuilt from the
finished runs (:func:`collect_results`: ``results.csv`` and ``summary.csv``).
"""

from __future__ import annotations

import csv
import json
import os
import pathlib
import time
import uuid
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv

EVALUATION_FIELDS = ("timesteps", "episodes", "mean_return", "std_return", "eval_episodes", "wall_time_s")
RESULT_FIELDS = ("algo", "env", "method", "seed", *EVALUATION_FIELDS)
SUMMARY_FIELDS = (
    "algo", "env", "method", "seed", "timesteps", "episodes", "n_updates", "final_mean_return", "final_std_return",
    "best_mean_return", "wall_time_s",
)  # fmt: skip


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
        elif self.num_timesteps == self._steps_at_start:
            # Continued from a checkpoint (not the next piece of this process's training between checkpoints):
            # progress.json may still tell of steps the interrupted process made after it (on another machine, a
            # later evaluation); it tells where this process starts until it has a rate.
            self._write_progress(self.records[-1])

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
        steps = self.num_timesteps - self._steps_at_start
        rate = steps / seconds if steps > 0 and seconds > 0 else None  # None: no step taken by this process yet
        left = max(self.budget - self.num_timesteps, 0)
        progress = {
            "timesteps": int(self.num_timesteps),
            "budget": int(self.budget),
            "steps_per_second": round(rate, 1) if rate is not None else None,
            "latest_eval_return": record["mean_return"],
            "eta_seconds": round(left / rate) if rate is not None else None,
            "updated": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }
        write_atomic(self.path.with_name("progress.json"), json.dumps(progress, indent=2))


class ProgressReporter(BaseCallback):
    """
    Hands the env steps done so far to ``report`` (as increments), about every hundredth of the budget, with the
    latest evaluation return of ``recorder`` (None before the first). A run continued from a checkpoint first hands
    over the steps trained before it, with ``continued=True``: done, but not by this process (no part of its rate).
    """

    def __init__(
        self, report: Callable[..., None], every: int, recorder: EvaluationRecorder | None = None
    ) -> None:
        super().__init__()
        self.report = report
        self.recorder = recorder
        self.every = max(1, every)
        self._reported = 0

    def _on_training_start(self) -> None:
        if self.num_timesteps > self._reported:
            self.report(self.num_timesteps - self._reported, self._latest(), continued=True)
            self._reported = self.num_timesteps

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


def _temporary(path: pathlib.Path) -> pathlib.Path:
    """A fresh file beside ``path``: commands sharing an output folder (one per core) never write the same one."""
    return path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")


def write_atomic(path: pathlib.Path, text: str) -> None:
    tmp = _temporary(path)
    tmp.write_text(text)
    os.replace(tmp, path)


def finished_runs(output: str | pathlib.Path) -> list[pathlib.Path]:
    """Folders of the finished runs under ``output``, sorted."""
    return sorted(path.parent for path in pathlib.Path(output).glob("*/*/*/seed_*/done.json"))


def _damaged(path: pathlib.Path, what: str) -> ValueError:
    return ValueError(
        f"{path} is damaged ({what}). It is part of the record of a finished run: put it back from a copy, or delete "
        f"the run's folder ({path.parent}) to train that run again. The results files were left as they were."
    )


def read_summary(run_dir: pathlib.Path) -> dict[str, Any]:
    """A finished run's ``done.json``; a ``ValueError`` naming the file (and what to do) if it cannot be read."""
    path = pathlib.Path(run_dir) / "done.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise _damaged(path, f"not JSON: {error}") from None
    if not isinstance(summary, dict) or any(key not in summary for key in SUMMARY_FIELDS):
        missing = [key for key in SUMMARY_FIELDS if not isinstance(summary, dict) or key not in summary]
        raise _damaged(path, f"no {', '.join(missing)}")
    return summary


def read_evaluations(run_dir: pathlib.Path) -> list[dict[str, str]]:
    """
    A run's ``evaluations.csv`` rows as written; a ``ValueError`` naming the file (and what to do) if a field is
    missing or a number is not one.
    """
    path = pathlib.Path(run_dir) / "evaluations.csv"
    try:
        with path.open(newline="") as file:
            reader = csv.DictReader(file)
            missing = [key for key in EVALUATION_FIELDS if key not in (reader.fieldnames or [])]
            if missing:
                raise _damaged(path, f"no column {', '.join(missing)}")
            rows = list(reader)
    except OSError as error:
        raise _damaged(path, error.strerror or str(error)) from None
    except csv.Error as error:
        raise _damaged(path, str(error)) from None
    if not rows:
        raise _damaged(path, "no evaluation")
    for line, row in enumerate(rows, start=2):
        try:
            if None in row or None in row.values():
                raise ValueError("a line of more or fewer fields than the header's")
            for key in EVALUATION_FIELDS:
                float(row[key])
        except (TypeError, ValueError):
            raise _damaged(path, f"line {line} is not {len(EVALUATION_FIELDS)} numbers: {row}") from None
    return rows


def collect_results(output: str | pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """
    Rebuild ``output/results.csv`` (every evaluation of every finished run) and ``output/summary.csv`` (one row
    per finished run) from the run folders. A finished run's ``done.json`` or ``evaluations.csv`` that cannot be
    read raises ``ValueError`` naming it, and both files are left as they were.

    :return: the two paths
    """
    output = pathlib.Path(output)
    rows, summaries = [], []
    for run_dir in finished_runs(output):
        summary = read_summary(run_dir)
        summaries.append(summary)
        for row in read_evaluations(run_dir):
            rows.append({**{key: summary[key] for key in ("algo", "env", "method", "seed")}, **row})
    results, summary_path = output / "results.csv", output / "summary.csv"
    _write_csv(results, RESULT_FIELDS, rows)
    _write_csv(summary_path, SUMMARY_FIELDS, summaries)
    return results, summary_path


def _write_csv(path: pathlib.Path, fields: Sequence[str], rows: list[dict[str, Any]]) -> None:
    tmp = _temporary(path)
    with tmp.open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)
