"""
The rl-baselines3-zoo configs (``zoo_configs/<algo>.yml``) as constructor arguments, and a grid search's best rates
written back into one.

An entry is read as rl-zoo reads it: ``n_timesteps``, ``policy``, ``n_envs`` and ``env_kwargs`` are taken out,
``policy_kwargs`` given as a string is evaluated with ``th`` and ``nn`` in scope, ``train_freq`` given as a list
becomes a tuple, and every other key is an argument of the algorithm. ``callback`` is dropped: the experiment
runner attaches its own callbacks (``LearningRateLogger`` among them).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import pathlib
import re
from typing import Any

import numpy as np
import torch as th

from sb3_adama.common.lr_controllers import settings_for
from sb3_adama.common.utils import optional_import

# Env names live in sb3_adama.envs.registry; imported here for the experiments' users of this module.
from sb3_adama.envs.registry import env_label, env_sort_key, env_tag, is_mpe, resolve_env_id  # noqa: F401

# The rl-zoo configs, package data (the repository's zoo_configs/ links to them).
CONFIG_DIR = pathlib.Path(__file__).resolve().parents[1] / "zoo_configs"
ALGORITHMS = ("maddpg", "dop")
# rl-zoo keys the experiment runner cannot honour (they wrap or normalise the env in ways it does not replicate).
_UNSUPPORTED_KEYS = ("normalize", "env_wrapper", "vec_env_wrapper", "frame_stack", "monitor_kwargs")
# Gaussian only: SB3 restarts an Ornstein-Uhlenbeck process at every learn() call, which a run continued from its
# checkpoints makes (so its results would depend on where the checkpoints fall).
NOISE_TYPES = ("normal",)


def _require_yaml() -> Any:
    return optional_import("yaml", "zoo", "reading zoo configs")


def algorithm_class(algo: str) -> type:
    """
    :param algo: ``"maddpg"`` or ``"dop"``
    :return: the algorithm's class (DOP is imported only when asked for)
    """
    if algo == "maddpg":
        from sb3_adama.maddpg import MADDPG

        return MADDPG
    if algo == "dop":
        from sb3_adama.dop import DOP

        return DOP
    raise ValueError(f"Unknown algorithm {algo!r}: use one of {ALGORITHMS}.")


def default_config(algo: str) -> pathlib.Path:
    """The repository's ``zoo_configs/<algo>.yml``."""
    if algo not in ALGORITHMS:
        raise ValueError(f"Unknown algorithm {algo!r}: use one of {ALGORITHMS}.")
    return CONFIG_DIR / f"{algo}.yml"


def read_entries(conf_file: str | pathlib.Path) -> dict[Any, Any]:
    """
    :param conf_file: an rl-zoo YAML config
    :return: its entries, as the YAML has them
    :raises ValueError: a file that is missing, is not YAML, or does not hold a mapping of entries
    """
    path = pathlib.Path(conf_file)
    if not path.is_file():
        raise ValueError(f"Config file {str(path)!r} not found: pass --conf-file with an rl-zoo YAML config.")
    yaml = _require_yaml()
    try:
        entries = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ValueError(f"{path} is not valid YAML: {error}") from None
    if not isinstance(entries, dict):
        raise ValueError(f"{path} holds no entries (a mapping from env names to settings, as rl-zoo's configs do).")
    return entries


def entry_key(entries: dict[Any, Any], env_id: str, conf_file: str | pathlib.Path = "the config") -> str | None:
    """
    The key of ``env_id``'s entry: ``env_id`` itself, or else the one key that names the same env by another of
    the names :func:`resolve_env_id` takes (``gt`` for ``sb3_adama/GoingTogether-v0``); ``None`` when there is none.

    :raises ValueError: several keys name that env
    """
    if env_id in entries:
        return env_id
    matches = []
    for key in entries:
        if not isinstance(key, str) or key == "default":
            continue
        try:
            resolved = resolve_env_id(key)
        except Exception:  # not an env name of any form (rl-zoo's configs may hold others): not this entry
            continue
        if resolved == env_id:
            matches.append(key)
    if len(matches) > 1:
        raise ValueError(f"{conf_file} has several entries for {env_id!r}: {matches}. Keep one of them.")
    return matches[0] if matches else None


