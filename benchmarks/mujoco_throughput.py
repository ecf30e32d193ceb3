"""Training throughput in multi-agent MuJoCo (2x3 HalfCheetah, 4x2 Ant) for MADDPG and DOP, and where the time goes.

    python benchmarks/mujoco_throughput.py                # 4,000 env steps per measurement
    python benchmarks/mujoco_throughput.py --quick        # 1,500
    python benchmarks/mujoco_throughput.py --docs docs/BENCHMARKS.md

Three settings per algorithm and robot:

- "Table 2": the paper's (``table2_kwargs``: batch 1024, 64x64 networks, one gradient step per 1000-step episode,
  AdaMa on SGD);
- "per step": one gradient step per env step, batch 256, 256x256 networks, the package's default controller (AdaMa
  steering Adam), the setting of the MuJoCo issue's measurements;
- "per step, fixed Adam": the same with fixed rates (10^-3 for the critic and for each actor): what AdaMa's
  contributions cost on top;
- "learning config": the robot's entry of ``zoo_configs/<algo>_mujoco.yml`` as the study trains it
  (``learning_kwargs``; in Ant with TD3's twin critics and delayed actor updates), warm-up shortened to one batch;
- "learning config, layer norm": the same with a layer-normalized critic (``policy_kwargs`` ``layer_norm=True``).

``learn()``'s wall time is split into the env's own ``step``/``reset`` (MuJoCo and MaMuJoCo's wrapper, timed by a
wrapper around the env), acting (``_sample_action``: the actors' forward pass and the exploration noise), the
gradient steps (``train``), and the rest (SB3's collection loop, the replay buffer, callbacks). Updates per second
count gradient steps over the whole wall time. Learning starts after one batch, so nearly every step is timed.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import torch as th

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sb3_adama import DOP, MADDPG  # noqa: E402
from sb3_adama.envs.mamujoco import PAPER_TASKS, learning_kwargs, make_mamujoco_env, table2_kwargs  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from docs_section import write_benchmark  # noqa: E402

SECTION = "## Multi-agent MuJoCo throughput"
SETTINGS = ("Table 2", "per step", "per step, fixed Adam", "learning config", "learning config, layer norm")


class TimedEnv(gym.Wrapper):
    """The env with the seconds spent in its own ``step`` and ``reset`` added up."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.seconds = 0.0

    def step(self, action):
        start = time.perf_counter()
        out = self.env.step(action)
        self.seconds += time.perf_counter() - start
        return out

    def reset(self, **kwargs):
        start = time.perf_counter()
        out = self.env.reset(**kwargs)
        self.seconds += time.perf_counter() - start
        return out


def timed(algorithm: type) -> type:
    """The algorithm with the wall time of its acting and of its gradient steps added up."""

    class Timed(algorithm):
        act_seconds = train_seconds = 0.0

        def _sample_action(self, *args, **kwargs):
            start = time.perf_counter()
            out = super()._sample_action(*args, **kwargs)
            self.act_seconds += time.perf_counter() - start
            return out

        def train(self, gradient_steps: int, batch_size: int = 1024) -> None:
            start = time.perf_counter()
            super().train(gradient_steps, batch_size)
            self.train_seconds += time.perf_counter() - start

    return Timed


def settings(algo: str, env_id: str, name: str) -> dict:
    if name == "Table 2":
        kwargs = table2_kwargs(algo, env_id)
        kwargs.update(learning_starts=kwargs["batch_size"], buffer_size=100_000)
        return kwargs
    if name.startswith("learning config"):
        kwargs = learning_kwargs(algo, env_id)
        kwargs.update(learning_starts=kwargs["batch_size"], buffer_size=100_000)
        kwargs.pop("callback", None)
        if name.endswith("layer norm"):
            kwargs["policy_kwargs"] = {**kwargs["policy_kwargs"], "layer_norm": True}
        return kwargs
    policy_kwargs = dict(net_arch=[256, 256])
    kwargs = dict(
        batch_size=256, learning_starts=256, buffer_size=100_000, train_freq=(1, "step"), gradient_steps=1,
        tau=0.005, target_update_interval=1, policy_kwargs=policy_kwargs,
    )  # fmt: skip
    if name == "per step, fixed Adam":
        n_agents = int(PAPER_TASKS[env_id][1].split("x")[0])
        rates = dict(critic_lr=1e-3, actor_lr_norm=1e-3 * n_agents**0.5)  # 10^-3 for the critic and each actor
        kwargs.update(lr_controller="fixed", lr_controller_kwargs=rates)
    return kwargs


def measure(algo: str, env_id: str, setting: str, steps: int) -> dict[str, float]:
    scenario, agent_conf = PAPER_TASKS[env_id]
    env = TimedEnv(make_mamujoco_env(scenario, agent_conf))
    algorithm = timed(MADDPG if algo == "maddpg" else DOP)
    model = algorithm("MlpPolicy", env, seed=0, device="cpu", **settings(algo, env_id, setting))
    start = time.perf_counter()
    model.learn(steps)
    wall = time.perf_counter() - start
    env.close()
    return {
        "steps/s": model.num_timesteps / wall,
        "updates/s": model._n_updates / wall,
        "env": env.seconds / wall,
        "acting": model.act_seconds / wall,
        "gradient steps": model.train_seconds / wall,
    }


def table(rows: list[tuple[str, str, str, dict[str, float]]]) -> str:
    lines = [
        "| algorithm | robot | setting | env steps/s | updates/s | env | acting | gradient steps | other |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for algo, env_id, setting, r in rows:
        other = 1 - r["env"] - r["acting"] - r["gradient steps"]
        robot = "%s %s" % PAPER_TASKS[env_id]
        lines.append(
            f"| {algo.upper()} | {robot} | {setting} | {r['steps/s']:,.0f} | {r['updates/s']:,.1f} | {r['env']:.0%} "
            f"| {r['acting']:.0%} | {r['gradient steps']:.0%} | {other:.0%} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=4_000, help="env steps per measurement")
    parser.add_argument("--quick", action="store_true", help="1,500 env steps")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: %(default)s)")
    parser.add_argument("--docs", type=Path, help="also write the table under its heading of a Markdown file")
    args = parser.parse_args()
    if args.quick:
        args.steps = 1_500
    th.set_num_threads(args.threads)
    rows = []
    for algo in ("maddpg", "dop"):
        for env_id in PAPER_TASKS:
            for setting in SETTINGS:
                rows.append((algo, env_id, setting, measure(algo, env_id, setting, args.steps)))
                print(f"{algo} {env_id} {setting}: done", file=sys.stderr)
    result = table(rows)
    print(result)
    if args.docs is not None:
        command = "python " + " ".join([Path(sys.argv[0]).as_posix(), *sys.argv[1:]])
        machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {th.__version__}"
        description = (
            "MADDPG and DOP in MaMuJoCo's 2x3 HalfCheetah and 4x2 Ant (1000-step horizon), in the paper's Table 2 "
            "setting (one gradient step per episode, batch 1024, 64x64) and with one gradient step per env step "
            "(batch 256, 256x256, AdaMa steering Adam, or fixed Adam at 10⁻³ per network), and the robots' learning "
            "configs as the study trains them (`zoo_configs/<algo>_mujoco.yml`; Ant: twin critics, actors every "
            "second update), also with a layer-normalized critic. `learn()`'s wall time is "
            "split into the env's own step and reset, acting, gradient steps and the rest; "
            f"{args.steps:,} env steps each, {args.threads} torch thread(s)."
        )
        write_benchmark(args.docs, SECTION, description, command, result, machine)


if __name__ == "__main__":
    main()
