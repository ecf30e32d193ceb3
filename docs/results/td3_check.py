"""
Is MaMuJoCo Ant hard for the package's MADDPG, or for any TD3 at this budget? (issue 16)

Trains, on one and the same env (MaMuJoCo's Ant with ``agent_conf=None``: one agent that observes and moves the whole
robot, so MADDPG is a single-agent actor-critic there), Stable-Baselines3's own ``TD3`` and the package's ``MADDPG``
with TD3's refinements, at the same settings (zoo_configs/maddpg_mujoco.yml's Ant entry with fixed Adam 1e-3:
256x256, batch 256, one update per step, tau 0.005, 5,000 random steps, Gaussian noise 0.1, twin critics, target
smoothing 0.2 clipped at 0.5, actor every second update). Both are evaluated deterministically every
``--eval-freq`` steps. If SB3's TD3 walks and the package's MADDPG does not, the package's update is at fault;
if neither does, the budget is.

    python docs/results/td3_check.py --timesteps 100000 --output runs/study/td3_check > docs/results/tables/td3_check.md

``--learning-rate`` and ``--learning-starts`` change both learners alike (TD3's authors use 3e-4 and 25,000). A
method whose ``<output>/<method>.csv`` holds its last evaluation is not trained again (the stage resumes by
method); the table is printed from the CSVs.
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import time

import numpy as np

SETTINGS = dict(
    buffer_size=1_000_000, batch_size=256, learning_starts=5000, train_freq=1, gradient_steps=1, tau=0.005, gamma=0.99
)
TD3_SETTINGS = dict(policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5)
METHODS = ("sb3_td3", "maddpg_td3")


def make_env(seed: int):
    from sb3_adama.envs.mamujoco import make_mamujoco_env

    env = make_mamujoco_env("Ant", None)
    env.reset(seed=seed)
    return env


def make_model(method: str, env, seed: int, learning_rate: float = 1e-3, learning_starts: int = 5000):
    import torch as th
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    dims = env.action_space.shape[0]
    noise = NormalActionNoise(np.zeros(dims), 0.1 * np.ones(dims))
    settings = {**SETTINGS, "learning_starts": learning_starts}
    if method == "sb3_td3":
        return TD3(
            "MlpPolicy", env, learning_rate=learning_rate, action_noise=noise, policy_kwargs=dict(net_arch=[256, 256]),
            seed=seed, **settings, **TD3_SETTINGS,
        )  # fmt: skip
    from sb3_adama import MADDPG

    return MADDPG(
        "MlpPolicy", env, lr_controller="fixed",
        lr_controller_kwargs=dict(critic_lr=learning_rate, actor_lr_norm=learning_rate),
        action_noise=noise, exploration_initial_eps=0.0, exploration_final_eps=0.0, exploration_episodes=0,
        policy_kwargs=dict(net_arch=[256, 256], optimizer_class=th.optim.Adam, n_critics=2),
        seed=seed, **settings, **TD3_SETTINGS,
    )  # fmt: skip


def evaluate(model, env, episodes: int) -> tuple[float, float]:
    returns = []
    for _ in range(episodes):
        obs, _ = env.reset()
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns)), float(np.std(returns))


def train(method: str, args: argparse.Namespace, path: pathlib.Path) -> None:
    from stable_baselines3.common.callbacks import BaseCallback

    seed, eval_freq, episodes = args.seed, args.eval_freq, args.eval_episodes
    env, eval_env = make_env(seed), make_env(seed + 1000)
    model = make_model(method, env, seed, args.learning_rate, args.learning_starts)
    rows = [("timesteps", "mean_return", "std_return", "wall_time_s")]
    start = time.time()

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_freq == 0:
                rows.append((self.num_timesteps, *evaluate(model, eval_env, episodes), round(time.time() - start, 1)))
                print(f"{method} {rows[-1]}", flush=True)
            return True

    rows.append((0, *evaluate(model, eval_env, episodes), 0.0))
    model.learn(args.timesteps, callback=Evaluate())
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as file:
        csv.writer(file).writerows(rows)
    tmp.replace(path)  # only a finished method's CSV exists


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--eval-freq", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--learning-rate", type=float, default=1e-3, help="every network's (Adam) rate")
    parser.add_argument("--learning-starts", type=int, default=5000, help="uniform random steps before learning")
    parser.add_argument("--methods", default=",".join(METHODS), help=f"a subset of {','.join(METHODS)}")
    parser.add_argument("--output", type=pathlib.Path, required=True)
    args = parser.parse_args()
    methods = args.methods.split(",")
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        parser.error(f"unknown methods {unknown}: use a subset of {','.join(METHODS)}")
    args.output.mkdir(parents=True, exist_ok=True)
    for method in methods:
        path = args.output / f"{method}.csv"
        if not path.is_file():
            train(method, args, path)
    tables = {m: list(csv.DictReader(open(args.output / f"{m}.csv"))) for m in methods}
    steps = [row["timesteps"] for row in tables[methods[0]]]
    print("| steps | " + " | ".join(methods) + " |")
    print("|---:|" + "---:|" * len(methods))
    for k, step in enumerate(steps):
        cells = [f"{float(t[k]['mean_return']):,.1f} ± {float(t[k]['std_return']):,.1f}" for t in tables.values()]
        print(f"| {int(step):,} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
