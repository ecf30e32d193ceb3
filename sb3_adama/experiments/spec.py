"""
The runs of a comparison: :class:`RunSpec` (one run: what it trains and where it writes) and :func:`plan_runs`
(every method of every env with every seed, from a config's entries).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_adama.common.lr_controllers import DEFAULT_ACTOR_FLOOR
from sb3_adama.envs.registry import env_tag, make_env
from sb3_adama.experiments.checkpoints import NAMES as CHECKPOINT_NAMES
from sb3_adama.experiments.checkpoints import differing_keys, with_actor_floor
from sb3_adama.experiments.methods import get_method

# Env steps between two checkpoints of a run (a MuJoCo run of 3e5 steps at ~100 steps/s: one every ~8 minutes).
DEFAULT_CHECKPOINT_FREQ = 50_000


@dataclasses.dataclass
class RunSpec:
    """
    One training run.

    :param algo: ``"maddpg"`` or ``"dop"``
    :param env_id: registered Gymnasium id
    :param method: a name of :data:`sb3_adama.experiments.methods.METHODS`
    :param seed: seed of the model, its env and its exploration
    :param directory: the run's folder
    :param timesteps: training budget in env steps
    :param eval_freq: evaluate every this many env steps (and before training, and at the end)
    :param eval_episodes: evaluation episodes per evaluation
    :param n_envs: env copies stepped together (the MPE scenarios as one batched vector env)
    :param env_kwargs: the env's arguments
    :param model_kwargs: the constructor arguments: the config entry's with the method's changes
    :param controller_overrides: controller arguments replacing some in ``model_kwargs`` (the grid search's rates)
    :param tensorboard: write the tensorboard log
    :param save_model: save the final model
    :param log_freq: ``LearningRateLogger``'s frequency, in gradient steps
    :param device: torch device
    :param checkpoint_freq: write a checkpoint every this many env steps (0: none). Not a setting of the results:
        a run gives the same results whatever it is, interrupted or not.
    """

    algo: str
    env_id: str
    method: str
    seed: int
    directory: str
    timesteps: int
    eval_freq: int
    eval_episodes: int
    n_envs: int = 1
    env_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    model_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    controller_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    tensorboard: bool = True
    save_model: bool = True
    log_freq: int = 1
    device: str = "auto"
    checkpoint_freq: int = DEFAULT_CHECKPOINT_FREQ

    @property
    def path(self) -> pathlib.Path:
        return pathlib.Path(self.directory)

    @property
    def name(self) -> str:
        return f"{self.algo}/{env_tag(self.env_id)}/{self.method}/seed_{self.seed}"

    def constructor_kwargs(self) -> dict[str, Any]:
        """The algorithm's arguments (other than env, seed, device, logging): ``model_kwargs`` with the overrides."""
        # A copy: the algorithm keeps (and fills in) the dicts it is given, such as policy_kwargs.
        kwargs = copy.deepcopy(self.model_kwargs)
        kwargs["lr_controller_kwargs"] = {**kwargs.get("lr_controller_kwargs", {}), **self.controller_overrides}
        return kwargs

    def settings(self) -> dict[str, Any]:
        """What defines the run's results (not where it runs or what it saves), as JSON values."""
        settings = jsonable(
            {
                "algo": self.algo,
                "env": self.env_id,
                "method": self.method,
                "seed": self.seed,
                "timesteps": self.timesteps,
                "eval_freq": self.eval_freq,
                "eval_episodes": self.eval_episodes,
                "n_envs": self.n_envs,
                "env_kwargs": self.env_kwargs,
                "model_kwargs": self.constructor_kwargs(),
            }
        )
        return with_actor_floor(settings, DEFAULT_ACTOR_FLOOR)  # the default, written out

    def is_done(self) -> bool:
        return (self.path / "done.json").is_file()


def jsonable(value: Any) -> Any:
    """Constructor arguments as JSON values: classes by their import path, tuples as lists."""
    if isinstance(value, dict):
        return {str(key): jsonable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(item) for item in value]
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)


