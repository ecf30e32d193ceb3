"""
Env names and env construction: the one place that turns a name into an env.

A name given to the package's tools (``python -m sb3_adama.train --env``, ``python -m sb3_adama.experiments run
--env``, a config entry's key, ``python -m sb3_adama.zoo train --env``) is resolved by :func:`resolve_env_id`, in
this order; the first form that matches wins:

1. one of the package's four MPE scenarios by any of its names (``gt``, ``going_together``,
   ``GoingTogether-v0``, ``sb3_adama/GoingTogether-v0``);
2. a registered Gymnasium id (``sb3_adama/Ant-4x2-v0``, or such an id without the package's namespace);
3. a PettingZoo registry id (PettingZoo 1.28 and newer: ``mpe/simple_spread-v4``, ``sb3_adama/going_together-v0``;
   ``mpe/simple_spread`` without a version is its newest one). Where the installed PettingZoo has no registry, or
   the package that provides the namespace does not register into it (mpe2 before 1.2), ``ns/name-vN`` is looked
   up as the module ``<package>.<name>_vN`` (``mpe`` is provided by ``mpe2``);
4. the import path of a module with ``parallel_env`` (``mpe2.simple_spread_v4``).

So a name that is both a Gymnasium id and a PettingZoo id is the Gymnasium env; the PettingZoo one is then reached
by its module path. PettingZoo envs are trained through :class:`~sb3_adama.envs.wrappers.JointActionWrapper`; of
their keyword arguments, ``append_state``, ``reward`` and ``state_space`` go to the wrapper, the others to the env.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import pkgutil
import re
from collections.abc import Callable
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

# Packages that provide a PettingZoo registry namespace without being named after it.
NAMESPACE_PACKAGES = {"mpe": "mpe2"}
# Keyword arguments of JointActionWrapper, taken out of an env's kwargs.
WRAPPER_KWARGS = ("append_state", "reward", "state_space", "finished_agents")
_PETTINGZOO_ID = re.compile(r"^(?P<namespace>[\w.-]+)/(?P<name>[\w.-]+?)(?:-v(?P<version>\d+))?$")


class UnknownEnvError(ValueError):
    """A name that is none of the forms :func:`resolve_env_id` knows."""


def _scenario_id(name: str) -> str | None:
    from sb3_adama.envs.mpe import SCENARIOS, scenario_name

    try:
        return SCENARIOS[scenario_name(name)].gym_id
    except ValueError:
        return None


def _gymnasium_id(name: str) -> str | None:
    import sb3_adama  # noqa: F401  (registers the package's ids)

    for candidate in (name, f"sb3_adama/{name}"):
        if candidate in gym.registry:
            return candidate
    return None


def _pettingzoo_registry() -> dict[str, Any] | None:
    """PettingZoo's parallel registry with every known namespace's package imported, or None before PettingZoo 1.28."""
    import pettingzoo

    registry = getattr(pettingzoo, "parallel_registry", None)
    if registry is None:
        return None
    for package in NAMESPACE_PACKAGES.values():
        if importlib.util.find_spec(package) is not None:
            importlib.import_module(package)  # registers its ids (mpe2 1.2 and newer)
    return registry


def _registry_id(name: str, api: str = "parallel") -> str | None:
    """``name`` as an id of PettingZoo's ``api`` ("parallel" or "aec") registry, or None."""
    registry = _pettingzoo_registry()
    if registry is None or "/" not in name:
        return None
    import pettingzoo

    try:
        return pettingzoo.spec(api, name).id
    except Exception:  # PettingZoo's NameNotFound, VersionNotFound, NamespaceNotFound; a malformed id
        return None


