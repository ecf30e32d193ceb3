"""
How much eq. (3)'s pairwise (second-order) term changes the actors' contributions: for each env, the runs of two
methods with the same seed (order 1 and order 2 of the same stage) are paired update by update, and the relative
difference |c_2 − c_1| / |c_1| of every logged actor contribution (adama/actor_contribution/<agent>) is summarised
(median, 99th percentile, maximum over the logged updates, agents and seeds), with the same for the actors' rates
(lr/actor/<agent>). The paired runs start from the same weights and data; they drift apart only as far as the
term moves them.

    python docs/results/order2_term.py runs/study/tanh
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from sb3_adama.experiments.config import env_label, env_sort_key
from sb3_adama.plot import read_scalars, run_folders


def relative_differences(first: dict, second: dict, prefix: str) -> np.ndarray:
    """|b − a| / |a| over every tag starting with ``prefix`` logged by both runs, at their common steps."""
    out = []
    for tag in sorted(set(first) & set(second)):
        if not tag.startswith(prefix):
            continue
        (x1, a), (x2, b) = first[tag], second[tag]
        common, i, j = np.intersect1d(x1, x2, return_indices=True)
        if len(common):
            out.append(np.abs(b[j] - a[i]) / np.maximum(np.abs(a[i]), 1e-12))
    return np.concatenate(out) if out else np.array([])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("input", type=pathlib.Path, help="an `experiments run` output folder")
    parser.add_argument("--first", default="adaptive_direction", help="the order-1 method (default: %(default)s)")
    parser.add_argument("--second", default="adaptive_direction_2nd", help="the order-2 method (default: %(default)s)")
    args = parser.parse_args()
    runs: dict[tuple[str, str, int], pathlib.Path] = {}
    for run_dir, settings in run_folders(args.input):
        if (run_dir / "done.json").is_file():
            runs[settings["env"], settings["method"], int(settings["seed"])] = run_dir
    stats: dict[str, dict[str, list[np.ndarray]]] = {}
    for (env, method, seed), run_dir in sorted(runs.items()):
        partner = runs.get((env, args.second, seed))
        if method != args.first or partner is None:
            continue
        first = read_scalars(run_dir, ["adama/actor_contribution/", "lr/actor/"])
        second = read_scalars(partner, ["adama/actor_contribution/", "lr/actor/"])
        contribution = relative_differences(first, second, "adama/actor_contribution/")
        rate = relative_differences(first, second, "lr/actor/")
        if not len(contribution) or not len(rate):
            continue  # a pair without its logged scalars (restored without tb/ or their digest): nothing to compare
        by_env = stats.setdefault(env, {"contribution": [], "rate": []})
        by_env["contribution"].append(contribution)
        by_env["rate"].append(rate)
    print(f"Relative difference between {args.second} and {args.first}, paired by seed and update\n")
    print("| env | seeds | actor contribution: median | 99th pct | max | actor rate: median | 99th pct | max |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    order = sorted(stats, key=env_sort_key)
    for env in order:
        cells = []
        for kind in ("contribution", "rate"):
            values = np.concatenate(stats[env][kind])
            cells += [f"{q:.1e}" for q in (np.median(values), np.percentile(values, 99), values.max())]
        print(f"| {env_label(env)} | {len(stats[env]['contribution'])} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
