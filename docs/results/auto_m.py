"""
The m that m="auto" chose in every AdaMa run of a stage (the mean critic contribution of its first 100 updates,
logged as adama/m), beside the paper's hand-set m (Table 1), and the rates AdaMa then held: the mean l_c and ||l_a||
over the last 80% of the logged updates. Reads the runs' tensorboard logs, or where they are gone the numbers
docs/results/scalar_digest.py kept from them (the run's rates.json):

    python docs/results/auto_m.py runs/study/mpe --methods adama,adaptive_magnitude
"""

from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np

from sb3_adama.experiments.config import env_label, env_sort_key
from sb3_adama.plot import CARRIED, read_scalars, run_folders

PAPER_M = {
    "sb3_adama/GoingTogether-v0": 10,
    "sb3_adama/CooperativeNavigation-v0": 5,
    "sb3_adama/PredatorPrey-v0": 50,
    "sb3_adama/Clustering-v0": 80,
}


def run_rates(run_dir: pathlib.Path) -> tuple[float, float, float] | None:
    """(m chosen, mean l_c, mean ||l_a|| over the last 80% of the logged updates) of one run, or None without them."""
    digest = read_digest(run_dir)
    if digest is not None:
        return tuple(digest["rates"]) if digest.get("rates") is not None else None
    scalars = read_scalars(run_dir, ["adama/m", "lr/critic", "lr/actor_norm"])
    if "adama/m" not in scalars:
        return None
    late = {tag: values[len(values) // 5 :] for tag, (_, values) in scalars.items()}
    return float(scalars["adama/m"][1][-1]), float(np.mean(late["lr/critic"])), float(np.mean(late["lr/actor_norm"]))


def read_digest(run_dir: pathlib.Path) -> dict | None:
    """A run's rates.json (docs/results/scalar_digest.py) when its tensorboard logs are gone; else None."""
    path = run_dir / "rates.json"
    if any(run_dir.glob("tb/**/events.out.tfevents.*")) or (run_dir / CARRIED).is_file() or not path.is_file():
        return None
    return json.loads(path.read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("input", type=pathlib.Path, help="an `experiments run` output folder")
    parser.add_argument("--methods", default="adama", help="comma-separated methods (default: %(default)s)")
    args = parser.parse_args()
    methods = args.methods.split(",")
    rows: dict[tuple[str, str, str], list[tuple[float, float, float]]] = {}
    for run_dir, settings in run_folders(args.input):
        if settings["method"] not in methods or not (run_dir / "done.json").is_file():
            continue
        rates = run_rates(run_dir)
        if rates is not None:
            rows.setdefault((settings.get("algo", "maddpg"), settings["env"], settings["method"]), []).append(rates)
    print(
        "| env | method | seeds | m chosen (mean; min–max) | the paper's m | mean l_c, last 80% "
        "| mean ‖l_a‖, last 80% |"
    )
    print("|---|---|---:|---:|---:|---:|---:|")
    # MADDPG's and DOP's runs of one method are rows of their own (named by algorithm where the stage has both).
    algos = {algo for algo, _, _ in rows}
    order = sorted(rows, key=lambda key: (env_sort_key(key[1]), key))
    for algo, env, method in order:
        values = np.array(rows[algo, env, method])
        m = values[:, 0]
        name = f"{algo.upper()} {method}" if len(algos) > 1 else method
        print(
            f"| {env_label(env)} | {name} | {len(values)} | {m.mean():.3g}; {m.min():.3g}–{m.max():.3g} "
            f"| {PAPER_M.get(env, '–')} | {values[:, 1].mean():.4f} | {values[:, 2].mean():.4f} |"
        )


if __name__ == "__main__":
    main()
