"""Train one MADDPG model from the command line: ``python -m sb3_adama.train --help``."""

import argparse
import ast
import importlib
import json
import pathlib
import sys
from typing import Any

import gymnasium as gym
import torch as th
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

OPTIMIZERS = {"adam": th.optim.Adam, "sgd": th.optim.SGD, "rmsprop": th.optim.RMSprop, "adagrad": th.optim.Adagrad}


def parse_key_values(pairs: list[str] | None) -> dict[str, Any]:
    """``["m=50", "order='lookahead'"]`` -> ``{"m": 50, "order": "lookahead"}`` (values read as Python literals)."""
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"Expected key=value, got {pair!r}.")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            out[key] = value  # a bare word is a string
    return out


def make_env(env_id: str, n_envs: int, seed: int | None, env_kwargs: dict[str, Any]) -> VecEnv:
    """
    A vector env for ``env_id``: a registered Gymnasium id (``sb3_adama/GoingTogether-v0``, ``Pendulum-v1``),
    or the import path of a PettingZoo module with ``parallel_env`` (``mpe2.simple_spread_v3``), wrapped in
    ``JointActionWrapper``. The package's own MPE scenarios are stepped as one batched vector env.
    """
    import sb3_adama  # noqa: F401  (registers the package's env ids)
    from sb3_adama.envs import JointActionWrapper
    from sb3_adama.envs.mpe import SCENARIOS, make_vec_env, scenario_name

    if env_id in {entry[2] for entry in SCENARIOS.values()}:
        return make_vec_env(scenario_name(env_id), n_envs, seed=seed, **env_kwargs)
    if gym.envs.registry.get(env_id) is not None:

        def factory() -> gym.Env:
            return gym.make(env_id, **env_kwargs)

    else:
        try:
            module = importlib.import_module(env_id)
        except ImportError as error:
            raise ValueError(
                f"{env_id!r} is neither a registered Gymnasium id nor an importable PettingZoo module "
                f"({error}). Examples: sb3_adama/GoingTogether-v0, mpe2.simple_spread_v3."
            ) from error
        if not hasattr(module, "parallel_env"):
            raise ValueError(f"Module {env_id!r} has no `parallel_env` function: pass a PettingZoo env module.")

        def factory() -> gym.Env:
            return JointActionWrapper(module.parallel_env(**env_kwargs))

    vec_env = DummyVecEnv([factory] * n_envs)
    if seed is not None:
        vec_env.seed(seed)
    return vec_env


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_adama.train",
        description="Train MADDPG (rates from AdaMa by default) on a cooperative multi-agent env. Writes "
        "OUTPUT/model.zip, OUTPUT/config.json and tensorboard logs under OUTPUT/tb/.",
    )
    parser.add_argument("--env", default="sb3_adama/GoingTogether-v0", help="Gymnasium id or PettingZoo module path")
    parser.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE", help="arguments of the env")
    parser.add_argument("--n-envs", type=int, default=1, help="number of env copies stepped together")
    parser.add_argument("--timesteps", type=int, default=30_000, help="env steps to train for (all copies counted)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--lr-controller", default="adama", help="adama, fixed, adaptive_direction, adaptive_magnitude")
    parser.add_argument("--lr-controller-kwargs", nargs="*", metavar="KEY=VALUE", help="e.g. m=50 order=2")
    parser.add_argument("--learning-rate", type=float, default=2e-2, help="the rate budget l = l_c + ||l_a||")
    parser.add_argument("--optimizer", choices=sorted(OPTIMIZERS), default="adam")
    parser.add_argument("--hyperparams", nargs="*", metavar="KEY=VALUE", help="other MADDPG arguments, e.g. gamma=0.96")
    parser.add_argument("--output", default="runs/train", help="directory for the model, its config and logs")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--no-progress-bar", action="store_true", help="hide the progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from sb3_adama import MADDPG

    output = pathlib.Path(args.output)
    output.mkdir(parents=True, exist_ok=True)
    hyperparams = parse_key_values(args.hyperparams)
    policy_kwargs = dict(hyperparams.pop("policy_kwargs", {}), optimizer_class=OPTIMIZERS[args.optimizer])
    env = make_env(args.env, args.n_envs, args.seed, parse_key_values(args.env_kwargs))
    model = MADDPG(
        "MlpPolicy",
        env,
        learning_rate=args.learning_rate,
        lr_controller=args.lr_controller,
        lr_controller_kwargs=parse_key_values(args.lr_controller_kwargs) or None,
        policy_kwargs=policy_kwargs,
        tensorboard_log=str(output / "tb"),
        seed=args.seed,
        device=args.device,
        **hyperparams,
    )
    config = {key: value for key, value in vars(args).items()}
    (output / "config.json").write_text(json.dumps(config, indent=2))
    from sb3_adama.common.callbacks import LearningRateLogger

    model.learn(args.timesteps, callback=LearningRateLogger(), progress_bar=not args.no_progress_bar)
    model.save(output / "model.zip")
    print(f"Saved the model to {output / 'model.zip'}; tensorboard logs in {output / 'tb'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