def no_entry_error(conf_file: str | pathlib.Path, env_id: str, entries: dict[Any, Any]) -> ValueError:
    """The error for a config without ``env_id``'s entry, with the entries it has."""
    from sb3_adama.envs.registry import made_with_discrete_actions

    # An mpe2 env is discrete unless asked: the entry suggested asks, as a user would have to next.
    continuous = made_with_discrete_actions(env_id)
    entry = "n_timesteps: 100000, policy: MlpPolicy" + (", env_kwargs: {continuous_actions: true}" * continuous)
    train = f"--env {env_id}" + (" --env-kwargs continuous_actions=True" * continuous)
    return ValueError(
        f"{conf_file} has no entry for {env_id!r}; its entries are {sorted(map(str, entries))}. Give the env an "
        f"entry in a config of your own ({env_id!r}: {{{entry}}} for the defaults) and pass it with --conf-file, "
        f"or train it without a config: python -m sb3_adama.train {train}"
    )


def find_entry(conf_file: str | pathlib.Path, env_id: str) -> tuple[str, dict[str, Any]]:
    """
    :param conf_file: an rl-zoo YAML config
    :param env_id: an env's canonical name (:func:`resolve_env_id`)
    :return: the key of its entry (see :func:`entry_key`) and a copy of the entry, as the YAML has it
    """
    entries = read_entries(conf_file)
    key = entry_key(entries, env_id, conf_file)
    if key is None:
        raise no_entry_error(conf_file, env_id, entries)
    return key, copy.deepcopy(entries[key])


def load_entry(conf_file: str | pathlib.Path, env_id: str) -> dict[str, Any]:
    """
    :param conf_file: an rl-zoo YAML config
    :param env_id: its top-level key, or an env's canonical name whose entry is keyed by another of its names
    :return: a copy of the entry, as the YAML has it
    """
    return find_entry(conf_file, env_id)[1]


@dataclasses.dataclass
class EntrySettings:
    """One config entry split as rl-zoo splits it."""

    n_timesteps: int | None  # None where the entry has none
    n_envs: int
    env_kwargs: dict[str, Any]
    # Arguments of the algorithm's constructor (objects, not strings), ``policy`` included.
    model_kwargs: dict[str, Any]


def evaluate_kwargs_string(text: str, key: str) -> dict[str, Any]:
    """``"dict(net_arch=[64, 64], activation_fn=nn.ReLU)"`` -> a dict (``th``, ``nn``, ``np`` in scope, as rl-zoo)."""
    try:
        namespace = {"__builtins__": {}, "dict": dict, "list": list, "th": th, "nn": th.nn, "np": np}
        value = eval(text, namespace)
    except Exception as error:
        raise ValueError(
            f'Cannot evaluate {key}={text!r} ({error}); write it like "dict(net_arch=[64, 64])".'
        ) from error
    if not isinstance(value, dict):
        raise ValueError(f"{key} must evaluate to a dict, got {value!r}.")
    return value


def split_entry(entry: dict[str, Any]) -> EntrySettings:
    """
    :param entry: a config entry (see :func:`load_entry`)
    :return: its budget, number of envs, env arguments and constructor arguments
    """
    if entry is None:
        entry = {}  # an entry with no keys (`env_id:` alone in the YAML): every default
    if not isinstance(entry, dict):
        raise ValueError(f"A config entry must be a mapping of hyperparameters, got {entry!r}.")
    entry = copy.deepcopy(entry)
    unsupported = sorted(set(_UNSUPPORTED_KEYS) & set(entry))
    if unsupported:
        raise ValueError(
            f"The experiment runner does not support the rl-zoo keys {unsupported}: train such an entry with "
            "`python -m sb3_adama.zoo train`, or remove them."
        )
    n_timesteps = entry.pop("n_timesteps", None)  # None: the budget has to come from the command line
    n_timesteps = None if n_timesteps is None else int(float(n_timesteps))
    n_envs = int(entry.pop("n_envs", 1))
    env_kwargs = dict(entry.pop("env_kwargs", None) or {})
    entry.pop("callback", None)
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if isinstance(entry.get(key), str):
            entry[key] = evaluate_kwargs_string(entry[key], key)
    if isinstance(entry.get("train_freq"), list):
        entry["train_freq"] = tuple(entry["train_freq"])
    entry.setdefault("policy", "MlpPolicy")
    return EntrySettings(n_timesteps, n_envs, env_kwargs, entry)


