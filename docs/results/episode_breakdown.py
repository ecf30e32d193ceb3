"""
What a trained policy does in its episodes: for each of ``--episodes`` deterministic episodes, its length, return,
whether it ended by termination (in Ant: it fell over) or by the time limit, the sums of the reward terms the env
reports in its info (MuJoCo's ``reward_forward``, ``reward_ctrl``, ``reward_survive``, ...), and how large the
actions were (mean |a|, and the share of action entries beyond 0.95 in absolute value: saturation). Reads a saved
model or a run's checkpoint (``checkpoint/model.zip``):

    run=runs/study/mujoco_learn/maddpg/sb3_adama-Ant-4x2-v0/adama_adam/seed_0
    python docs/results/episode_breakdown.py $run/checkpoint/model.zip --env sb3_adama/Ant-4x2-v0 --episodes 3
"""

from __future__ import annotations

import argparse
import json
import numbers
import pathlib

import gymnasium as gym
import numpy as np

from sb3_adama.envs.registry import resolve_env_id
from sb3_adama.experiments.config import algorithm_class


def reward_terms(info: dict) -> dict[str, float]:
    """The numeric ``reward_*`` terms of a step's info: the wrapper's per-agent infos (the first agent's: a
    MaMuJoCo env gives every agent the same), or the info itself."""
    agent_infos = info.get("agent_infos")
    source = next(iter(agent_infos.values()), {}) if isinstance(agent_infos, dict) and agent_infos else info
    return {k: float(v) for k, v in source.items() if k.startswith("reward_") and isinstance(v, numbers.Real)}


def run_settings(model_path: pathlib.Path) -> dict:
    """The settings of the run a model belongs to (its ``model.zip`` or ``checkpoint/model.zip``), or {}."""
    for folder in (model_path.parent, model_path.parent.parent):
        config = folder / "config.json"
        if config.is_file():
            return json.loads(config.read_text()).get("settings", {})
    return {}


def breakdown(model, env: gym.Env, episodes: int, seed: int) -> list[dict[str, float | int | bool | str]]:
    rows = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        total, steps, terms, actions = 0.0, 0, {}, []
        while True:
            action, _ = model.predict(obs, deterministic=True)
            actions.append(np.asarray(action, dtype=np.float64).reshape(-1))
            obs, reward, terminated, truncated, info = env.step(action)
            total, steps = total + float(reward), steps + 1
            for key, value in reward_terms(info).items():
                terms[key] = terms.get(key, 0.0) + value
            if terminated or truncated:
                break
        scaled = np.abs(np.array(actions))
        ended = "terminated" if terminated else "time limit"
        rows.append(
            {"episode": episode, "length": steps, "return": total, "ended": ended, **terms,
             "mean |a|": float(scaled.mean()), "share |a| > 0.95": float(np.mean(scaled > 0.95))}
        )  # fmt: skip
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument("model", type=pathlib.Path, help="a saved model (.zip), e.g. a run's checkpoint/model.zip")
    parser.add_argument(
        "--env", help="the env it was trained on (default: the run's, from the config.json beside the model)"
    )
    parser.add_argument("--algo", default="maddpg", help="maddpg or dop (default: %(default)s)")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=100, help="the first episode's reset seed")
    args = parser.parse_args()
    if not args.model.is_file():
        parser.error(f"{args.model} is not a file: pass a saved model, such as a run's checkpoint/model.zip")
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    settings = run_settings(args.model)
    env_id = args.env or settings.get("env")
    if env_id is None:
        parser.error(f"no config.json beside {args.model}: pass --env")
    model = algorithm_class(args.algo).load(args.model, device="cpu")
    # The run's own env options (a shorter horizon, say), where the model comes from a run's folder.
    env = gym.make(resolve_env_id(env_id), **settings.get("env_kwargs", {}))
    rows = breakdown(model, env, args.episodes, args.seed)
    keys = list(dict.fromkeys(key for row in rows for key in row))
    print("| " + " | ".join(keys) + " |")
    print("|" + "---:|" * len(keys))
    for row in rows:
        cells = [f"{row[k]:.2f}" if isinstance(row.get(k), float) else str(row.get(k, "")) for k in keys]
        print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
