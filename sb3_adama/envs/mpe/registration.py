"""Names of the four MPE scenarios, and their registration: Gymnasium ids (joint action) and PettingZoo ids."""

from __future__ import annotations

from types import ModuleType
from typing import Any, NamedTuple

import gymnasium as gym

from sb3_adama.envs.mpe import clustering_v0, cooperative_navigation_v0, going_together_v0, predator_prey_v0
from sb3_adama.envs.mpe.core import BatchedWorld
from sb3_adama.envs.mpe.parallel import MPEParallelEnv


class Scenario(NamedTuple):
    """One of the paper's MPE scenarios and its names."""

    # The PettingZoo-style module (parallel_env, env).
    module: ModuleType
    # The batched simulator.
    world: type[BatchedWorld]
    # The joint-action Gymnasium id.
    gym_id: str
    # The paper's abbreviation.
    short: str
    # The canonical name (a key of SCENARIOS).
    name: str

    @property
    def pettingzoo_id(self) -> str:
        """The PettingZoo registry id (PettingZoo 1.28 and newer): ``sb3_adama/going_together-v0``."""
        return f"sb3_adama/{self.name}-v0"


SCENARIOS: dict[str, Scenario] = {
    scenario.name: scenario
    for scenario in (
        Scenario(going_together_v0, going_together_v0.GoingTogetherWorld, "sb3_adama/GoingTogether-v0", "gt",
                 "going_together"),
        Scenario(cooperative_navigation_v0, cooperative_navigation_v0.CooperativeNavigationWorld,
                 "sb3_adama/CooperativeNavigation-v0", "cn", "cooperative_navigation"),
        Scenario(predator_prey_v0, predator_prey_v0.PredatorPreyWorld, "sb3_adama/PredatorPrey-v0", "pp",
                 "predator_prey"),
        Scenario(clustering_v0, clustering_v0.ClusteringWorld, "sb3_adama/Clustering-v0", "cl", "clustering"),
    )
}  # fmt: skip

_ALIASES: dict[str, str] = {}
for _scenario in SCENARIOS.values():
    for _alias in (_scenario.name, f"{_scenario.name}_v0", _scenario.gym_id, _scenario.gym_id.split("/", 1)[1],
                   _scenario.short, _scenario.pettingzoo_id):  # fmt: skip
        _ALIASES[_alias.lower()] = _scenario.name


def scenario_name(name: str) -> str:
    """
    :param name: a scenario's module name (``"going_together"`` or ``"going_together_v0"``), its Gymnasium id
        (``"sb3_adama/GoingTogether-v0"``, with or without the namespace), its PettingZoo id
        (``"sb3_adama/going_together-v0"``) or the paper's abbreviation (``"gt"``)
    :return: the canonical name, a key of :data:`SCENARIOS`
    """
    try:
        return _ALIASES[str(name).lower()]
    except KeyError:
        raise ValueError(
            f"Unknown MPE scenario {name!r}; use one of {sorted(SCENARIOS)} (or their Gymnasium ids "
            f"{[scenario.gym_id for scenario in SCENARIOS.values()]}, or "
            f"{[scenario.short for scenario in SCENARIOS.values()]})."
        ) from None


class JointEnvMaker:
    """
    The Gymnasium entry point of one scenario: ``JointActionWrapper(<scenario>.parallel_env(**kwargs))``, with
    ``append_state`` and ``reward`` going to the wrapper and the other arguments (and ``render_mode``) to the scenario.
    """

    # gym.make reads an entry point's metadata to validate (and adapt, e.g. "rgb_array_list") the render mode.
    metadata = {"render_modes": MPEParallelEnv.metadata["render_modes"]}

    def __init__(self, name: str) -> None:
        self.name = name

    def __call__(self, **kwargs: Any) -> gym.Env:
        # Imported here: the wrapper module may import this package, and is not needed to simulate.
        from sb3_adama.envs.wrappers import JointActionWrapper

        wrapper_kwargs = {key: kwargs.pop(key) for key in ("append_state", "reward") if key in kwargs}
        return JointActionWrapper(SCENARIOS[self.name].module.parallel_env(**kwargs), **wrapper_kwargs)


# The Gymnasium entry points, by name (``sb3_adama.envs.mpe.registration:make_going_together``): one maker each.
make_going_together = JointEnvMaker("going_together")
make_cooperative_navigation = JointEnvMaker("cooperative_navigation")
make_predator_prey = JointEnvMaker("predator_prey")
make_clustering = JointEnvMaker("clustering")


def register_mpe_envs() -> None:
    """
    Register the four scenarios as Gymnasium ids ``sb3_adama/GoingTogether-v0``,
    ``sb3_adama/CooperativeNavigation-v0``, ``sb3_adama/PredatorPrey-v0`` and ``sb3_adama/Clustering-v0``
    (see :class:`JointEnvMaker`), and, where the installed PettingZoo has a registry (1.28 and newer), as PettingZoo
    ids ``sb3_adama/going_together-v0`` etc. (``pettingzoo.make("parallel", "sb3_adama/going_together-v0")``). The
    scenarios truncate themselves at their horizon, so no ``TimeLimit`` is added. Calling it again does nothing.
    """
    import pettingzoo

    register = getattr(pettingzoo, "register", None)
    registries = {kind: getattr(pettingzoo, f"{kind}_registry", {}) for kind in ("parallel", "aec")}
    for scenario in SCENARIOS.values():
        if scenario.gym_id not in gym.registry:
            gym.register(id=scenario.gym_id, entry_point=f"{__name__}:make_{scenario.name}")
        if register is None:
            continue
        for env_type, creator in (("parallel", scenario.module.parallel_env), ("aec", scenario.module.env)):
            if scenario.pettingzoo_id not in registries[env_type]:
                register(env_type, scenario.pettingzoo_id, creator)