def with_action_noise(model_kwargs: dict[str, Any], n_actions: int) -> dict[str, Any]:
    """
    rl-zoo's ``noise_type: normal`` and ``noise_std`` as the algorithm's ``action_noise``: zero-mean Gaussian noise of
    that standard deviation on every action dimension (actions scaled to [-1, 1]), added to the exploration action
    at every step; a copy of ``model_kwargs`` without them. (rl-zoo's ``ornstein-uhlenbeck`` is refused: SB3
    restarts that process at every ``learn()`` call, so checkpointed runs would change their results.)
    """
    kwargs = dict(model_kwargs)
    noise_type, noise_std = kwargs.pop("noise_type", None), kwargs.pop("noise_std", None)
    if noise_type is None:
        if noise_std is not None:
            raise ValueError("noise_std is given without noise_type: add noise_type: normal (or ornstein-uhlenbeck).")
        return kwargs
    if noise_type not in NOISE_TYPES:
        raise ValueError(
            f"noise_type must be one of {NOISE_TYPES}, got {noise_type!r} (the experiments runner's checkpoints would "
            "restart an Ornstein-Uhlenbeck process; train such an entry with `python -m sb3_adama.zoo train`)."
        )
    if "action_noise" in kwargs:
        raise ValueError("Give either noise_type and noise_std or action_noise, not both.")
    if noise_std is None or not isinstance(noise_std, (int, float)) or not math.isfinite(noise_std) or noise_std < 0:
        raise ValueError(f"noise_type {noise_type!r} needs noise_std, a number >= 0 (0.1, say), got {noise_std!r}.")
    from stable_baselines3.common.noise import NormalActionNoise

    kwargs["action_noise"] = NormalActionNoise(mean=np.zeros(n_actions), sigma=float(noise_std) * np.ones(n_actions))
    return kwargs


def controller_settings(model_kwargs: dict[str, Any], alias: str) -> dict[str, Any]:
    """
    The settings of controller ``alias`` in an entry's ``lr_controller_kwargs``: its part when they are keyed by alias
    (as in the repository's configs), or all of them when they are plain and belong to the entry's ``lr_controller``.
    """
    return settings_for(model_kwargs.get("lr_controller_kwargs"), alias, model_kwargs.get("lr_controller", "adama"))


def _yaml_float(value: float) -> str:
    """A float PyYAML reads back as a float (it reads ``1e-05``, without a dot, as a string)."""
    text = repr(float(value))
    if "e" in text and "." not in text.split("e")[0]:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}.0e{exponent}"
    return text


def write_fixed_rates(
    conf_file: str | pathlib.Path, env_id: str, critic_lr: float, actor_lr_norm: float, note: str
) -> None:
    """
    Write a grid search's best pair into a config, in place: the entry's one-line ``fixed: {critic_lr: ...,
    actor_lr_norm: ...}`` under ``lr_controller_kwargs`` gets the new rates and ``note`` as its comment; everything
    else in the file, comments included, is kept (``adaptive_direction`` merges ``fixed`` in the repository's
    configs, so it follows). An entry that is an alias of another (``name: *anchor``) first gets lines of its own
    (``<<: *anchor`` and its own ``lr_controller_kwargs``), so that the other entry keeps its rates; one that merges
    another (``<<: *anchor``) without a ``fixed`` line of its own is refused with what to add.

    :param conf_file: the YAML config
    :param env_id: the entry to change
    :param critic_lr: the new l_c
    :param actor_lr_norm: the new ||l_a||
    :param note: the comment to put on that line
    """
    path = pathlib.Path(conf_file)
    path.write_text(_with_fixed_rates(path, env_id, critic_lr, actor_lr_norm, note))
    written = controller_settings(split_entry(load_entry(path, env_id)).model_kwargs, "fixed")
    assert math.isclose(written["critic_lr"], critic_lr) and math.isclose(written["actor_lr_norm"], actor_lr_norm)


