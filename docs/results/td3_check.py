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
method); the table is printed from the CSVs. With ``--checkpoint-freq`` a method interrupted mid-run goes on from
its last checkpoint.
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import shutil
import time

import numpy as np

SETTINGS = dict(batch_size=256, train_freq=1, gradient_steps=1, tau=0.005, gamma=0.99)
TD3_SETTINGS = dict(policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5)
METHODS = ("sb3_td3", "maddpg_td3")
# Diagnostics, run by name (--methods): the package's MADDPG as ``maddpg_td3`` with one thing changed.
# ``maddpg_td3_whole_obs``: its actor and its critic read the env's whole observation, 210 values (the agent's 105
# and the state's 105, identical with one agent), as SB3's TD3 does, instead of 105 each as the layout says.
# ``maddpg_td3_critic_first``: SB3's order within an update, the critic's step first and the actor's gradient then
# taken through the stepped critic (MADDPG takes both at the pre-update critic: the paper's Algorithm 1).
# ``maddpg_td3_sb3_update``: both at once, SB3's TD3 update to the bit (tests/test_study_scripts.py), so that what is
# left between it and ``sb3_td3`` is the warm-up's noise (SB3 adds it to the uniform actions), the initial weights
# and the random streams.
WHOLE_OBS = ("maddpg_td3_whole_obs", "maddpg_td3_sb3_update")
CRITIC_FIRST = ("maddpg_td3_critic_first", "maddpg_td3_sb3_update")
VARIANTS = ("maddpg_td3_whole_obs", "maddpg_td3_critic_first", "maddpg_td3_sb3_update")


def learner_class(method: str) -> type:
    """The class that trains (and loads) ``method``."""
    from stable_baselines3 import TD3

    from sb3_adama import MADDPG

    if method == "sb3_td3":
        return TD3
    if method not in CRITIC_FIRST:
        return MADDPG

    class CriticFirstMADDPG(MADDPG):
        """MADDPG whose critic steps before the actors' gradient is taken (a diagnostic; fixed rates only)."""

        def _actor_gradients_and_contributions(self, obs, critic_grads):
            optimizer = self.policy.critic_optimizer
            for param, grad in zip(self.critic.parameters(), critic_grads):
                param.grad = grad
            optimizer.step()

            def skip_once(*args, **kwargs):  # train()'s own critic step of this update: taken already
                del optimizer.step  # the class's step again

            optimizer.step = skip_once
            return super()._actor_gradients_and_contributions(obs, critic_grads)

    return CriticFirstMADDPG


def make_env(seed: int):
    from sb3_adama.envs.mamujoco import make_mamujoco_env

    env = make_mamujoco_env("Ant", None)
    env.reset(seed=seed)
    return env


