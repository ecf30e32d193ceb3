"""
Tables of finished runs, from the ``summary.csv`` that ``python -m sb3_adama.experiments run`` writes: the final
return of every method in every env (mean over seeds ± its standard error), and each run's budget.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np


@dataclasses.dataclass(frozen=True)
class Cell:
    """The finished runs of one method in one env."""

    algo: str
    env: str
    method: str
    returns: tuple[float, ...]
    timesteps: tuple[int, ...]
    episodes: tuple[int, ...]
    n_updates: tuple[int, ...]
    wall_times: tuple[float, ...]

    @property
    def n(self) -> int:
        return len(self.returns)

    @property
    def mean(self) -> float:
        """The mean final return over seeds: NaN where a run diverged (its parameters, so its returns, are NaN)."""
        return float(np.mean(self.returns))

    @property
    def n_diverged(self) -> int:
        """The runs whose final return is not a number: training diverged (a loss became infinite, then NaN)."""
        return sum(not math.isfinite(value) for value in self.returns)

    @property
    def standard_error(self) -> float:
        """The standard error of the mean over seeds (sample std with ddof=1 over sqrt(n)); NaN for one seed."""
        if self.n < 2:
            return math.nan
        return float(np.std(self.returns, ddof=1) / math.sqrt(self.n))


# The columns a file must have to be read as each kind (another CSV of the study passed by mistake is said).
_COLUMNS = {
    "summary.csv": ("algo", "env", "method", "final_mean_return"),
    "trials.csv": ("state", "critic_lr", "actor_lr_norm", "score"),
}


def _csv_file(path: str | pathlib.Path, name: str, what: str) -> pathlib.Path:
    """
    ``path`` if it is a file, else the file ``name`` in the folder ``path``; ``what`` says what to pass instead.

    :raises ValueError: there is no such file, or it lacks the columns of a ``name``
    """
    path = pathlib.Path(path)
    if path.is_dir():
        folder, path = path, path / name
        runs = folder.rglob("config.json") if name == "summary.csv" and not path.is_file() else ()
        unfinished = sorted(run.parent for run in runs if not (run.parent / "done.json").exists())
        if unfinished and not any(folder.rglob("done.json")):
            raise ValueError(
                f"No run in {str(folder)!r} has finished yet ({len(unfinished)} unfinished, e.g. "
                f"{str(unfinished[0].relative_to(folder))!r}): the table reads finished runs. Run the same "
                "`python -m sb3_adama.experiments run` command again to continue them."
            )
    if not path.is_file():
        raise ValueError(f"{str(path)!r} does not exist: pass {what}.")
    with path.open(newline="") as file:
        header = next(csv.reader(file), [])
    missing = [column for column in _COLUMNS.get(name, ()) if column not in header]
    if header and missing:  # (an empty file: no runs yet, as before)
        raise ValueError(f"{str(path)!r} is not a {name} (it has no {', '.join(missing)} column): pass {what}.")
    return path


def _span(values: list[int]) -> str:
    low, high = min(values), max(values)
    return f"{low:,}" if low == high else f"{low:,}–{high:,}"


def check_one_method_per_label(path: Any, label: str, methods: Sequence[str]) -> None:
    """A label names one input's runs of one method: refuse an input whose runs (as selected) hold several."""
    found = sorted(set(methods))
    if len(found) > 1:
        raise ValueError(
            f"--labels gives {str(path)!r} the one name {label!r}, but its runs hold the methods {found}, which would "
            "be pooled as one: pick one with --methods, or leave --labels out."
        )


def _rows_at(summary: pathlib.Path, rows: list[dict[str, str]], until: int) -> list[dict[str, str]]:
    """
    The summary ``rows`` as their runs stood at env step ``until``: return, episodes and wall time of each run's
    evaluation at that step, from the ``results.csv`` beside ``summary`` (every evaluation of its finished runs;
    rebuilt from the run folders when missing). A run that ended before ``until``, or has no evaluation at it, is
    refused: it has no return there.
    """
    results = summary.with_name("results.csv")
    if not results.is_file():
        from sb3_adama.experiments.recording import collect_results, finished_runs

        if not finished_runs(summary.parent):
            raise ValueError(
                f"--until reads every evaluation of the runs from {str(results)!r}, which does not exist, and "
                f"{str(summary.parent)!r} holds no finished run to rebuild it from: pass the OUTPUT folder of "
                "`python -m sb3_adama.experiments run`."
            )
        collect_results(summary.parent)
    evaluations: dict[tuple[str, ...], dict[int, dict[str, str]]] = {}
    with results.open(newline="") as file:
        for line, row in enumerate(csv.DictReader(file), start=2):
            try:
                if None in row or None in row.values():
                    raise ValueError("a line of more or fewer fields than the header's")
                key = (row["algo"], row["env"], row["method"], row["seed"])
                evaluations.setdefault(key, {})[int(float(row["timesteps"]))] = row
            except (KeyError, TypeError, ValueError):
                raise ValueError(
                    f"{results} is damaged (line {line}: {row}): delete it and it is rebuilt from the run folders."
                ) from None
    out = []
    for row in rows:
        name = f"{row['algo']} {row['env']} {row['method']} seed {row['seed']}"
        if int(row["timesteps"]) < until:
            raise ValueError(
                f"{name} ({summary}) ended at {int(row['timesteps']):,} env steps, before --until {until:,}: it has "
                "no return there. Leave it out (--env, --methods) or lower --until."
            )
        found = evaluations.get((row["algo"], row["env"], row["method"], row["seed"]), {})
        if until not in found:
            near = sorted(found, key=lambda step: abs(step - until))[:2]
            raise ValueError(
                f"{name} ({summary}) has no evaluation at env step {until:,}"
                + (f" (the nearest: {', '.join(f'{step:,}' for step in sorted(near))})" if near else "")
                + ": pass --until an env step its runs were evaluated at (with several env copies a run's "
                "evaluations can fall off round numbers), or rerun `experiments run` to rebuild results.csv."
            )
        at = found[until]
        fields = {"timesteps": "timesteps", "episodes": "episodes", "final_mean_return": "mean_return"}
        out.append({**row, **{key: at[field] for key, field in fields.items()}, "wall_time_s": at["wall_time_s"]})
    return out


