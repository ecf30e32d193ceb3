"""Wall time of ``MADDPG.learn`` on "going together", split into gradient steps and everything else.

    python benchmarks/learn_speed.py           # 20k env steps per setting
    python benchmarks/learn_speed.py --quick   # 5k

At the paper's settings (batch 1024, MLP 64x64, one gradient step per finished episode, AdaMa) with one env
(the PettingZoo face through JointActionWrapper) and with the batched vector env at several copies. Prints a
markdown table: env steps per second, gradient steps per second, and the share of wall time spent outside
the gradient steps (collecting, the replay buffer, logging).
"""

import argparse
import time

import gymnasium as gym
import torch as th

from sb3_adama import MADDPG
from sb3_adama.envs.mpe import make_vec_env


class TimedMADDPG(MADDPG):
    """MADDPG that adds up the wall time of its gradient steps."""

    train_seconds = 0.0

    def train(self, gradient_steps: int, batch_size: int = 1024) -> None:
        start = time.perf_counter()
        super().train(gradient_steps, batch_size)
        self.train_seconds += time.perf_counter() - start


def run(env, steps: int, optimizer: type[th.optim.Optimizer], learning_starts: int) -> tuple[float, float, int]:
    model = TimedMADDPG(
        "MlpPolicy",
        env,
        seed=0,
        learning_starts=learning_starts,
        policy_kwargs=dict(optimizer_class=optimizer),
        device="cpu",
    )
    start = time.perf_counter()
    model.learn(steps)
    total = time.perf_counter() - start
    return total, model.train_seconds, model._n_updates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per setting (all copies counted)")
    parser.add_argument("--n-envs", type=int, nargs="+", default=[16, 64], help="vector env sizes to time")
    parser.add_argument("--quick", action="store_true", help="5k env steps")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    steps = 5_000 if args.quick else args.steps
    th.set_num_threads(args.threads)
    learning_starts = 1024

    settings = [("JointActionWrapper, 1 env", lambda: gym.make("sb3_adama/GoingTogether-v0"))]
    settings += [
        (f"make_vec_env, {n} copies", lambda n=n: make_vec_env("going_together", n, seed=0)) for n in args.n_envs
    ]
    print(f"going together, {steps} env steps, AdaMa (Adam), batch 1024, one gradient step per finished episode, "
          f"{args.threads} torch thread(s)\n")
    print("| env | env steps / s | gradient steps / s | wall time outside gradient steps |")
    print("|---|---|---|---|")
    for name, make in settings:
        total, train, updates = run(make(), steps, th.optim.Adam, learning_starts)
        print(f"| {name} | {steps / total:,.0f} | {updates / train:,.0f} | {(total - train) / total:.0%} |")


if __name__ == "__main__":
    main()