def _module_with_parallel_env(path: str) -> Any | None:
    if not re.fullmatch(r"[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*", path):  # a module's import path, top level too
        return None
    try:
        exists = importlib.util.find_spec(path.split(".")[0]) is not None and importlib.util.find_spec(path) is not None
    except ImportError:  # a parent package that is missing or fails to import
        return None
    if not exists:
        return None
    if "." not in path and not _defines_parallel_env(path):
        # A single word is often a typo or a script in the current folder (`train`, `setup`): not imported, so not
        # run, unless its source defines parallel_env.
        return None
    try:
        module = importlib.import_module(path)
    except ImportError as error:
        raise UnknownEnvError("The env is there, but " + _import_failure(path, error)) from error
    if callable(getattr(module, "parallel_env", None)):
        return module
    if "." in path and callable(getattr(module, "env", None)):
        raise UnknownEnvError(aec_only_message(path))
    return None


def _import_failure(path: str, error: ImportError) -> str:
    """Why the env module ``path`` exists but does not import, and what to do."""
    missing = error.name if isinstance(error, ModuleNotFoundError) and error.name else None
    if missing is not None and missing.split(".")[0] != path.split(".")[0]:
        # A package it needs is not installed; PettingZoo's own envs name theirs as extras (pettingzoo[sisl]).
        family = path.split(".")[1] if path.startswith("pettingzoo.") and path.count(".") >= 2 else None
        install = f"pip install 'pettingzoo[{family}]'" if family else f"install {missing.split('.')[0]}"
        return f"the env module {path!r} needs {missing!r}, which is not installed: {install}."
    # The module is there but its own imports fail (often a version mismatch between packages): say so.
    return (
        f"the env module {path!r} cannot be imported: {error}. Check that its package is compatible "
        "with the installed PettingZoo (the versions scripts/setup_env.sh installs are tested together)."
    )


def aec_only_message(name: str) -> str:
    """The error for a PettingZoo env that exists only in the turn-based (AEC) API."""
    return (
        f"{name!r} is a PettingZoo AEC env (agents take turns) with no parallel form: MADDPG and DOP train agents "
        "that act at the same time, through PettingZoo's parallel API (parallel_env). Give an env that has one "
        "(mpe/simple_spread-v4, sisl/multiwalker-v10, or a module with parallel_env)."
    )



def _defines_parallel_env(path: str) -> bool:
    """Whether the top-level module ``path``'s source (found, not imported) names ``parallel_env``."""
    spec = importlib.util.find_spec(path)
    try:
        source = spec.loader.get_source(path) if spec is not None and spec.loader is not None else None
    except (ImportError, OSError, AttributeError):
        return False
    return source is not None and "parallel_env" in source


def _namespace_module(name: str) -> str | None:
    """``mpe/simple_spread-v3`` -> ``mpe2.simple_spread_v3`` where that module exists: a registry id, no registry."""
    match = _PETTINGZOO_ID.match(name)
    if match is None or match["version"] is None:
        return None
    package = NAMESPACE_PACKAGES.get(match["namespace"], match["namespace"])
    path = f"{package}.{match['name']}_v{match['version']}"
    return path if _module_with_parallel_env(path) is not None else None


def _known_names() -> list[str]:
    from sb3_adama.envs.mpe import SCENARIOS

    names = list(gym.registry) + [alias for scenario in SCENARIOS.values() for alias in (scenario.name, scenario.short)]
    registry = _pettingzoo_registry()
    if registry is not None:
        names += list(registry)
    for package in dict.fromkeys(NAMESPACE_PACKAGES.values()):
        spec = importlib.util.find_spec(package)
        if spec is not None and spec.submodule_search_locations:
            names += [f"{package}.{info.name}" for info in pkgutil.iter_modules(spec.submodule_search_locations)]
    return names


def unknown_env_message(name: str) -> str:
    """The error for a name that is none of the forms: the forms, with examples, and the closest known names."""
    known = _known_names()
    lowered = {name.lower(): name for name in known}
    close = difflib.get_close_matches(name, known, n=5, cutoff=0.6)
    close += [lowered[key] for key in difflib.get_close_matches(name.lower(), list(lowered), n=5)]
    close = list(dict.fromkeys(close))
    hint = f" Closest known names: {', '.join(close[:5])}." if close else ""
    return (
        f"Unknown env {name!r}: it is neither a registered Gymnasium id (sb3_adama/GoingTogether-v0, "
        "sb3_adama/Ant-4x2-v0, or an MPE scenario's short name gt, cn, pp, cl), a PettingZoo registry id "
        "(mpe/simple_spread-v4) nor an importable module with parallel_env (mpe2.simple_spread_v4)." + hint
    )


