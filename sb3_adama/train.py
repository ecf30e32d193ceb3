"""Train one MADDPG model from the command line: ``python -m sb3_adama.train --help``."""

import argparse
import contextlib
import json
import pathlib
import shlex
import shutil
import signal
import sys
import tempfile
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from sb3_adama.common.utils import (
    check_device,
    parse_key_values,  # noqa: F401  (also imported from here)
)
from sb3_adama.envs.registry import make_env
from sb3_adama.experiments.config import evaluate_kwargs_string
from sb3_adama.experiments.processes import SIGTERM_MESSAGE

# Evaluation episodes are reset from this seed on, whatever the training seed (as the experiment runner's).
EVAL_SEED = 10_000
OPTIMIZERS = {"adam": th.optim.Adam, "sgd": th.optim.SGD, "rmsprop": th.optim.RMSprop, "adagrad": th.optim.Adagrad}


def episode_returns(env_id: str, env_kwargs: dict[str, Any], episodes: int, seed: int, act: Any) -> np.ndarray:
    """
    Team returns of ``episodes`` episodes, episode i reset with seed ``seed + i``, so that two calls play the same
    episodes.

    :param act: ``act(observation, rng) -> action``, for a batch of one observation
    """
    env = make_env(env_id, 1, None, dict(env_kwargs))
    env.action_space.seed(seed)
    rng = np.random.default_rng(seed)
    returns = []
    try:
        for episode in range(episodes):
            env.seed(seed + episode)
            obs, total, done = env.reset(), 0.0, False
            while not done:
                obs, reward, dones, _ = env.step(act(obs, rng))
                total += float(reward[0])
                done = bool(dones[0])
            returns.append(total)
    finally:
        env.close()
    return np.asarray(returns)


def _tensorboard() -> str:
    """How to start tensorboard from here: by name if it is on PATH, else the one beside this Python (a venv's)."""
    if shutil.which("tensorboard"):
        return "tensorboard"
    beside = pathlib.Path(sys.executable).with_name("tensorboard")
    return str(beside) if beside.exists() else "tensorboard"


def report_against_random(model: Any, args: argparse.Namespace, env_kwargs: dict[str, Any]) -> str:
    """The trained policy's mean return next to random actions' on the same episodes, and where the curves are."""
    low, high = model.action_space.low, model.action_space.high
    trained = episode_returns(
        args.env, env_kwargs, args.eval_episodes, EVAL_SEED, lambda obs, rng: model.predict(obs, deterministic=True)[0]
    )
    random = episode_returns(
        args.env, env_kwargs, args.eval_episodes, EVAL_SEED, lambda obs, rng: rng.uniform(low, high, (1, *low.shape))
    )

    def summary(returns: np.ndarray) -> str:
        stderr = returns.std(ddof=1) / np.sqrt(len(returns)) if len(returns) > 1 else 0.0
        return f"{returns.mean():.2f} ± {stderr:.2f}"

    return (
        f"Mean return over {args.eval_episodes} evaluation episodes (± standard error): trained policy "
        f"{summary(trained)}, random actions {summary(random)} on the same episodes: {verdict(trained, random)}."
        f"\nLearning curves and learning rates: {shlex.quote(_tensorboard())} --logdir "
        f"{shlex.quote(str(pathlib.Path(args.output) / 'tb'))}"
    )


# Student's t at 97.5% by degrees of freedom (a two-sided 95% interval); between two rows and beyond the last, the
# row below's, so that the interval is never too narrow.
T_975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228,
         12: 2.179, 15: 2.131, 20: 2.086, 30: 2.042, 60: 2.0, 120: 1.98}  # fmt: skip


def t_975(degrees_of_freedom: int) -> float:
    """Student's t quantile at 97.5% for ``degrees_of_freedom`` >= 1 (see ``T_975``)."""
    return T_975[max(d for d in T_975 if d <= degrees_of_freedom)]