def _stored_settings(path: pathlib.Path) -> dict[str, Any] | None:
    """The ``settings`` of a JSON file (a run's ``config.json``, a checkpoint's ``state.json``), None if unreadable."""
    try:
        stored = json.loads(path.read_text())["settings"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    # Recorded without an actor_floor: recorded while AdaMa's default was eq. (1) as written.
    return with_actor_floor(stored, 0.0) if isinstance(stored, dict) else None


def config_settings(run_dir: pathlib.Path) -> dict[str, Any] | None:
    """The settings in the run's ``config.json``, or None where it is missing or unreadable."""
    return _stored_settings(run_dir / "config.json")


def recorded_settings(run_dir: pathlib.Path) -> dict[str, Any] | None:
    """
    The settings the run in ``run_dir`` was trained with: its ``config.json``'s or, where that file is missing or
    unreadable, its checkpoints' own (each ``state.json`` records them); None where nothing in the folder says (a
    folder cut short when its run began, before any checkpoint: nothing of that run to lose).
    """
    for path in (run_dir / "config.json", *(run_dir / name / "state.json" for name in CHECKPOINT_NAMES)):
        stored = _stored_settings(path)
        if stored is not None:
            return stored
    return None


def settings_differ(spec: RunSpec) -> list[str]:
    """
    The settings in which the run already in ``spec``'s folder differs from ``spec`` (what
    :func:`recorded_settings` finds there; nothing when the folder says nothing).
    """
    stored = recorded_settings(spec.path)
    return [] if stored is None else differing_keys(stored, spec.settings())


def finished_without_summary(spec: RunSpec) -> str | None:
    """
    Why ``spec``'s folder holds a finished run although its ``done.json`` is gone (its final ``model.zip``, written
    after the last evaluation, with no checkpoint to continue from), or None: such a run must not be trained again
    over its model. (A run saved without its model is trained again: the same seed gives the same evaluations.)
    """
    if spec.is_done() or not spec.path.is_dir() or any((spec.path / name).is_dir() for name in CHECKPOINT_NAMES):
        return None
    return "its final model.zip" if (spec.path / "model.zip").is_file() else None


def check_finished(specs: Sequence[RunSpec]) -> None:
    """
    Raise ``ValueError`` if a run in the output, finished or started (its checkpoints would be thrown away), was
    trained with other settings than asked for now: a mistyped budget or hyperparameter must not cost a run.
    """
    conflicts: dict[str, list[str]] = {"finished": [], "started": []}
    orphans = []
    for spec in specs:
        keys = settings_differ(spec)
        if keys:
            conflicts["finished" if spec.is_done() else "started"].append(f"{spec.path} ({', '.join(keys)})")
        elif (why := finished_without_summary(spec)) is not None:
            orphans.append(f"{spec.path} ({why})")
    if conflicts["finished"]:
        found = conflicts["finished"]
        raise ValueError(
            f"{len(found)} finished run(s) were trained with other settings than these, e.g. "
            f"{'; '.join(found[:3])}. Finished runs are never trained again: use another --output, or delete them."
        )
    if conflicts["started"]:
        found = conflicts["started"]
        raise ValueError(
            f"{len(found)} unfinished run(s) were started with other settings than these, e.g. "
            f"{'; '.join(found[:3])}. Their checkpoints would be thrown away: rerun with the settings they were "
            "started with (their config.json, or their checkpoints' state.json where that is lost) to continue them, "
            "use another --output, or delete their folders to start them again with these settings."
        )
    if orphans:
        raise ValueError(
            f"{len(orphans)} run folder(s) hold a finished run whose done.json is gone, e.g. {'; '.join(orphans[:3])}"
            ". Training them again would write over what they saved: put their done.json back (from a copy), or "
            "delete their folders to train them again."
        )


def plan_runs(
    algo: str,
    env_ids: Sequence[str],
    methods: dict[str, Sequence[str]],
    seeds: Sequence[int],
    output: str | pathlib.Path,
    conf_file: str | pathlib.Path | None = None,
    timesteps: int | None = None,
    eval_freq: int | None = None,
    eval_episodes: int = 10,
    n_envs: int | None = None,
    hyperparams: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    **options: Any,
) -> list[RunSpec]:
    """
    The runs of a comparison, every method of every env with every seed, from a config's entries.

    :param algo: ``"maddpg"`` or ``"dop"``
    :param env_ids: registered env ids, each an entry of the config
    :param methods: the method names to run in each env, by env id
    :param seeds: the seeds
    :param output: the output folder (runs go to ``output/<algo>/<env>/<method>/seed_<k>``)
    :param conf_file: the rl-zoo config (default: the repository's ``zoo_configs/<algo>.yml``)
    :param timesteps: budget in env steps (default: the entry's ``n_timesteps``)
    :param eval_freq: env steps between evaluations (default: a fiftieth of the budget)
    :param eval_episodes: episodes per evaluation
    :param n_envs: env copies (default: the entry's ``n_envs``, else 1)
    :param hyperparams: constructor arguments replacing the entry's (``policy_kwargs`` may be a string, as in configs)
    :param env_kwargs: env arguments added to the entry's ``env_kwargs``, replacing the keys it has
    :param options: other :class:`RunSpec` fields (``tensorboard``, ``save_model``, ``log_freq``, ``device``)
    """
    from sb3_adama.experiments.config import (
        default_config,
        evaluate_kwargs_string,
        load_entry,
        split_entry,
        with_action_noise,
    )

    conf_file = conf_file or default_config(algo)
    specs = []
    for env_id in env_ids:
        entry = split_entry(load_entry(conf_file, env_id))
        model_kwargs = dict(entry.model_kwargs)
        for key, value in (hyperparams or {}).items():
            if key in ("n_timesteps", "n_envs", "env_kwargs"):
                raise ValueError(
                    f"Set {key} with its own option (--timesteps, --n-envs, --env-kwargs KEY=VALUE ...), not "
                    "--hyperparams."
                )
            if key.endswith("_kwargs") and isinstance(value, str):
                value = evaluate_kwargs_string(value, key)
            model_kwargs[key] = value
        with_action_noise(model_kwargs, 1)  # a wrong noise_type or noise_std is said now, before any run trains
        run_env_kwargs = {**entry.env_kwargs, **(env_kwargs or {})}
        n_agents = _count_agents(env_id, run_env_kwargs)
        # None is "not given" (the entry's budget, 50 evaluations); 0 is a value, and refused.
        if timesteps is None and entry.n_timesteps is None:
            raise ValueError(
                f"The config entry of {env_id!r} in {conf_file} has no n_timesteps (its training budget in env "
                "steps): add one, or give the budget with --timesteps."
            )
        budget = int(entry.n_timesteps if timesteps is None else timesteps)
        frequency = int(max(1, budget // 50) if eval_freq is None else eval_freq)
        given = {"--timesteps": budget, "--eval-freq": frequency, "--eval-episodes": eval_episodes}
        wrong = [f"{option} {value}" for option, value in given.items() if value < 1]
        if wrong:  # (only what was wrong: --eval-freq is derived from --timesteps when not given)
            raise ValueError(f"{' and '.join(wrong)}: each of --timesteps, --eval-freq, --eval-episodes must be >= 1.")
        for method in methods[env_id]:
            method_kwargs = get_method(method).model_kwargs(model_kwargs, n_agents)
            for seed in seeds:
                directory = pathlib.Path(output) / algo / env_tag(env_id) / method / f"seed_{seed}"
                specs.append(
                    RunSpec(
                        algo=algo,
                        env_id=env_id,
                        method=method,
                        seed=int(seed),
                        directory=str(directory),
                        timesteps=budget,
                        eval_freq=frequency,
                        eval_episodes=int(eval_episodes),
                        n_envs=int(entry.n_envs if n_envs is None else n_envs),
                        env_kwargs=run_env_kwargs,
                        model_kwargs=method_kwargs,
                        **options,
                    )
                )
    return specs


def _count_agents(env_id: str, env_kwargs: dict[str, Any]) -> int:
    """The env's number of agents (one copy built and closed): one for a Gymnasium env without a layout, as MADDPG."""
    env = make_env(env_id, 1, None, dict(env_kwargs))
    try:
        return len(env.get_attr("agent_layout")[0]["agents"])
    except AttributeError:  # a single-agent Gymnasium env (Pendulum-v1): MADDPG trains it as one agent
        return 1
    finally:
        env.close()
