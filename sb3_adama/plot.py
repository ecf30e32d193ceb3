"""
The paper's figures from ``python -m sb3_adama.experiments run`` logs: ``python -m sb3_adama.plot --help``.

- ``curves``: learning curves, mean ± std over seeds of the deterministic evaluations, one panel per env and one
  line per method (Figure 3; Figures 7 and 9 with their methods), from ``INPUT/results.csv``
- ``actor-rates``: the normalised actors' rates l_a_i / ||l_a|| over training, one panel per method that adapts
  their direction (Figures 4 and 5), from the runs' tensorboard logs (``lr/actor_direction/<agent>``)
- ``rates``: l_c and ||l_a|| over training, one panel per method that adapts them (Figure 6; ``lr/critic``,
  ``lr/actor_norm``)
- ``critic-contribution``: the critic's contribution |<dδ/dφ, dQ/dφ>| over training against m (Figure 8b;
  ``adama/critic_contribution``, ``adama/m``)
- ``all``: every one of them

Each figure is written as ``OUTPUT/<name>.png`` (and ``.pdf``, by ``--formats``). The tensorboard figures take one
seed (``--seed``); their curves are averaged over bins when a run logged more steps than ``--points``. A run folder
whose tensorboard logs were removed is drawn from its ``scalars.csv`` where :func:`write_scalar_digest` wrote one.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import pathlib
import re
import struct
import sys
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_adama.common.utils import optional_import
from sb3_adama.experiments.tables import check_one_method_per_label

KINDS = ("curves", "actor-rates", "rates", "critic-contribution")
# A run's binned scalars, for a run folder whose tensorboard logs are gone (write_scalar_digest).
DIGEST = "scalars.csv"
# An unfinished run's scalars as logged so far, carried with its portable checkpoint to another machine, where its
# logs start again (write_carried_scalars): read as the run's first event file.
CARRIED = "scalars_carried.npz"
DIRECTION_CONTROLLERS = ("adama", "adaptive_direction")
MAGNITUDE_CONTROLLERS = ("adama", "adaptive_magnitude")


def _matplotlib() -> Any:
    return optional_import("matplotlib.figure", "plots", "the figures").Figure


def _labels() -> tuple[Any, Any]:
    from sb3_adama.experiments.config import env_label
    from sb3_adama.experiments.methods import METHODS

    def method_label(name: str) -> str:
        return METHODS[name].label if name in METHODS else name

    return env_label, method_label


def save(figure: Any, output: str | pathlib.Path, name: str, formats: Sequence[str]) -> list[pathlib.Path]:
    """Write ``figure`` as ``output/name.<format>`` for every format; return the paths."""
    output = pathlib.Path(output)
    try:
        output.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(
            f"--output {str(output)!r} cannot be made a folder ({error.strerror or error}): give --output a folder."
        ) from None
    paths = []
    for fmt in formats:
        path = output / f"{name}.{fmt}"
        figure.savefig(path, dpi=150, bbox_inches="tight")
        paths.append(path)
    return paths


def _grid(n_panels: int, width: float = 4.0, height: float = 3.2) -> tuple[Any, list[Any]]:
    Figure = _matplotlib()
    cols = min(4, n_panels)
    rows = math.ceil(n_panels / cols)
    figure = Figure(figsize=(width * cols, height * rows), layout="constrained")
    axes = [figure.add_subplot(rows, cols, i + 1) for i in range(n_panels)]
    return figure, axes


# ---------------------------------------------------------------------------------------------- learning curves


def load_results(input_dir: str | pathlib.Path) -> list[dict[str, Any]]:
    """The rows of ``input_dir/results.csv`` (rebuilt from the run folders when it is missing), numbers as floats."""
    input_dir = pathlib.Path(input_dir)
    path = input_dir / "results.csv"
    if not path.is_file():
        from sb3_adama.experiments.recording import collect_results, finished_runs

        if not input_dir.is_dir():
            raise ValueError(f"{str(input_dir)!r} is not a folder: pass --input with the OUTPUT of `experiments run`.")
        if not run_folders(input_dir):
            # Nothing is written there: a folder one level too deep (or any other) must not get results files.
            raise ValueError(
                f"{str(input_dir)!r} holds no run of `python -m sb3_adama.experiments run` (no "
                "<algo>/<env>/<method>/seed_<n> folders): pass --input with that command's --output folder."
            )
        if not finished_runs(input_dir):
            # Unfinished runs only: results files written now would be empty, and read as the results.
            raise ValueError(
                f"{str(input_dir)!r} holds no finished run yet: let `python -m sb3_adama.experiments run` finish "
                "some (the figures are drawn from finished runs)."
            )
        collect_results(input_dir)
    rows = []
    with path.open(newline="") as file:
        for line, row in enumerate(csv.DictReader(file), start=2):
            try:
                if None in row or None in row.values():
                    raise ValueError("a line of more or fewer fields than the header's")
                for key in ("seed", "timesteps", "episodes", "mean_return", "std_return"):
                    row[key] = float(row[key])
            except (KeyError, TypeError, ValueError):
                raise ValueError(
                    f"{path} is damaged (line {line}: {row}): delete it and it is rebuilt from the run folders (a "
                    "damaged evaluations.csv among them is then named)."
                ) from None
            rows.append(row)
    if not rows:
        raise ValueError(f"{path} holds no finished run yet: train some with `python -m sb3_adama.experiments run`.")
    return rows


def learning_curves(rows: list[dict[str, Any]], x: str = "episodes") -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """
    Mean and std over seeds of the evaluations, by (env, method). The k-th evaluations of the seeds are averaged
    together (they are at the same env steps; with episodes of varying length their episode counts are averaged).

    :return: ``{(env, method): {"x": ..., "mean": ..., "std": ..., "n_seeds": ...}}``
    """
    if x not in ("episodes", "timesteps"):
        raise ValueError(f"x must be 'episodes' or 'timesteps', got {x!r}.")
    runs: dict[tuple[str, str], dict[float, list[tuple[float, float, float]]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        runs[(row["env"], row["method"])][row["seed"]].append((row["timesteps"], row[x], row["mean_return"]))
    curves = {}
    for key, seeds in runs.items():
        series = [sorted(points) for points in seeds.values()]
        length = min(len(points) for points in series)
        xs = np.array([[p[1] for p in points[:length]] for points in series])
        ys = np.array([[p[2] for p in points[:length]] for points in series])
        curves[key] = {"x": xs.mean(axis=0), "mean": ys.mean(axis=0), "std": ys.std(axis=0), "n_seeds": len(series)}
    return curves


def figure_learning_curves(
    rows: list[dict[str, Any]],
    x: str = "episodes",
    envs: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
) -> Any:
    """
    Figure 3: one panel per env, one line (mean) and band (± std over seeds) per method, each method in the colour of
    its place in ``methods`` (default: the order the rows list them in) in every panel, with or without the others.
    """
    env_label, method_label = _labels()
    curves = learning_curves(rows, x)
    envs = list(envs or dict.fromkeys(env for env, _ in curves))
    methods = list(methods or dict.fromkeys(method for _, method in curves))
    figure, axes = _grid(len(envs))
    for ax, env in zip(axes, envs):
        for index, method in enumerate(methods):
            curve = curves.get((env, method))
            if curve is None:
                continue
            colour = f"C{index % 10}"
            ax.plot(curve["x"], curve["mean"], label=f"{method_label(method)} ({curve['n_seeds']})", color=colour)
            ax.fill_between(
                curve["x"], curve["mean"] - curve["std"], curve["mean"] + curve["std"], color=colour, alpha=0.2
            )
        ax.set_title(env_label(env))
        ax.set_xlabel("episodes" if x == "episodes" else "env steps")
        ax.set_ylabel("mean team return")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small", title="method (seeds)", title_fontsize="small")
    return figure


# ---------------------------------------------------------------------------------------------- tensorboard figures


def run_folders(input_dir: str | pathlib.Path) -> list[tuple[pathlib.Path, dict[str, Any]]]:
    """Every run folder under ``input_dir`` (finished or not) with the settings from its ``config.json``."""
    out = []
    for path in sorted(pathlib.Path(input_dir).glob("*/*/*/seed_*/config.json")):
        out.append((path.parent, json.loads(path.read_text())["settings"]))
    return out


def _event_records(path: pathlib.Path) -> Any:
    """
    The serialized records of one tensorboard event file (TFRecord framing: a little-endian uint64 length, its
    masked CRC, the data and its CRC). The CRCs are not checked; a record cut short at the end of the file (a run
    killed while writing) ends the file.
    """
    data = path.read_bytes()
    position = 0
    while position + 12 <= len(data):
        (length,) = struct.unpack_from("<Q", data, position)
        stop = position + 12 + length
        if stop + 4 > len(data):
            return
        yield data[position + 12 : stop]
        position = stop + 4


def _scalar_value(value: Any) -> float | None:
    """
    A summary value as a float: a scalar logged by SB3 / torch (``simple_value``) or a one-element numeric tensor
    (TF2's ``tf.summary.scalar``); ``None`` for anything else (histograms, images, text, larger tensors).
    """
    kind = value.WhichOneof("value")
    if kind == "simple_value":
        return float(value.simple_value)
    if kind == "tensor":
        from tensorboard.util import tensor_util

        try:
            array = tensor_util.make_ndarray(value.tensor)
        except (TypeError, ValueError):
            return None
        if array.size == 1 and (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
            return float(array.reshape(-1)[0])
    return None


def read_scalars(run_dir: str | pathlib.Path, prefixes: Sequence[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """
    The tensorboard scalars whose tags start with one of ``prefixes``, from every event file under ``run_dir``
    (a run folder, or one tensorboard run such as ``tb/MADDPG_1``). A run folder's ``scalars_carried.npz``
    (:func:`write_carried_scalars`) is read as its first event file; a run folder without either but with the digest
    ``scalars.csv`` (:func:`write_scalar_digest`) gives the digest's binned values.

    Each file is read once, in the order the files were started. A run that resumed from a checkpoint wrote a new
    file that repeats the steps its interrupted process had logged after the checkpoint: from the first step a later
    file logs anything at, its values replace the earlier files' values (of every tag), so every step is counted
    once, with the values of the run that went on.

    :return: ``{tag: (env steps, values)}``, sorted by step
    """
    from tensorboard.compat.proto import event_pb2

    run_dir = pathlib.Path(run_dir)
    carried = run_dir / CARRIED
    if not any(run_dir.glob("**/events.out.tfevents.*")) and not carried.is_file() and (run_dir / DIGEST).is_file():
        return _read_digest(run_dir / DIGEST, prefixes)
    files = []
    if carried.is_file():
        carried_series = _read_carried(carried, prefixes)
        first = min((points[0][0] for points in carried_series.values() if points), default=math.inf)
        files.append((-math.inf, str(carried), first, carried_series))
    for events in run_dir.glob("**/events.out.tfevents.*"):
        series: dict[str, list[tuple[int, float]]] = defaultdict(list)
        started, first_step = math.inf, math.inf
        for record in _event_records(events):
            event = event_pb2.Event.FromString(record)
            started = min(started, event.wall_time)
            if event.summary.value:
                first_step = min(first_step, event.step)
            for value in event.summary.value:
                if value.tag.startswith(tuple(prefixes)):
                    number = _scalar_value(value)
                    if number is not None:
                        series[value.tag].append((event.step, number))
        files.append((started, str(events), first_step, series))
    merged: dict[str, list[tuple[int, float]]] = defaultdict(list)
    for _, _, first_step, series in sorted(files, key=lambda item: item[:2]):
        for tag in merged:
            merged[tag] = [point for point in merged[tag] if point[0] < first_step]
        for tag, points in series.items():
            merged[tag].extend(points)
    out = {}
    for tag, points in merged.items():
        points.sort(key=lambda point: point[0])
        out[tag] = (np.array([p[0] for p in points], dtype=float), np.array([p[1] for p in points], dtype=float))
    return out


def write_scalar_digest(
    run_dir: str | pathlib.Path, prefixes: Sequence[str] = ("lr/", "adama/"), points: int = 1000
) -> pathlib.Path | None:
    """
    Write ``run_dir/scalars.csv``, the run's tensorboard scalars of ``prefixes`` averaged over ``points`` equal bins
    per tag (as the figures bin them: at ``--points`` equal to ``points`` they are drawn the same from it, at fewer
    from means of its bins, nearly the same), a few hundred kilobytes that can be kept where the logs cannot.
    :func:`read_scalars` reads it for a run folder without tensorboard logs. Nothing is written for a run without
    such scalars.

    :return: the file written, or ``None``
    """
    run_dir = pathlib.Path(run_dir)
    scalars = read_scalars(run_dir, prefixes)
    if not scalars:
        return None
    path = run_dir / DIGEST
    fresh = path.with_name(path.name + ".tmp")
    with fresh.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["tag", "step", "value"])
        for tag in sorted(scalars):
            steps, values = _bin(*scalars[tag], points)
            writer.writerows((tag, repr(float(step)), repr(float(value))) for step, value in zip(steps, values))
    fresh.replace(path)
    return path


def write_carried_scalars(run_dir: str | pathlib.Path, prefixes: Sequence[str]) -> pathlib.Path | None:
    """
    Write ``run_dir/scalars_carried.npz``: the scalars of ``prefixes`` that the run logged so far (its event files
    and what it carried already), every value (tensorboard keeps them as float32, and so does this), so that a run
    continued on another machine from its portable checkpoint, which starts its logs again, is read whole:
    :func:`read_scalars` takes the file as the run's first event file.

    :return: the file written, or ``None`` when there are no such scalars
    """
    run_dir = pathlib.Path(run_dir)
    scalars = read_scalars(run_dir, prefixes)
    if not scalars:
        return None
    tags = sorted(scalars)
    arrays = {"__tags__": np.array(json.dumps(tags))}
    for i, tag in enumerate(tags):
        steps, values = scalars[tag]
        arrays[f"steps_{i}"] = steps.astype(np.int64)
        arrays[f"values_{i}"] = values.astype(np.float32)
    path = run_dir / CARRIED
    fresh = path.with_name(path.name + ".tmp")
    with fresh.open("wb") as file:
        np.savez_compressed(file, **arrays)
    fresh.replace(path)
    return path


def _read_carried(path: pathlib.Path, prefixes: Sequence[str]) -> dict[str, list[tuple[int, float]]]:
    with np.load(path, allow_pickle=False) as saved:
        tags = json.loads(str(saved["__tags__"]))
        return {
            tag: list(zip(saved[f"steps_{i}"].tolist(), saved[f"values_{i}"].astype(float).tolist()))
            for i, tag in enumerate(tags)
            if tag.startswith(tuple(prefixes))
        }


def _read_digest(path: pathlib.Path, prefixes: Sequence[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The binned scalars of a digest (:func:`write_scalar_digest`) whose tags start with one of ``prefixes``."""
    merged: dict[str, list[tuple[float, float]]] = defaultdict(list)
    with path.open(newline="") as file:
        for row in csv.DictReader(file):
            if row["tag"].startswith(tuple(prefixes)):
                merged[row["tag"]].append((float(row["step"]), float(row["value"])))
    return {
        tag: (np.array([p[0] for p in points]), np.array([p[1] for p in points])) for tag, points in merged.items()
    }


def _bin(x: np.ndarray, y: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Means over ``points`` equal bins, when there are more values than that."""
    if len(x) <= points:
        return x, y
    edges = np.linspace(0, len(x), points + 1).astype(int)
    return (
        np.array([x[a:b].mean() for a, b in itertools.pairwise(edges)]),
        np.array([y[a:b].mean() for a, b in itertools.pairwise(edges)]),
    )


def _x_axis(run_dir: pathlib.Path, steps: np.ndarray, x: str) -> np.ndarray:
    """Env steps, or episodes interpolated from the run's evaluations (which record both)."""
    path = run_dir / "evaluations.csv"
    if x == "timesteps" or not path.is_file():
        return steps
    with path.open(newline="") as file:
        rows = list(csv.DictReader(file))
    if len(rows) < 2:
        return steps
    return np.interp(steps, [float(r["timesteps"]) for r in rows], [float(r["episodes"]) for r in rows])


def _select(
    inputs: Sequence[str | pathlib.Path],
    labels: Sequence[str] | None,
    controllers: Sequence[str],
    algo: str | None,
    envs: Sequence[str] | None,
    methods: Sequence[str] | None,
    seed: int,
) -> dict[tuple[str, str], list[tuple[pathlib.Path, dict[str, Any]]]]:
    """
    Run folders of seed ``seed`` whose controller is one of ``controllers``, grouped by (algo, env); with
    ``labels``, each input's label replaces its runs' method name.
    """
    groups: dict[tuple[str, str], list[tuple[pathlib.Path, dict[str, Any]]]] = defaultdict(list)
    for index, input_dir in enumerate(inputs):
        folders = run_folders(input_dir)
        if labels:
            found = [settings["method"] for _, settings in folders]
            check_one_method_per_label(input_dir, labels[index], [m for m in found if not methods or m in methods])
        for run_dir, settings in folders:
            if settings["seed"] != seed or settings["model_kwargs"].get("lr_controller") not in controllers:
                continue
            if (algo and settings["algo"] != algo) or (envs and settings["env"] not in envs):
                continue
            if methods and settings["method"] not in methods:
                continue
            if labels:
                settings = {**settings, "method": labels[index]}
            groups[(settings["algo"], settings["env"])].append((run_dir, settings))
    return groups


class NothingToDraw(ValueError):
    """No run of a tensorboard figure has the scalars it draws."""


def _tag_order(tags: Any, prefixes: Sequence[str]) -> list[str]:
    """
    ``tags`` in the order of the ``prefixes`` they start with, then by name with numbers in numeric order (agent_2
    before agent_10): one order for every panel of a figure, so that each tag keeps its colour whatever order a run
    logged (or carried, or digested) its tags in.
    """

    def key(tag: str) -> tuple[int, list[Any]]:
        first = next((i for i, prefix in enumerate(prefixes) if tag.startswith(prefix)), len(prefixes))
        return first, [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", tag)]

    return sorted(tags, key=key)


def _tensorboard_figures(
    kind: str,
    inputs: Sequence[str | pathlib.Path],
    labels: Sequence[str] | None,
    output: str | pathlib.Path,
    formats: Sequence[str],
    x: str,
    algo: str | None,
    envs: Sequence[str] | None,
    methods: Sequence[str] | None,
    seed: int,
    points: int,
    m_values: Sequence[float],
    until: int | None = None,
) -> list[pathlib.Path]:
    from tqdm import tqdm

    env_label, method_label = _labels()
    controllers = DIRECTION_CONTROLLERS if kind == "actor-rates" else MAGNITUDE_CONTROLLERS
    prefixes = {"actor-rates": ["lr/actor_direction/"], "rates": ["lr/critic", "lr/actor_norm"]}.get(
        kind, ["adama/critic_contribution", "adama/m"]
    )
    groups = _select(inputs, labels, controllers, algo, envs, methods, seed)
    read = {}
    for runs in groups.values():
        for run_dir, _ in runs:
            scalars = read_scalars(run_dir, prefixes)
            if until is not None:
                scalars = {tag: (s[s <= until], v[s <= until]) for tag, (s, v) in scalars.items()}
            read[run_dir] = {tag: values for tag, values in scalars.items() if len(values[0])}
    empty = [str(run_dir) for run_dir, scalars in read.items() if not scalars]
    if empty:
        message = (
            f"{len(empty)} of {len(read)} run(s) have no {' or '.join(prefixes)} scalars to draw in the {kind} "
            f"figure{'' if until is None else f' up to --until {until:,}'}, e.g. {', '.join(empty[:3])}: their tb/ "
            "folder is gone (or they were trained without tensorboard logs, or made no gradient step)."
        )
        if len(empty) == len(read):
            raise NothingToDraw(message)
        print(f"warning: {message} Their panels are left empty.", file=sys.stderr)
    paths: list[pathlib.Path] = []
    for (group_algo, env), runs in tqdm(groups.items(), desc=kind, unit="env", file=sys.stderr):
        figure, axes = _grid(len(runs))
        drawn = _tag_order({tag for run_dir, _ in runs for tag in read[run_dir] if tag != "adama/m"}, prefixes)
        for ax, (run_dir, settings) in zip(axes, runs):
            scalars = read[run_dir]
            for tag in (tag for tag in drawn if tag in scalars):
                xs, ys = _bin(_x_axis(run_dir, scalars[tag][0], x), scalars[tag][1], points)
                label = {"lr/critic": "$l_c$", "lr/actor_norm": r"$\|l_a\|$"}.get(tag, tag.rsplit("/", 1)[-1])
                ax.plot(xs, ys, label=label, linewidth=1.0, color=f"C{drawn.index(tag) % 10}")
            if kind == "critic-contribution":
                run_m = scalars.get("adama/m")
                lines = sorted({*m_values, *([float(run_m[1][-1])] if run_m is not None and len(run_m[1]) else [])})
                for m in lines:
                    ax.axhline(m, linestyle="--", linewidth=0.8, color="black")
                    ax.annotate(
                        f"m = {m:g}", (0, m), xycoords=("axes fraction", "data"), fontsize="x-small", va="bottom"
                    )
                if scalars:
                    ax.set_yscale("log")
            ax.set_title(f"{method_label(settings['method'])}, {env_label(env)}, seed {seed}", fontsize="medium")
            ax.set_xlabel("episodes" if x == "episodes" else "env steps")
            ax.set_ylabel(
                {"actor-rates": r"$l_{a_i} / \|l_a\|$", "rates": "learning rate"}.get(kind, "critic contribution")
            )
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize="small")
        name = f"{kind.replace('-', '_')}_{group_algo}_{env.replace('/', '-')}_seed{seed}"
        paths += save(figure, output, name, formats)
    return paths


# ---------------------------------------------------------------------------------------------- command line


def make_figures(
    kinds: Sequence[str],
    input_dir: str | pathlib.Path | Sequence[str | pathlib.Path],
    output: str | pathlib.Path,
    formats: Sequence[str] = ("png", "pdf"),
    x: str = "episodes",
    algo: str | None = None,
    envs: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    seed: int = 0,
    points: int = 1000,
    m_values: Sequence[float] = (),
    labels: Sequence[str] | None = None,
    until: int | None = None,
) -> list[pathlib.Path]:
    """
    Write the figures ``kinds`` (see :data:`KINDS`) from the experiment logs in ``input_dir`` to ``output``.

    :param kinds: which figures
    :param input_dir: an ``experiments run`` output folder, or several
    :param output: where the figures go
    :param formats: file formats, e.g. ``("png", "pdf")``
    :param x: the x-axis, ``"episodes"`` or ``"timesteps"``
    :param algo: only this algorithm's runs (default: all)
    :param envs: only these env ids (default: all)
    :param methods: only these methods (default: all)
    :param seed: the seed of the tensorboard figures
    :param points: at most this many points per tensorboard curve
    :param m_values: extra m values to draw in ``critic-contribution`` (the run's own m is always drawn)
    :param labels: one name per input folder, which replaces the method names of its runs: to compare runs of
        one method under other settings (e.g. m = 40 and m = 60), trained into separate folders
    :param until: draw only what the runs logged at or before this env step (evaluations and tensorboard values):
        runs of different budgets at a common one
    :return: the paths written
    """
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown or not kinds:
        raise ValueError(f"Unknown figure kinds {unknown}: choose among {KINDS} (or all).")
    if x not in ("episodes", "timesteps"):
        raise ValueError(f"x must be 'episodes' or 'timesteps', got {x!r}.")
    if until is not None and until < 1:
        raise ValueError(f"--until must be a positive number of env steps, got {until}.")
    inputs = [input_dir] if isinstance(input_dir, (str, pathlib.Path)) else list(input_dir)
    if not inputs:
        raise ValueError("No input folder: pass --input with the OUTPUT of `experiments run`.")
    for folder in inputs:
        if not pathlib.Path(folder).is_dir():
            raise ValueError(f"{str(folder)!r} is not a folder: pass --input with the OUTPUT of `experiments run`.")
    if labels is not None and len(labels) != len(inputs):
        raise ValueError(f"{len(labels)} labels for {len(inputs)} inputs: give one label per --input.")
    paths: list[pathlib.Path] = []
    if "curves" in kinds:
        rows = []
        for index, folder in enumerate(inputs):
            selected = [
                row for row in load_results(folder)
                if not ((algo and row["algo"] != algo) or (envs and row["env"] not in envs))
                and not (methods and row["method"] not in methods)
                and not (until is not None and row["timesteps"] > until)
            ]  # fmt: skip
            if labels:
                check_one_method_per_label(folder, labels[index], [row["method"] for row in selected])
            rows += [{**row, "method": labels[index]} if labels else row for row in selected]
        # One order, and so one colour per method, in every algorithm's figure.
        order = list(labels or methods or dict.fromkeys(row["method"] for row in rows))
        for group_algo in dict.fromkeys(row["algo"] for row in rows):
            figure = figure_learning_curves([row for row in rows if row["algo"] == group_algo], x, envs, order)
            paths += save(figure, output, f"curves_{group_algo}", formats)
    skipped = []
    for kind in kinds:
        if kind != "curves":
            try:
                paths += _tensorboard_figures(
                    kind, inputs, labels, output, formats, x, algo, envs, methods, seed, points, m_values, until
                )
            except NothingToDraw as nothing:
                skipped.append(str(nothing))
    if skipped and not paths:
        raise ValueError(" ".join(skipped) + " Nothing to draw.")
    for message in skipped:
        print(f"warning: {message} That figure is left out.", file=sys.stderr)
    return paths


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_adama.plot",
        description="The paper's figures (learning curves, Fig. 3; normalised actor rates, Figs. 4-5; l_c and ||l_a||, "
        "Fig. 6; critic contribution against m, Fig. 8b) from the logs of `python -m sb3_adama.experiments run`, "
        "written as OUTPUT/<figure>.png and .pdf.",
    )
    parser.add_argument("kind", nargs="+", choices=[*KINDS, "all"], help="which figures")
    parser.add_argument(
        "--input",
        action="append",
        help="the experiments' output folder; repeat it to draw runs of several (default: runs/experiments)",
    )
    parser.add_argument(
        "--labels",
        help="comma-separated names, one per --input, which replace the method names of its runs (to compare one "
        "method trained with other settings into separate folders)",
    )
    parser.add_argument("--output", default="figures", help="where the figures go (default: %(default)s)")
    parser.add_argument("--formats", default="png,pdf", help="comma-separated file formats (default: %(default)s)")
    parser.add_argument(
        "--x", choices=("episodes", "timesteps"), default="episodes", help="x-axis (default: %(default)s)"
    )
    parser.add_argument("--algo", help="only this algorithm's runs")
    parser.add_argument(
        "--env", action="append", help="only these envs (ids or MPE short names; repeat or comma-separate)"
    )
    parser.add_argument("--methods", help="only these comma-separated methods")
    parser.add_argument("--seed", type=int, default=0, help="seed of the tensorboard figures (default: %(default)s)")
    parser.add_argument(
        "--points", type=int, default=1000, help="points per tensorboard curve at most (default: %(default)s)"
    )
    parser.add_argument(
        "--m", default="", help="comma-separated m values to draw in critic-contribution, e.g. 40,50,60"
    )
    parser.add_argument(
        "--until",
        type=int,
        metavar="STEPS",
        help="draw only what the runs logged at or before this env step: runs of different budgets at a common one "
        "(a run that ended before it is drawn as far as it went; `experiments table --until` refuses it)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        from sb3_adama.experiments.config import resolve_env_id

        kinds = list(KINDS) if "all" in args.kind else list(dict.fromkeys(args.kind))
        envs = [resolve_env_id(e.strip()) for value in args.env or [] for e in value.split(",") if e.strip()] or None
        methods = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else None
        formats = [f.strip().lstrip(".") for f in args.formats.split(",") if f.strip()]
        if not formats:
            raise ValueError("--formats needs at least one format, e.g. png.")
        try:
            m_values = [float(m) for m in args.m.split(",") if m.strip()]
        except ValueError:
            raise ValueError(f"--m takes comma-separated numbers, got {args.m!r}.") from None
        if args.points < 2:
            raise ValueError("--points must be >= 2.")
        labels = [label.strip() for label in args.labels.split(",")] if args.labels else None
        paths = make_figures(
            kinds, args.input or ["runs/experiments"], args.output, formats, args.x, args.algo, envs, methods,
            args.seed, args.points, m_values, labels, args.until,
        )  # fmt: skip
    except ValueError as error:
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    for path in paths:
        print(path)
    if not paths:
        found = [settings for folder in args.input or ["runs/experiments"] for _, settings in run_folders(folder)]
        held = {key: sorted({str(s[key]) for s in found}) for key in ("algo", "env", "method", "seed")}
        print(
            "No figure written: no run matches --algo, --env, --methods and --seed. The inputs hold "
            + "; ".join(f"{key}s {values}" for key, values in held.items())
            + ". The rates, actor-rates and critic-contribution figures draw only runs whose controller adapts "
            "(not fixed rates), and only where the runs made gradient steps.",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
