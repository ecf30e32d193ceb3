"""
How AdaMa split the actors' rate among the agents, run by run: each agent's share of ||l_a|| (the logged
lr/actor_direction/<agent>, l_a_i / ||l_a||; 1/sqrt(N) each when the split is even) averaged over the last 80% of
the logged updates, and the share of those updates in which the agent's part was below ``--starved`` (0.05: that
actor barely learns), beside the run's final return. One row per finished run (``--running``: and per run still
training, so far), as seeds can split differently.
Reads the runs' tensorboard logs, or where they are gone the binned scalars docs/results/scalar_digest.py kept
(the run's scalars.csv):

    python docs/results/directions.py docs/results/raw/mujoco_learn --methods adama_adam
"""

from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np

from sb3_adama.experiments.config import env_label, env_sort_key
from sb3_adama.plot import read_scalars, run_folders

PREFIX = "lr/actor_direction/"


def run_directions(run_dir: pathlib.Path, starved: float) -> dict[str, tuple[float, float]] | None:
    """``{agent: (mean share, fraction of updates below starved)}`` over the last 80% of the logged updates."""
    scalars = read_scalars(run_dir, [PREFIX])
    if not scalars:
        return None
    out = {}
    for tag, (_, values) in sorted(scalars.items()):
        late = values[len(values) // 5 :]
        out[tag[len(PREFIX) :]] = (float(np.mean(late)), float(np.mean(late < starved)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("input", type=pathlib.Path, help="an `experiments run` output folder")
    parser.add_argument("--methods", default="adama", help="comma-separated methods (default: %(default)s)")
    parser.add_argument(
        "--starved", type=float, default=0.05, help="a share below this counts as starved (default: %(default)s)"
    )
    parser.add_argument("--running", action="store_true", help="also the runs still training (their steps so far)")
    args = parser.parse_args()
    methods = args.methods.split(",")
    rows = []
    for run_dir, settings in run_folders(args.input):
        done = run_dir / "done.json"
        if settings["method"] not in methods or not (done.is_file() or args.running):
            continue
        directions = run_directions(run_dir, args.starved)
        if directions is not None:
            final = json.loads(done.read_text()).get("final_mean_return") if done.is_file() else None
            rows.append((settings.get("algo", "maddpg"), settings["env"], settings["method"], settings["seed"], final,
                         directions))  # fmt: skip
    print(f"| algo | env | method | seed | final return | share of ‖l_a‖ by agent (in brackets: % of updates below "
          f"{args.starved:g}), last 80% |")  # fmt: skip
    print("|---|---|---|---:|---:|---|")
    for algo, env, method, seed, final, directions in sorted(rows, key=lambda r: (env_sort_key(r[1]), r[:4])):
        cells = ", ".join(f"{agent} {share:.3f} ({100 * low:.0f})" for agent, (share, low) in directions.items())
        final_text = "–" if final is None else f"{final:,.1f}"
        print(f"| {algo.upper()} | {env_label(env)} | {method} | {seed} | {final_text} | {cells} |")


if __name__ == "__main__":
    main()
