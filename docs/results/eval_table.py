"""
The evaluations of every run of `experiments run` output folders as one table: a row per run (env, method,
seed), the mean return of its evaluation episodes every ``--every`` env steps (and the last one), what a long run
has reached so far included:

    python docs/results/eval_table.py docs/results/raw/mujoco_learn --every 20000

With ``--at STEP``, the runs of each (algo, env, method) as they stood at that env step instead, runs still training
included, over all the folders given: the mean over seeds ± its standard error, and each seed's return (the value
in its ``STEP`` column of the table above). Runs that have not reached it are named, not counted:

    python docs/results/eval_table.py docs/results/raw/mujoco_default docs/results/raw/mujoco_long --at 300000 \
        --env sb3_adama/HalfCheetah-2x3-v0
"""

from __future__ import annotations

import argparse
import csv
import math
import pathlib

import numpy as np

from sb3_adama.experiments.config import env_label, env_sort_key
from sb3_adama.plot import run_folders


def rows(
    input_dir: pathlib.Path | list[pathlib.Path], every: int
) -> tuple[list[int], list[tuple[list[str], dict[int, float]]]]:
    """The columns (env steps) and, per run, its labels and mean returns by env step (over one folder or several)."""
    runs = []
    folders = [input_dir] if isinstance(input_dir, pathlib.Path) else input_dir
    for folder, config in (run for path in folders for run in run_folders(path)):
        path = folder / "evaluations.csv"
        if not path.is_file():
            continue
        with path.open() as file:
            returns = {int(r["timesteps"]): float(r["mean_return"]) for r in csv.DictReader(file)}
        if not returns:
            continue
        # An evaluation falls at the first env step at or past its multiple of eval_freq (20,001 with 3 env copies,
        # say): each column k * every holds the first evaluation at or past it, then the run's last one.
        kept: dict[int, float] = {}
        shown: set[int] = set()
        for t in sorted(returns):
            if t // every * every not in kept:
                kept[t // every * every] = returns[t]
                shown.add(t)
        last = max(returns)
        if last not in shown:
            kept[last] = returns[last]
        done = (folder / "done.json").is_file()
        labels = [config["algo"], env_label(config["env"]), config["method"], str(config["seed"]),
                  "finished" if done else f"at {last:,}"]  # fmt: skip
        key = (env_sort_key(config["env"]), config["algo"], config["method"], config["seed"])
        runs.append((key, labels, kept))
    runs.sort(key=lambda run: run[0])
    steps = sorted({t for _, _, kept in runs for t in kept})
    return steps, [(labels, kept) for _, labels, kept in runs]


def at_step(table: list[tuple[list[str], dict[int, float]]], step: int) -> str:
    """The runs of each (algo, env, method) at env step ``step``: mean ± standard error over seeds, and each seed."""
    groups: dict[tuple[str, str, str], dict[str, float]] = {}
    short: dict[tuple[str, str, str], list[str]] = {}
    for labels, kept in table:
        algo, env, method, seed, _ = labels
        key = (algo, env, method)
        if seed in groups.get(key, {}) or seed in short.get(key, []):
            raise ValueError(f"{algo} {env} {method} seed {seed} is in two of the folders: give each run once.")
        if step in kept:
            groups.setdefault(key, {})[seed] = kept[step]
        else:
            short.setdefault(key, []).append(seed)
    lines = [
        f"| algo | env | method | seeds | mean ± s.e. at {step:,} | each seed | no evaluation at {step:,} (yet) |",
        "|---|---|---|---:|---:|---|---|",
    ]
    for key in sorted(set(groups) | set(short), key=lambda key: (key[1], key[0], key[2])):
        values = groups.get(key, {})
        returns = np.array(list(values.values()))
        mean = f"{returns.mean():,.1f}" if len(returns) else "–"
        if len(returns) > 1:
            mean += f" ± {np.std(returns, ddof=1) / math.sqrt(len(returns)):,.1f}"
        each = ", ".join(
            f"{seed}: {value:,.1f}" for seed, value in sorted(values.items(), key=lambda item: int(item[0]))
        )
        behind = ", ".join(sorted(short.get(key, []), key=int)) or "–"
        lines.append(f"| {' | '.join(key)} | {len(returns)} | {mean} | {each or '–'} | {behind} |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("input", type=pathlib.Path, nargs="+", help="`experiments run` output folders")
    parser.add_argument("--every", type=int, default=20000, help="a column every this many env steps")
    parser.add_argument("--at", type=int, help="instead, each (algo, env, method) at this env step, over its seeds")
    parser.add_argument("--env", help="comma-separated env ids to keep (default: all)")
    parser.add_argument("--methods", help="comma-separated methods to keep (default: all)")
    args = parser.parse_args()
    if args.every < 1:
        parser.error(f"--every must be >= 1, got {args.every}")
    if args.at is not None and (args.at < 0 or args.at % args.every):
        parser.error(f"--at must be an env step >= 0 and a multiple of --every ({args.every:,}), got {args.at:,}")
    _, table = rows(args.input, args.every)
    if args.env:
        envs = {env_label(env) for env in args.env.split(",")}
        table = [(labels, kept) for labels, kept in table if labels[1] in envs]
    if args.methods:
        methods = set(args.methods.split(","))
        table = [(labels, kept) for labels, kept in table if labels[2] in methods]
    if not table:
        parser.error(f"no evaluations.csv under {', '.join(map(str, args.input))} (of those envs and methods)")
    if args.at is not None:
        try:
            print(at_step(table, args.at))
        except ValueError as error:
            parser.error(str(error))
        return 0
    steps = sorted({t for _, kept in table for t in kept})
    print("| algo | env | method | seed | run | " + " | ".join(f"{t:,}" for t in steps) + " |")
    print("|---|---|---|---:|---|" + "---:|" * len(steps))
    for labels, kept in table:
        cells = [f"{kept[t]:,.0f}" if t in kept else "" for t in steps]
        print("| " + " | ".join(labels + cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