def make_model(
    method: str, env, seed: int, learning_rate: float = 1e-3, learning_starts: int = 5000, buffer_size: int = 1_000_000
):
    import torch as th
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    dims = env.action_space.shape[0]
    noise = NormalActionNoise(np.zeros(dims), 0.1 * np.ones(dims))
    # A buffer that holds the whole run samples as the entry's 10^6 one does while that is not full.
    settings = dict(SETTINGS, learning_starts=learning_starts, buffer_size=buffer_size)
    if method == "sb3_td3":
        return TD3(
            "MlpPolicy", env, learning_rate=learning_rate, action_noise=noise, policy_kwargs=dict(net_arch=[256, 256]),
            seed=seed, **settings, **TD3_SETTINGS,
        )  # fmt: skip
    policy_kwargs = dict(net_arch=[256, 256], optimizer_class=th.optim.Adam, n_critics=2)
    if method in WHOLE_OBS:
        whole = [0, env.observation_space.shape[0]]
        layout = dict(agents=["agent_0"], obs_slices=[whole], action_slices=[[0, dims]], critic_obs_slice=whole)
        policy_kwargs["agent_layout"] = layout
    return learner_class(method)(
        "MlpPolicy", env, lr_controller="fixed",
        lr_controller_kwargs=dict(critic_lr=learning_rate, actor_lr_norm=learning_rate),
        action_noise=noise, exploration_initial_eps=0.0, exploration_final_eps=0.0, exploration_episodes=0,
        # Targets after every actor update, as SB3's TD3 (MADDPG's own default, the paper's MPE setting, is every
        # 20th update: before session 8 this check ran with it, a diagnostic bug that slowed its targets tenfold).
        target_update_interval=1,
        policy_kwargs=policy_kwargs, seed=seed, **settings, **TD3_SETTINGS,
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
    """
    Train one method, its evaluations into ``path`` when it finishes. With ``--checkpoint-freq``, the model, its
    replay buffer and the evaluations so far are saved every so many steps beside ``path``, and a later call goes on
    from there (an episode under way is restarted, and SB3's TD3 seeds its generators again from its seed on load
    where the package's MADDPG restores the ones it saved: a resumed run is not bit-identical to an uninterrupted one).
    """
    from stable_baselines3.common.callbacks import BaseCallback

    seed, eval_freq, episodes = args.seed, args.eval_freq, args.eval_episodes
    env, eval_env = make_env(seed), make_env(seed + 1000)
    checkpoint = path.with_name(f".{method}.checkpoint")
    partial = path.with_name(f"{method}.partial.csv")
    previous = checkpoint.with_name(checkpoint.name + ".prev")
    saved = next((folder for folder in (checkpoint, previous) if (folder / "state.json").is_file()), None)
    if saved is not None:
        state = json.loads((saved / "state.json").read_text())
        check_settings(state.get("settings"), args, saved)
        model = learner_class(method).load(saved / "model.zip", env=env)
        model.load_replay_buffer(saved / "buffer.pkl")
        rows, wall = state["rows"], state["wall_time_s"]
        print(f"{method}: going on from {model.num_timesteps:,} of {args.timesteps:,} steps", flush=True)
    else:
        model = make_model(method, env, seed, args.learning_rate, args.learning_starts, args.timesteps)
        rows, wall = [["timesteps", "mean_return", "std_return", "wall_time_s"]], 0.0
        rows.append([0, *evaluate(model, eval_env, episodes), 0.0])
    start = time.time() - wall

    def save_checkpoint() -> None:
        fresh = checkpoint.with_name(checkpoint.name + ".tmp")
        shutil.rmtree(fresh, ignore_errors=True)
        fresh.mkdir(parents=True)
        model.save(fresh / "model.zip")
        model.save_replay_buffer(fresh / "buffer.pkl")
        state = {"rows": rows, "wall_time_s": round(time.time() - start, 1), "settings": settings_of(args)}
        (fresh / "state.json").write_text(json.dumps(state))
        write_rows(partial, rows)  # the evaluations so far, for a snapshot (the checkpoint is not committed)
        shutil.rmtree(previous, ignore_errors=True)
        if checkpoint.exists():
            checkpoint.rename(previous)
        fresh.rename(checkpoint)
        shutil.rmtree(previous, ignore_errors=True)

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % eval_freq == 0:
                rows.append([self.num_timesteps, *evaluate(model, eval_env, episodes), round(time.time() - start, 1)])
                print(f"{method} {rows[-1]}", flush=True)
            if args.checkpoint_freq and self.num_timesteps % args.checkpoint_freq == 0:
                save_checkpoint()
            return True

    model.learn(args.timesteps - model.num_timesteps, callback=Evaluate(), reset_num_timesteps=False)
    path.with_suffix(".settings.json").write_text(json.dumps(settings_of(args)))
    write_rows(path, rows)  # only a finished method's CSV exists
    shutil.rmtree(checkpoint, ignore_errors=True)
    partial.unlink(missing_ok=True)


def settings_of(args: argparse.Namespace) -> dict:
    """What a run's numbers depend on: a run is only continued, or reused, with the same."""
    keys = ("timesteps", "eval_freq", "eval_episodes", "seed", "learning_rate", "learning_starts")
    return {key: getattr(args, key) for key in keys}


def check_settings(saved: dict | None, args: argparse.Namespace, where: pathlib.Path) -> None:
    if saved is not None and saved != settings_of(args):
        changed = sorted(key for key in saved if saved[key] != settings_of(args).get(key))
        raise SystemExit(
            f"{where} was trained with other settings ({', '.join(f'{k}={saved[k]}' for k in changed)}): use those, "
            "or another --output."
        )


def write_rows(path: pathlib.Path, rows: list) -> None:
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as file:
        csv.writer(file).writerows(rows)
    tmp.replace(path)


def print_table(output: pathlib.Path, methods: list[str], every: int | None = None, last: int = 5) -> None:
    """
    The evaluations by step (with ``every``, only at its multiples), a method still training from its last
    checkpoint's ``<method>.partial.csv``; then each method's mean over its ``last`` evaluations, a steadier number
    than the final one when evaluations swing by hundreds from one to the next.
    """
    tables = {}
    for method in methods:
        for name, label in ((f"{method}.csv", method), (f"{method}.partial.csv", f"{method} (unfinished)")):
            if (output / name).is_file():
                with open(output / name, newline="") as file:
                    tables[label] = {int(row["timesteps"]): row for row in csv.DictReader(file)}
                break
    steps = sorted({step for table in tables.values() for step in table if every is None or step % every == 0})
    print("| steps | " + " | ".join(tables) + " |")
    print("|---:|" + "---:|" * len(tables))
    for step in steps:
        cells = [
            f"{float(t[step]['mean_return']):,.1f} ± {float(t[step]['std_return']):,.1f}" if step in t else ""
            for t in tables.values()
        ]
        print(f"| {step:,} | " + " | ".join(cells) + " |")
    means = []
    for table in tables.values():
        ordered = [float(table[step]["mean_return"]) for step in sorted(table)][-last:]
        first = sorted(table)[-len(ordered)]
        means.append(f"{np.mean(ordered):,.1f} (from {first:,})" if len(ordered) == last else "")
    print(f"| mean of the last {last} | " + " | ".join(means) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--eval-freq", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--learning-rate", type=float, default=1e-3, help="every network's (Adam) rate")
    parser.add_argument("--learning-starts", type=int, default=5000, help="uniform random steps before learning")
    parser.add_argument("--checkpoint-freq", type=int, default=0, help="a resumable checkpoint every so many steps")
    parser.add_argument(
        "--methods",
        default=",".join(METHODS),
        help=f"a subset of {','.join(METHODS + VARIANTS)} (default: %(default)s)",
    )
    parser.add_argument("--output", type=pathlib.Path, required=True)
    parser.add_argument("--table-only", action="store_true", help="print the table of what is there, train nothing")
    parser.add_argument("--every", type=int, help="the table's rows only at multiples of this many steps")
    args = parser.parse_args()
    methods = args.methods.split(",")
    unknown = sorted(set(methods) - set(METHODS + VARIANTS))
    if unknown:
        parser.error(f"unknown methods {unknown}: use a subset of {','.join(METHODS + VARIANTS)}")
    args.output.mkdir(parents=True, exist_ok=True)
    if min(args.timesteps, args.eval_freq, args.eval_episodes) < 1 or args.checkpoint_freq < 0:
        parser.error("--timesteps, --eval-freq and --eval-episodes must be >= 1, --checkpoint-freq >= 0")
    for method in methods:
        path = args.output / f"{method}.csv"
        if args.table_only:
            continue
        if path.is_file():
            sidecar = path.with_suffix(".settings.json")
            check_settings(json.loads(sidecar.read_text()) if sidecar.is_file() else None, args, path)
        else:
            train(method, args, path)
    if args.every is not None and args.every < 1:
        parser.error("--every must be >= 1")
    print_table(args.output, methods, args.every)


if __name__ == "__main__":
    main()