def check_fixed_rates_writable(conf_file: str | pathlib.Path, env_id: str) -> None:
    """Raise the ``ValueError`` that :func:`write_fixed_rates` would, without writing: for a check before training."""
    if not pathlib.Path(conf_file).is_file():
        raise ValueError(
            f"--write-config {str(conf_file)!r} is not a file: give the rl-zoo config (with an entry for {env_id}) "
            "that the best pair is to be written into."
        )
    _with_fixed_rates(pathlib.Path(conf_file), env_id, 1.0, 1.0, "check")


def _with_fixed_rates(path: pathlib.Path, env_id: str, critic_lr: float, actor_lr_norm: float, note: str) -> str:
    """The text of ``path`` with the entry's fixed pair replaced (see :func:`write_fixed_rates`)."""
    env_id, entry = find_entry(path, env_id)  # the entry exists; its key as written
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    key = rf"^['\"]?{re.escape(env_id)}['\"]?\s*:"
    start = next(i for i, line in enumerate(lines) if re.match(key, line))
    alias = re.match(rf"({key})\s*\*([\w-]+)\s*(#.*)?$", lines[start])
    if alias:
        # The key as written (quotes included) and its comment stay on the entry's first line.
        head = alias.group(1) + (f"  {alias.group(3)}" if alias.group(3) else "")
        lines[start : start + 1] = [f"{head}\n", *_own_lines(text, env_id, alias.group(2), entry)]
    end = next((i for i in range(start + 1, len(lines)) if re.match(r"^[^\s#]", lines[i])), len(lines))
    pattern = re.compile(r"^(\s+fixed:\s*(?:&[\w-]+\s+)?)\{[^}\n]*\}[^\n]*")
    for i in range(start + 1, end):
        match = pattern.match(lines[i])
        if match:
            newline = "\n" if lines[i].endswith("\n") else ""
            rates = f"{{critic_lr: {_yaml_float(critic_lr)}, actor_lr_norm: {_yaml_float(actor_lr_norm)}}}"
            lines[i] = f"{match.group(1)}{rates}  # {note}{newline}"
            return "".join(lines)
    raise ValueError(
        f"The entry {env_id!r} of {path} has no one-line `fixed: {{critic_lr: ..., actor_lr_norm: ...}}` under "
        "lr_controller_kwargs to update: add one (see zoo_configs/maddpg.yml)."
    )


def _own_lines(text: str, env_id: str, anchor: str, entry: dict[str, Any]) -> list[str]:
    """
    An alias entry's own lines under its key: ``<<: *anchor`` and its ``lr_controller_kwargs``, one line per
    controller alias.
    A controller whose settings hold the fixed pair merges the new ``fixed`` line (an anchor of its own), as the
    repository's ``adaptive_direction`` does, so that it follows the pair.
    """
    yaml = _require_yaml()
    kwargs = entry.get("lr_controller_kwargs")
    if not isinstance(kwargs, dict) or not isinstance(kwargs.get("fixed"), dict):
        return [f"  <<: *{anchor}\n"]
    own_anchor = re.sub(r"[^\w]+", "-", env_id).strip("-") + "-fixed"
    while f"&{own_anchor}" in text:
        own_anchor += "-"
    fixed = kwargs["fixed"]
    pair = {name: fixed.get(name) for name in ("critic_lr", "actor_lr_norm")}

    def flow(value: Any) -> str:
        return yaml.safe_dump(value, default_flow_style=True, sort_keys=False, width=10**6).strip()

    followers = {
        name
        for name, settings in kwargs.items()
        if name != "fixed" and isinstance(settings, dict) and all(settings.get(k) == v for k, v in pair.items())
    }
    out = [f"  <<: *{anchor}\n", "  lr_controller_kwargs:\n"]
    for name, settings in kwargs.items():
        if name == "fixed":
            out.append(f"    fixed: {'&' + own_anchor + ' ' if followers else ''}{flow(settings)}\n")
        elif name in followers:
            rest = {k: v for k, v in settings.items() if k not in pair}
            inner = flow(rest)[1:-1] if rest else ""
            out.append(f"    {name}: {{<<: *{own_anchor}{', ' + inner if inner else ''}}}\n")
        else:
            out.append(f"    {name}: {flow(settings)}\n")
    return out
