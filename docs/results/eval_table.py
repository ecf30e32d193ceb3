"""
The evaluations of every run of an `experiments run` output folder as one table: a row per run (env, method,
seed), the mean return of its evaluation episodes every ``--every`` env steps (and the last one), what a long run
has reached so far included:

    python docs/results/eval_table.py docs/results/raw/mujoco_learn --every 20000
"""

from __future__ import annotations

import argparse
import csv
import pathlib

from sb3_adama.experiments.config import env_label, env_sort_key
from sb3_adama.plot import run_folders


def rows(input_dir: pathlib.Path, every: int) -> tuple[list[int], list[tuple[list[str], dict[int, float]]]]:
    """The columns (env steps) and, per run, its labels and mean returns by env step."""
    runs = []
    for folder, config in run_folders(input_dir):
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("input", type=pathlib.Path, help="an `experiments run` output folder")
    parser.add_argument("--every", type=int, default=20000, help="a column every this many env steps")
    args = parser.parse_args()
    if args.every < 1:
        parser.error(f"--every must be >= 1, got {args.every}")
    steps, table = rows(args.input, args.every)
    if not table:
        parser.error(f"no evaluations.csv under {args.input}")
    print("| algo | env | method | seed | run | " + " | ".join(f"{t:,}" for t in steps) + " |")
    print("|---|---|---|---:|---|" + "---:|" * len(steps))
    for labels, kept in table:
        cells = [f"{kept[t]:,.0f}" if t in kept else "" for t in steps]
        print("| " + " | ".join(labels + cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