def verdict(trained: np.ndarray, random: np.ndarray) -> str:
    """
    Whether the trained policy's returns are above random actions' on the same episodes: their paired differences'
    mean outside its 95% interval (Student's t: 2.26 standard errors with 10 episodes, 12.7 with 2), so that a
    lucky few episodes are not a verdict.
    """
    differences = trained - random
    if len(differences) < 2:
        return "one episode is too few to tell the policy from random (--eval-episodes 10, say)"
    stderr = differences.std(ddof=1) / np.sqrt(len(differences))
    bound = t_975(len(differences) - 1) * stderr
    if differences.mean() > bound:
        return "the policy is above random"
    if differences.mean() < -bound:
        return "the policy is BELOW random"
    return (
        f"the policy is NOT clearly above random (the difference {differences.mean():.2f} is within its 95% "
        f"interval, ± {bound:.2f} over {len(differences)} episodes; more episodes or more training would tell)"
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_adama.train",
        description="Train MADDPG (rates from AdaMa by default) on a cooperative multi-agent env. Writes "
        "OUTPUT/model.zip, OUTPUT/config.json and tensorboard logs under OUTPUT/tb/.",
    )
    parser.add_argument(
        "--env",
        default="sb3_adama/GoingTogether-v0",
        help="a Gymnasium id, a PettingZoo registry id (mpe/simple_spread-v4) or module path (mpe2.simple_spread_v4) "
        "(default: %(default)s)",
    )
    parser.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE", help="arguments of the env")
    parser.add_argument("--n-envs", type=int, default=1, help="env copies stepped together (default: %(default)s)")
    parser.add_argument(
        "--timesteps",
        type=int,
        default=30_000,
        help="env steps to train for, all copies counted (default: %(default)s)",
    )
    parser.add_argument("--seed", type=int, default=0, help="(default: %(default)s)")
    parser.add_argument(
        "--lr-controller",
        default="adama",
        help="adama, fixed, adaptive_direction, adaptive_magnitude (default: %(default)s)",
    )
    parser.add_argument("--lr-controller-kwargs", nargs="*", metavar="KEY=VALUE", help="e.g. m=50 order=2")
    parser.add_argument(
        "--learning-rate", type=float, default=2e-2, help="the rate budget l = l_c + ||l_a|| (default: %(default)s)"
    )
    parser.add_argument(
        "--optimizer",
        choices=sorted(OPTIMIZERS),
        help="the networks' optimizer (default: adam, or the optimizer_class of --hyperparams policy_kwargs)",
    )
    parser.add_argument("--hyperparams", nargs="*", metavar="KEY=VALUE", help="other MADDPG arguments, e.g. gamma=0.96")
    parser.add_argument(
        "--output", default="runs/train", help="directory for the model, its config and logs (default: %(default)s)"
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=10,
        help="after training, print the policy's mean return over this many episodes next to random actions' on "
        "the same episodes (0: skip; default: %(default)s)",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a model already in OUTPUT, and its tensorboard logs (without it, such a run is refused)",
    )
    parser.add_argument("--device", default="auto", help="torch device (default: %(default)s)")
    parser.add_argument("--no-progress-bar", action="store_true", help="hide the progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from sb3_adama import MADDPG

    try:
        # Bad input (an unknown env, a bad argument) is reported before anything is written.
        hyperparams = parse_key_values(args.hyperparams)
        _check_hyperparams(hyperparams, MADDPG)
        for key in ("policy_kwargs", "replay_buffer_kwargs"):  # "dict(net_arch=[64], activation_fn=nn.Tanh)"
            if isinstance(hyperparams.get(key), str):
                hyperparams[key] = evaluate_kwargs_string(hyperparams[key], key)
        policy_kwargs = dict(hyperparams.pop("policy_kwargs", {}))
        given = policy_kwargs.get("optimizer_class")
        if args.optimizer is not None and given is not None and given is not OPTIMIZERS[args.optimizer]:
            raise ValueError(
                f"--optimizer {args.optimizer} and policy_kwargs' optimizer_class={given.__name__} disagree: give one."
            )
        if given is None:
            policy_kwargs["optimizer_class"] = OPTIMIZERS[args.optimizer or "adam"]
        if args.eval_episodes < 0:
            raise ValueError(f"--eval-episodes must be >= 0, got {args.eval_episodes}.")
        if args.timesteps < 1:
            raise ValueError(f"--timesteps must be >= 1, got {args.timesteps}.")
        output = pathlib.Path(args.output)
        _restore_replaced(output)  # an --overwrite run killed while training left the old run aside
        if (output / "model.zip").exists() and not args.overwrite:
            raise ValueError(
                f"{output} already holds a trained model ({output / 'model.zip'}): give another --output, or "
                "--overwrite to replace it."
            )
        _check_output(output)
        check_device(args.device)
        env_kwargs = parse_key_values(args.env_kwargs)
        env = make_env(args.env, args.n_envs, args.seed, env_kwargs)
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
    except (ValueError, TypeError, AssertionError) as error:  # SB3 asserts the action space's type
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    if args.timesteps <= model.learning_starts:
        print(
            f"warning: --timesteps {args.timesteps:,} ends before learning starts (learning_starts="
            f"{model.learning_starts:,}): no gradient step will be taken. Give more --timesteps, or --hyperparams "
            "learning_starts=N with a smaller N.",
            file=sys.stderr,
        )
    output.mkdir(parents=True, exist_ok=True)
    # config.json always describes the run in OUTPUT. A run replaced (--overwrite) is put aside until the new one
    # is saved, with its tensorboard logs (which would otherwise show beside the new run's as a second run,
    # MADDPG_2), and put back if the new one fails or is interrupted.
    if args.overwrite:
        _put_aside(output)
    optimizer = policy_kwargs["optimizer_class"]
    config = dict(vars(args), device=str(model.device), optimizer=f"{optimizer.__module__}.{optimizer.__qualname__}")
    (output / "config.json").write_text(json.dumps(config, indent=2))
    from sb3_adama.common.callbacks import LearningRateLogger

    asked = _StopWhenAsked()
    try:
        with _sigterm_asks(asked):  # `kill <pid>` stops the run as Ctrl-C does, at its next env step
            callback = CallbackList([LearningRateLogger(), asked])
            model.learn(args.timesteps, callback=callback, progress_bar=not args.no_progress_bar)
        if asked.asked and model.num_timesteps < args.timesteps:
            raise KeyboardInterrupt(SIGTERM_MESSAGE)
    except KeyboardInterrupt as stop:
        # The run so far becomes a run folder of its own (its model, config and logs), and OUTPUT holds again what
        # it held before: nothing saved is lost, the old run's or this one's.
        by_sigterm = str(stop) == SIGTERM_MESSAGE
        model.logger.close()  # its tensorboard file flushed before the logs move
        aside = _free_folder(output / INTERRUPTED)
        aside.mkdir()
        model.save(aside / "model.zip")
        with_steps = dict(config, interrupted_at=int(model.num_timesteps))
        (aside / "config.json").write_text(json.dumps(with_steps, indent=2))
        (output / "config.json").unlink(missing_ok=True)
        if (output / "tb").exists():
            (output / "tb").rename(aside / "tb")
        restored = _restore_replaced(output, force=True)
        print(
            f"\nInterrupted{' (SIGTERM)' if by_sigterm else ''} at {model.num_timesteps:,} of {args.timesteps:,} env "
            "steps: the run so far (its model, "
            f"config.json and tensorboard logs) is in {aside}"
            + (f"; the run it was replacing is back in {output}" if restored else "")
            + ".",
            file=sys.stderr,
        )
        return 143 if by_sigterm else 130  # a shell's codes for a process ended by SIGTERM / SIGINT
    except BaseException:
        if _restore_replaced(output, force=True):
            print(f"Training failed: the run it was replacing is back in {output}.", file=sys.stderr)
        raise
    model.save(output / "model.zip")
    shutil.rmtree(output / REPLACED, ignore_errors=True)
    print(f"Saved the model to {output / 'model.zip'}; tensorboard logs in {output / 'tb'}", file=sys.stderr)
    if args.eval_episodes > 0:
        print(report_against_random(model, args, env_kwargs))
    return 0


class _StopWhenAsked(BaseCallback):
    """Ends ``learn`` at the next env step once ``asked`` is set (by SIGTERM: see :func:`_sigterm_asks`)."""

    def __init__(self) -> None:
        super().__init__()
        self.asked = False

    def _on_step(self) -> bool:
        return not self.asked


@contextlib.contextmanager
def _sigterm_asks(callback: _StopWhenAsked) -> Iterator[None]:
    """
    Within the block, SIGTERM asks ``callback`` to end the training at its next env step, rather than raising a
    KeyboardInterrupt at whatever line the signal finds: once, in a loaded test run, a process so interrupted never
    exited (one raised inside tensorboard's event writer may leave its lock held, and closing the logger then
    waits for ever: the likely cause, not shown). Ctrl-C stays Python's KeyboardInterrupt.
    """

    def ask(signum: int, frame: object) -> None:
        callback.asked = True

    previous = signal.signal(signal.SIGTERM, ask)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


# MADDPG's arguments that this command sets from its own options.
OWN_OPTIONS = {
    "env": "--env", "learning_rate": "--learning-rate", "lr_controller": "--lr-controller",
    "lr_controller_kwargs": "--lr-controller-kwargs", "seed": "--seed", "device": "--device",
    "tensorboard_log": "--output (the logs go to OUTPUT/tb)", "n_envs": "--n-envs", "n_timesteps": "--timesteps",
}  # fmt: skip


def _check_hyperparams(hyperparams: dict[str, Any], algorithm: type) -> None:
    """A ``ValueError`` for a ``--hyperparams`` key that has its own option, or that ``algorithm`` does not take."""
    import difflib
    import inspect

    for key in hyperparams:
        if key in OWN_OPTIONS:
            raise ValueError(f"--hyperparams {key}=...: set it with {OWN_OPTIONS[key]}, not --hyperparams.")
    known = set(inspect.signature(algorithm.__init__).parameters) - {"self", "policy", *OWN_OPTIONS}
    unknown = [key for key in hyperparams if key not in known]
    if unknown:
        hints = [f"{key} (did you mean {close[0]}?)" if (close := difflib.get_close_matches(key, known, 1)) else key
                 for key in unknown]  # fmt: skip
        raise ValueError(
            f"--hyperparams {', '.join(hints)}: not an argument of {algorithm.__name__}, which takes "
            f"{', '.join(sorted(known))}."
        )


# What a run writes in OUTPUT; an --overwrite run puts the old ones in REPLACED until it has saved its model. A run
# stopped by Ctrl-C goes to OUTPUT/interrupted/ (interrupted_2/, ... if taken).
RUN_FILES = ("model.zip", "config.json", "tb")
REPLACED = ".replaced"
INTERRUPTED = "interrupted"


def _free_folder(path: pathlib.Path) -> pathlib.Path:
    """``path``, or ``path_2``, ``path_3``, ... : the first that does not exist."""
    candidate, number = path, 1
    while candidate.exists():
        number += 1
        candidate = path.with_name(f"{path.name}_{number}")
    return candidate


def _check_output(output: pathlib.Path) -> None:
    """A ``ValueError`` unless ``output`` is a folder one can write to, or can be made one (nothing is made)."""
    existing = output
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(
            f"--output {str(output)!r}: {str(existing)!r} is a file, not a folder: give --output a folder of your own."
        )
    try:
        with tempfile.NamedTemporaryFile(dir=existing, prefix=".write_check_"):
            pass
    except OSError as error:
        raise ValueError(
            f"--output {str(output)!r}: cannot write in {str(existing)!r} ({error.strerror or error}): give --output "
            "a folder of your own."
        ) from None


def _put_aside(output: pathlib.Path) -> None:
    """Move the run in ``output`` (its model, config and logs) to ``output/.replaced/``."""
    aside = output / REPLACED
    shutil.rmtree(aside, ignore_errors=True)
    aside.mkdir()
    for name in RUN_FILES:
        if (output / name).exists():
            (output / name).rename(aside / name)


def _restore_replaced(output: pathlib.Path, force: bool = False) -> bool:
    """
    Put back the run that an --overwrite run put aside, in place of whatever that run wrote, if the new run did not
    save its model (or ``force``: it failed). A put-aside run beside a saved new model is an old one: removed.

    :return: whether a run was put back
    """
    aside = output / REPLACED
    if not aside.is_dir():
        return False
    if (output / "model.zip").exists() and not force:
        shutil.rmtree(aside, ignore_errors=True)
        return False
    moved = False
    for name in RUN_FILES:
        if (aside / name).exists():
            if (output / name).is_dir():
                shutil.rmtree(output / name)
            else:
                (output / name).unlink(missing_ok=True)
            (aside / name).rename(output / name)
            moved = True
    shutil.rmtree(aside, ignore_errors=True)
    return moved


if __name__ == "__main__":
    sys.exit(main())
