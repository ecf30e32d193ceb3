"""
How fast each method learns: the mean evaluation return over seeds at chosen points of training (the evaluation
nearest each point, from the runs' learning curves), one table per env, one row per method. The last column is the
run's end.

    python docs/results/speed.py runs/study/mpe --at 500,1000,2000,5000
    python docs/results/speed.py runs/study/spread --x timesteps --at 50000,100000,200000
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from sb3_adama.experiments.config import env_label, env_sort_key
from sb3_adama.experiments.methods import METHODS
from sb3_adama.plot import learning_curves, load_results


def at_points(curve: dict[str, np.ndarray], points: list[float]) -> list[tuple[float, float]]:
    """(x, mean return) of the evaluation nearest each point, and of the last one."""
    out = [(float(curve["x"][i]), float(curve["mean"][i])) for i in (np.abs(curve["x"] - p).argmin() for p in points)]
    return [*out, (float(curve["x"][-1]), float(curve["mean"][-1]))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("input", type=pathlib.Path, help="an `experiments run` output folder")
    parser.add_argument("--at", required=True, help="comma-separated points of training (in --x units)")
    parser.add_argument("--x", default="episodes", choices=("episodes", "timesteps"))
    parser.add_argument("--methods", default=None, help="comma-separated methods (default: all)")
    args = parser.parse_args()
    points = [float(p) for p in args.at.split(",")]
    methods = args.methods.split(",") if args.methods else None
    rows = load_results(args.input)
    algos = list(dict.fromkeys(row["algo"] for row in rows))
    for algo in algos:
        curves = learning_curves([row for row in rows if row["algo"] == algo], args.x)
        envs = sorted({env for env, _ in curves}, key=env_sort_key)
        for env in envs:
            table = [(method, curve) for (e, method), curve in sorted(curves.items()) if e == env]
            table = [(m, c) for m, c in table if methods is None or m in methods]
            if methods:
                table.sort(key=lambda row: methods.index(row[0]))
            name = f"{algo.upper()}, {env_label(env)}" if len(algos) > 1 else env_label(env)
            print(f"{name}: mean return over seeds at about this many {args.x} (the evaluation nearest)\n")
            print("| method | " + " | ".join(f"{p:,.0f}" for p in points) + " | end |")
            print("|---|" + "---:|" * (len(points) + 1))
            for method, curve in table:
                label = METHODS[method].label if method in METHODS else method
                cells = [f"{value:.2f}" for _, value in at_points(curve, points)]
                print(f"| {label.replace('|', chr(92) + '|')} | " + " | ".join(cells) + " |")
            print()


if __name__ == "__main__":
    main()