def load_cells(
    paths: Sequence[str | pathlib.Path],
    labels: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    until: int | None = None,
    envs: Sequence[str] | None = None,
) -> list[Cell]:
    """
    Group the rows of the summaries ``paths`` (``summary.csv`` files or the folders holding them) by algorithm, env
    and method, in the order they first appear.

    :param labels: one name per path, which replaces the method names of its runs (to compare one method trained
        with other settings into separate folders)
    :param methods: keep only these methods' runs (their names before ``labels`` replace them)
    :param until: each run as it stood at this env step (its evaluation there, from the ``results.csv`` beside the
        summary), to compare runs of different budgets at a common one: a run that ended before it, or was not
        evaluated at it, is refused. ``n_updates`` stays the whole run's.
    :param envs: keep only these envs' runs
    """
    if labels is not None and len(labels) != len(paths):
        raise ValueError(f"{len(labels)} labels for {len(paths)} inputs: give one label per input.")
    if until is not None and until < 1:
        raise ValueError(f"--until must be a positive number of env steps, got {until}.")
    groups: dict[tuple[str, str, str], list[dict[str, str]]] = {}
    for index, path in enumerate(paths):
        summary = _csv_file(
            path, "summary.csv", "the OUTPUT folder of `python -m sb3_adama.experiments run` (it holds summary.csv "
            "once a run has finished) or a summary.csv",
        )  # fmt: skip
        with summary.open(newline="") as file:
            rows = [
                row for row in csv.DictReader(file)
                if (not methods or row["method"] in methods) and (not envs or row["env"] in envs)
            ]  # fmt: skip
        if labels:
            check_one_method_per_label(path, labels[index], [row["method"] for row in rows])
        if until is not None:
            rows = _rows_at(summary, rows, until)
        for row in rows:
            method = labels[index] if labels else row["method"]
            groups.setdefault((row["algo"], row["env"], method), []).append(row)
    return [
        Cell(
            algo,
            env,
            method,
            tuple(float(row["final_mean_return"]) for row in rows),
            tuple(int(row["timesteps"]) for row in rows),
            tuple(int(row["episodes"]) for row in rows),
            tuple(int(row["n_updates"]) for row in rows),
            tuple(float(row["wall_time_s"]) for row in rows),
        )
        for (algo, env, method), rows in groups.items()
    ]


def _select(cells: list[Cell], envs: Sequence[str] | None, methods: Sequence[str] | None) -> list[Cell]:
    return [cell for cell in cells if (not envs or cell.env in envs) and (not methods or cell.method in methods)]


def no_match_error(cells: list[Cell]) -> ValueError:
    """The error for envs and methods that no finished run has: the ones ``cells`` (all the runs read) hold."""
    return ValueError(
        "No finished run matches the envs and methods asked for: the finished runs hold the envs "
        f"{sorted({cell.env for cell in cells})} and the methods {sorted({cell.method for cell in cells})}."
    )


def _check_selection(cells: list[Cell], envs: Sequence[str] | None, methods: Sequence[str] | None) -> list[Cell]:
    """The cells selected; :func:`no_match_error` where none is."""
    selected = _select(cells, envs, methods)
    if not selected:
        raise no_match_error(cells)
    return selected


def _order(values: list[str], wanted: Sequence[str] | None) -> list[str]:
    present = list(dict.fromkeys(values))
    return [value for value in wanted if value in present] if wanted else present