def resolve_env_id(name: str) -> str:
    """
    :param name: an env by any of the forms in this module's text
    :return: its canonical name: the Gymnasium id (``sb3_adama/GoingTogether-v0``), the PettingZoo registry id with
        its version (``mpe/simple_spread-v4``) or the module path (``mpe2.simple_spread_v4``)
    :raises UnknownEnvError: a name of none of these forms, with the closest known names
    """
    name = str(name).strip()
    if not name:
        raise UnknownEnvError("The env name is empty: " + unknown_env_message(name).split(": ", 1)[1])
    for lookup in (_scenario_id, _gymnasium_id, _registry_id):
        found = lookup(name)
        if found is not None:
            return found
    if _namespace_module(name) is not None or _module_with_parallel_env(name) is not None:
        return name
    aec = _registry_id(name, "aec")  # in the turn-based registry only
    if aec is not None:
        raise UnknownEnvError(aec_only_message(aec))
    raise UnknownEnvError(unknown_env_message(name))


def env_kind(env_id: str) -> str:
    """
    :param env_id: a name :func:`resolve_env_id` returned
    :return: ``"mpe"`` (the package's scenarios), ``"gymnasium"``, ``"pettingzoo"`` (a registry id) or ``"module"``
    """
    if is_mpe(env_id):
        return "mpe"
    if env_id in gym.registry:
        return "gymnasium"
    if _registry_id(env_id) is not None or _namespace_module(env_id) is not None:
        return "pettingzoo"
    if _module_with_parallel_env(env_id) is not None:
        return "module"
    raise UnknownEnvError(unknown_env_message(env_id))


def parallel_env_creator(env_id: str) -> Callable[..., Any]:
    """
    :param env_id: a PettingZoo registry id or module path (see :func:`resolve_env_id`)
    :return: the function that makes its PettingZoo ``ParallelEnv`` from keyword arguments
    """
    registered = _registry_id(env_id)
    if registered is not None:
        import pettingzoo

        def make(**kwargs: Any) -> Any:
            from pettingzoo.env_registry.exceptions import FailedToImport

            try:
                return pettingzoo.make("parallel", registered, **kwargs)
            except FailedToImport as error:  # its entry point's imports fail: often an optional dependency missing
                cause = error.__cause__
                entry_point = getattr(pettingzoo.spec("parallel", registered), "entry_point", None)
                if isinstance(cause, ImportError) and isinstance(entry_point, str):
                    raise UnknownEnvError(
                        f"The env {registered!r} is in PettingZoo's registry, but "
                        + _import_failure(entry_point.split(":")[0], cause)
                    ) from error
                raise UnknownEnvError(
                    f"The env {registered!r} is in PettingZoo's registry but cannot be made: {error}"
                ) from error

        return make
    module = _module_with_parallel_env(_namespace_module(env_id) or env_id)
    if module is None:
        raise UnknownEnvError(unknown_env_message(env_id))
    return module.parallel_env


def made_with_discrete_actions(env_id: str) -> bool:
    """
    Whether the PettingZoo env ``env_id``, made with its default arguments, acts in discrete actions though it
    offers continuous ones (``continuous_actions=False``, mpe2's default); False for any other env or one that
    cannot be made.
    """
    if env_kind(env_id) not in ("pettingzoo", "module"):
        return False
    try:
        parallel_env = parallel_env_creator(env_id)()
    except Exception:  # noqa: BLE001  (only a hint depends on it)
        return False
    try:
        return getattr(getattr(parallel_env, "unwrapped", parallel_env), "continuous_actions", None) is False
    finally:
        close = getattr(parallel_env, "close", None)
        if callable(close):
            close()


