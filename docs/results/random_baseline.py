"""
The return of uniformly random joint actions, the floor every method of docs/RESULTS.md starts from, in the envs of
a config, from the same evaluation seed as the study's evaluations:

    python docs/results/random_baseline.py --env gt cn pp cl mpe2.simple_spread_v3 --episodes 1000

Prints a Markdown table: env, episodes, mean team return ± its standard error (and the std over episodes).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from sb3_adama.envs.registry import env_label, make_env, resolve_env_id
from sb3_adama.experiments.config import load_entry, split_entry
from sb3_adama.experiments.runner import EVAL_SEED


def random_returns(env_id: str, env_kwargs: dict, episodes: int, seed: int = EVAL_SEED) -> np.ndarray:
    """Team returns of ``episodes`` episodes of uniformly random actions (16 env copies stepped together)."""
    n_envs = min(16, episodes)
    env = make_env(env_id, n_envs, seed, env_kwargs)
    env.action_space.seed(seed)
    returns: list[float] = []
    running = np.zeros(n_envs)
    env.reset()
    while len(returns) < episodes:
        actions = np.stack([env.action_space.sample() for _ in range(n_envs)])
        _, rewards, dones, _ = env.step(actions)
        running += rewards
        for index in np.flatnonzero(dones):
            returns.append(float(running[index]))
            running[index] = 0.0
    env.close()
    return np.array(returns[:episodes])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", nargs="+", required=True, help="env ids or MPE short names")
    parser.add_argument("--conf-file", default="docs/results/study_maddpg.yml", help="where each env's env_kwargs are")
    parser.add_argument("--episodes", type=int, default=1000)
    args = parser.parse_args()
    print("| env | episodes | random actions: mean team return ± s.e. | std over episodes |")
    print("|---|---:|---:|---:|")
    for name in args.env:
        env_id = resolve_env_id(name)
        env_kwargs = split_entry(load_entry(args.conf_file, env_id)).env_kwargs
        returns = random_returns(env_id, env_kwargs, args.episodes)
        error = returns.std(ddof=1) / math.sqrt(len(returns))
        print(f"| {env_label(env_id)} | {len(returns)} | {returns.mean():.2f} ± {error:.2f} | {returns.std():.2f} |")


if __name__ == "__main__":
    main()