def returns_table(
    cells: list[Cell],
    envs: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    digits: int = 2,
) -> str:
    """
    A Markdown table, one row per (algorithm and) method and one column per env, of the final mean return over
    seeds ± its standard error, with the number of seeds where they differ; the best mean of each column in bold.
    A method with runs that diverged (final return NaN) says so, with the mean of its other runs, and is never best.

    :param cells: from :func:`load_cells`
    :param envs: these envs in this order (default: all, in order of appearance)
    :param methods: these methods in this order (default: all)
    :param digits: decimals printed
    """
    from sb3_adama.experiments.config import env_label
    from sb3_adama.experiments.methods import METHODS

    cells = _check_selection(cells, envs, methods)
    env_order = _order([cell.env for cell in cells], envs)
    algos = list(dict.fromkeys(cell.algo for cell in cells))
    rows = [(algo, method) for algo in algos for method in _order([c.method for c in cells if c.algo == algo], methods)]
    by_key = {(cell.algo, cell.method, cell.env): cell for cell in cells}
    # The best of a column among the methods none of whose runs diverged.
    best = {env: max((c.mean for c in cells if c.env == env and not c.n_diverged), default=None) for env in env_order}
    seeds = {cell.n for cell in cells}
    lines = [
        "| method | " + " | ".join(env_label(env) for env in env_order) + " |",
        "|---|" + "---:|" * len(env_order),
    ]
    for algo, method in rows:
        label = METHODS[method].label if method in METHODS else method
        if len(algos) > 1:
            label = f"{algo.upper()} {label}"
        label = label.replace("|", "\\|")  # a table's column separator otherwise
        entries = []
        for env in env_order:
            cell = by_key.get((algo, method, env))
            if cell is None:
                entries.append("")
                continue
            if cell.n_diverged:
                finite = [value for value in cell.returns if math.isfinite(value)]
                text = f"diverged in {cell.n_diverged} of {cell.n}"
                if finite:
                    text += f" (the other{'s' if len(finite) > 1 else ''}: {np.mean(finite):.{digits}f})"
                entries.append(text)
                continue
            text = f"{cell.mean:.{digits}f}"
            if cell.mean == best[env]:
                text = f"**{text}**"
            if cell.n > 1:
                text += f" ± {cell.standard_error:.{digits}f}"
            if len(seeds) > 1:
                text += f" (n={cell.n})"
            entries.append(text)
        lines.append(f"| {label} | " + " | ".join(entries) + " |")
    return "\n".join(lines)


def budget_table(cells: list[Cell], envs: Sequence[str] | None = None, methods: Sequence[str] | None = None) -> str:
    """
    A Markdown table, one row per (algorithm and) env: runs, env steps, episodes and gradient steps of one run,
    and the mean and total wall time of the runs on this machine.
    """
    from sb3_adama.experiments.config import env_label

    cells = _check_selection(cells, envs, methods)
    lines = [
        (
            "| algo | env | runs | env steps / run | episodes / run | gradient steps / run | wall time / run (mean) "
            "| wall time (all runs) |"
        ),
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    env_order = _order([cell.env for cell in cells], envs)
    keys = sorted(dict.fromkeys((cell.algo, cell.env) for cell in cells), key=lambda key: env_order.index(key[1]))
    for algo, env in keys:
        group = [cell for cell in cells if (cell.algo, cell.env) == (algo, env)]
        runs = sum(cell.n for cell in group)
        walls = [wall for cell in group for wall in cell.wall_times]
        lines.append(
            f"| {algo} | {env_label(env)} | {runs} | {_span([t for c in group for t in c.timesteps])} "
            f"| {_span([e for c in group for e in c.episodes])} | {_span([u for c in group for u in c.n_updates])} "
            f"| {np.mean(walls):.0f} s | {sum(walls) / 3600:.2f} h |"
        )
    return "\n".join(lines)


def grid_table(trials: str | pathlib.Path, digits: int = 2) -> str:
    """
    A Markdown table of a Fixed-lr grid search: one row per critic rate l_c, one column per actor rate norm
    ``||l_a||``, each cell the pair's score (mean final return over its seeds), the best in bold.

    :param trials: the ``trials.csv`` that ``python -m sb3_adama.experiments grid`` writes, or its folder
    """
    path = _csv_file(
        trials, "trials.csv", "the folder of a `python -m sb3_adama.experiments grid` search (OUTPUT/<study name>, "
        "which holds trials.csv) or its trials.csv",
    )  # fmt: skip
    with path.open(newline="") as file:
        scores = {
            (float(row["critic_lr"]), float(row["actor_lr_norm"])): float(row["score"])
            for row in csv.DictReader(file)
            if row["state"] == "COMPLETE"
        }
    if not scores:
        raise ValueError(f"{path} holds no finished trial yet.")
    critic_rates = sorted({pair[0] for pair in scores})
    actor_rates = sorted({pair[1] for pair in scores})
    best = max(scores.values())
    lines = [
        "| l_c (rows), ‖l_a‖ (columns) | " + " | ".join(f"{rate:g}" for rate in actor_rates) + " |",
        "|---|" + "---:|" * len(actor_rates),
    ]
    for critic_lr in critic_rates:
        cells = []
        for actor_lr_norm in actor_rates:
            score = scores.get((critic_lr, actor_lr_norm))
            text = "" if score is None else f"{score:.{digits}f}"
            cells.append(f"**{text}**" if score == best else text)
        lines.append(f"| {critic_lr:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