def make_joint_env(env_id: str, **kwargs: Any) -> gym.Env:
    """
    One joint-action Gymnasium env for any name (see :func:`resolve_env_id`).

    :param env_id: the env's name
    :param kwargs: the env's arguments; for a PettingZoo env, ``append_state``, ``reward`` and ``state_space`` go to
        ``JointActionWrapper``
    """
    env_id = resolve_env_id(env_id)
    if env_id in gym.registry:
        return gym.make(env_id, **kwargs)
    return _wrapped_parallel_env(env_id, kwargs)


def as_gymnasium_env(env: Any) -> Any:
    """
    An algorithm's ``env`` argument as SB3 takes it: a Gymnasium id (also ``"gt"`` and the other forms that resolve
    to one, and ``"module:Env-v0"``) is left to SB3 as that id; any other name of this module's text is made as one
    joint-action env (:func:`make_joint_env`); a PettingZoo ``ParallelEnv`` is wrapped in
    :class:`~sb3_adama.envs.wrappers.JointActionWrapper` (with the wrapper's defaults, as for a name), and a PettingZoo
    AEC env is refused with what to do. Anything else (a Gymnasium env, a ``VecEnv``, ``None``) is returned as it is.

    :param env: the env, or its name
    :raises UnknownEnvError: a name of none of the known forms
    :raises ValueError: an AEC env
    """
    if isinstance(env, str):
        try:
            env_id = resolve_env_id(env)
        except UnknownEnvError:
            if ":" in env:  # "module:Env-v0": Gymnasium imports the module, and SB3 makes the env
                return env
            raise
        if env_id in gym.registry:
            return env_id  # SB3 makes it, as for any Gymnasium id (render_mode="rgb_array", for videos)
        try:  # as SB3 makes a Gymnasium env by name, with frames for videos where the env can render them
            return make_joint_env(env_id, render_mode="rgb_array")
        except TypeError:
            return make_joint_env(env_id)
    if isinstance(env, gym.Env) or env is None:
        return env
    from pettingzoo.utils.env import AECEnv, ParallelEnv

    from sb3_adama.envs.wrappers import JointActionWrapper

    if isinstance(env, AECEnv):
        raise ValueError(
            f"{type(env).__name__} is a PettingZoo AEC env; MADDPG trains on parallel envs of cooperating agents. "
            "Pass the module's `parallel_env(...)` instead, or convert it with "
            "`pettingzoo.utils.conversions.aec_to_parallel(env)`."
        )
    if isinstance(env, ParallelEnv) or is_parallel_like(env):
        return JointActionWrapper(env)
    return env


def is_parallel_like(env: Any) -> bool:
    """Whether ``env`` has a PettingZoo parallel env's interface without subclassing ``ParallelEnv`` (a hand-written
    env): its agents, per-agent spaces, ``reset`` and ``step``, and not a Gymnasium env's single spaces."""
    return hasattr(env, "possible_agents") and all(
        callable(getattr(env, name, None)) for name in ("reset", "step", "observation_space", "action_space")
    )


def _wrapped_parallel_env(env_id: str, kwargs: dict[str, Any]) -> gym.Env:
    """``JointActionWrapper`` around a PettingZoo env: the wrapper's arguments to it, the others to the env."""
    from sb3_adama.envs.wrappers import JointActionWrapper

    kwargs = dict(kwargs)
    wrapper_kwargs = {key: kwargs.pop(key) for key in WRAPPER_KWARGS if key in kwargs}
    parallel_env = parallel_env_creator(env_id)(**kwargs)
    if getattr(getattr(parallel_env, "unwrapped", parallel_env), "continuous_actions", None) is False:
        # Made by name with its default discrete actions (mpe2): say how to ask for the continuous ones by name.
        raise ValueError(
            f"{env_id} was made with discrete actions (continuous_actions=False, mpe2's default), and MADDPG and DOP "
            "act in continuous actions only. Ask for them in the env's arguments: `--env-kwargs "
            "continuous_actions=True` (python -m sb3_adama.train; `continuous_actions:True` for python -m "
            "sb3_adama.zoo), `env_kwargs: {continuous_actions: true}` in a config entry, or "
            f"`make_joint_env({env_id!r}, continuous_actions=True)` (from sb3_adama.envs.registry) as the env of "
            "MADDPG('MlpPolicy', env)."
        )
    return JointActionWrapper(parallel_env, **wrapper_kwargs)


