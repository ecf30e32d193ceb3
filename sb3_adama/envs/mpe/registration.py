"""Names of the four MPE scenarios, and their Gymnasium registration as joint-action envs."""

from __future__ import annotations

from types import ModuleType
from typing import Any

import gymnasium as gym

from sb3_adama.envs.mpe import clustering_v0, cooperative_navigation_v0, going_together_v0, predator_prey_v0
from sb3_adama.envs.mpe.core import BatchedWorld
from sb3_adama.envs.mpe.parallel import MPEParallelEnv

# name -> (PettingZoo module, batched world, Gymnasium id, the paper's abbreviation)
SCENARIOS: dict[str, tuple[ModuleType, type[BatchedWorld], str, str]] = {
    "going_together": (going_together_v0, going_together_v0.GoingTogetherWorld, "sb3_adama/GoingTogether-v0", "gt"),
    "cooperative_navigation": (
        cooperative_navigation_v0,
        cooperative_navigation_v0.CooperativeNavigationWorld,
        "sb3_adama/CooperativeNavigation-v0",
        "cn",
    ),
    "predator_prey": (predator_prey_v0, predator_prey_v0.PredatorPreyWorld, "sb3_adama/PredatorPrey-v0", "pp"),
    "clustering": (clustering_v0, clustering_v0.ClusteringWorld, "sb3_adama/Clustering-v0", "cl"),
}

_ALIASES: dict[str, str] = {}
for _name, (_module, _world, _env_id, _short) in SCENARIOS.items():
    for _alias in (_name, f"{_name}_v0", _env_id, _env_id.split("/", 1)[1], _short):
        _ALIASES[_alias.lower()] = _name


def scenario_name(name: str) -> str:
    """
    :param name: a scenario's module name (``"going_together"`` or ``"going_together_v0"``), its Gymnasium id
        (``"sb3_adama/GoingTogether-v0"``, with or without the namespace) or the paper's abbreviation (``"gt"``)
    :return: the canonical name, a key of :data:`SCENARIOS`
    """
    try:
        return _ALIASES[str(name).lower()]
    except KeyError:
        raise ValueError(
            f"Unknown MPE scenario {name!r}; use one of {sorted(SCENARIOS)} (or their Gymnasium ids "
            f"{[entry[2] for entry in SCENARIOS.values()]}, or {[entry[3] for entry in SCENARIOS.values()]})."
        ) from None


def _make_joint_env(module: ModuleType, kwargs: dict[str, Any]) -> gym.Env:
    # Imported here: the wrapper module may import this package, and is not needed to simulate.
    from sb3_adama.envs.wrappers import JointActionWrapper

    wrapper_kwargs = {key: kwargs.pop(key) for key in ("append_state", "reward") if key in kwargs}
    return JointActionWrapper(module.parallel_env(**kwargs), **wrapper_kwargs)


def make_going_together(**kwargs: Any) -> gym.Env:
    """
    ``JointActionWrapper(going_together_v0.parallel_env(**kwargs))``.

    :param kwargs: the scenario's arguments and ``render_mode``; ``append_state`` and ``reward`` go to the wrapper
    """
    return _make_joint_env(going_together_v0, kwargs)


def make_cooperative_navigation(**kwargs: Any) -> gym.Env:
    """
    ``JointActionWrapper(cooperative_navigation_v0.parallel_env(**kwargs))``.

    :param kwargs: the scenario's arguments and ``render_mode``; ``append_state`` and ``reward`` go to the wrapper
    """
    return _make_joint_env(cooperative_navigation_v0, kwargs)


def make_predator_prey(**kwargs: Any) -> gym.Env:
    """
    ``JointActionWrapper(predator_prey_v0.parallel_env(**kwargs))``.

    :param kwargs: the scenario's arguments and ``render_mode``; ``append_state`` and ``reward`` go to the wrapper
    """
    return _make_joint_env(predator_prey_v0, kwargs)


def make_clustering(**kwargs: Any) -> gym.Env:
    """
    ``JointActionWrapper(clustering_v0.parallel_env(**kwargs))``.

    :param kwargs: the scenario's arguments and ``render_mode``; ``append_state`` and ``reward`` go to the wrapper
    """
    return _make_joint_env(clustering_v0, kwargs)


# gym.make reads an entry point's metadata to validate (and adapt, e.g. "rgb_array_list") the render mode.
for _maker in (make_going_together, make_cooperative_navigation, make_predator_prey, make_clustering):
    _maker.metadata = {"render_modes": MPEParallelEnv.metadata["render_modes"]}  # type: ignore[attr-defined]


def register_mpe_envs() -> None:
    """
    Register the four scenarios as Gymnasium ids ``sb3_adama/GoingTogether-v0``,
    ``sb3_adama/CooperativeNavigation-v0``, ``sb3_adama/PredatorPrey-v0`` and ``sb3_adama/Clustering-v0``.
    Each makes ``JointActionWrapper(<scenario>.parallel_env(**kwargs))``: scenario arguments (and ``render_mode``)
    go to the scenario, ``append_state`` and ``reward`` to the wrapper. The scenarios truncate themselves at their
    horizon, so no ``TimeLimit`` is added. Calling it again does nothing.
    """
    for name in SCENARIOS:
        env_id = SCENARIOS[name][2]
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"{__name__}:make_{name}")