def make_env(
    env_id: str,
    n_envs: int,
    seed: int | None,
    env_kwargs: dict[str, Any],
    wrapper: Callable[[gym.Env], gym.Env] | None = None,
) -> VecEnv:
    """
    A vector env of ``n_envs`` copies for any name (see :func:`resolve_env_id`). The package's MPE scenarios are
    stepped as one batched vector env; every other env as a ``DummyVecEnv`` of :func:`make_joint_env`.

    :param env_id: the env's name
    :param n_envs: number of copies
    :param seed: the vector env's seed (copy i gets ``seed + i``), or None
    :param env_kwargs: the env's arguments
    :param wrapper: applied to each copy of a ``DummyVecEnv`` (not to the batched MPE env)
    """
    from sb3_adama.envs.mpe import make_vec_env, scenario_name

    env_id = resolve_env_id(env_id)

    def factory() -> gym.Env:
        env = make_joint_env(env_id, **dict(env_kwargs))
        return env if wrapper is None else wrapper(env)

    try:
        if is_mpe(env_id):
            return make_vec_env(scenario_name(env_id), n_envs, seed=seed, **env_kwargs)
        vec_env = DummyVecEnv([factory] * n_envs)
    except (TypeError, ValueError) as error:
        if not env_kwargs:
            raise
        # The env's own message ("'str' object cannot be interpreted as an integer") does not say which argument.
        raise ValueError(f"{env_id} could not be made with the env arguments {env_kwargs}: {error}") from error
    if seed is not None:
        vec_env.seed(seed)
    return vec_env


def register_gymnasium_id(name: str) -> str:
    """
    Make any name a Gymnasium id, for tools that only know ``gym.make`` (rl-zoo): a PettingZoo registry id or module
    path is registered under its own name (both are valid Gymnasium ids) as ``JointActionWrapper`` around it.

    :param name: the env's name
    :return: the Gymnasium id
    """
    env_id = resolve_env_id(name)
    if env_id not in gym.registry:
        gym.register(id=env_id, entry_point=_JointEnvEntryPoint(env_id))
    return env_id


class _JointEnvEntryPoint:
    """A picklable entry point (rl-zoo may pickle env constructors for subprocess vector envs)."""

    def __init__(self, env_id: str) -> None:
        self.env_id = env_id

    def __call__(self, **kwargs: Any) -> gym.Env:
        return _wrapped_parallel_env(self.env_id, kwargs)


def env_tag(env_id: str) -> str:
    """The env id as a folder name, as rl-zoo writes it (``sb3_adama-GoingTogether-v0``)."""
    return env_id.replace("/", "-")


def env_label(env_id: str) -> str:
    """A short name for figures: the paper's abbreviation for MPE (``GT``), else the id without its namespace."""
    from sb3_adama.envs.mpe import SCENARIOS

    for scenario in SCENARIOS.values():
        if scenario.gym_id == env_id:
            return scenario.short.upper()
    return env_id.split("/", 1)[-1]


def env_sort_key(env_id: str) -> tuple[int, str]:
    """Sorts the paper's MPE scenarios first, in its order (GT, CN, PP, CL), then every other env by id."""
    from sb3_adama.envs.mpe import SCENARIOS

    ids = [scenario.gym_id for scenario in SCENARIOS.values()]
    return (ids.index(env_id), "") if env_id in ids else (len(ids), env_id)


def is_mpe(env_id: str) -> bool:
    """Whether ``env_id`` is the Gymnasium id of one of the package's four MPE scenarios."""
    from sb3_adama.envs.mpe import SCENARIOS

    return any(scenario.gym_id == env_id for scenario in SCENARIOS.values())
