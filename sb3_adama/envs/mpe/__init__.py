"""The four MPE scenarios of AdaMa (Jiang & Lu, AAMAS 2023, Section 4.1), after PettingZoo's module convention.

``going_together_v0``, ``cooperative_navigation_v0``, ``predator_prey_v0`` and ``clustering_v0`` each provide
``parallel_env(**kwargs)`` (a PettingZoo ``ParallelEnv``) and ``env(**kwargs)`` (its AEC version);
:func:`make_vec_env` steps many copies of one as an SB3 ``VecEnv``; :func:`register_mpe_envs` registers them
as joint-action Gymnasium ids. All faces run the same batched simulator (:mod:`sb3_adama.envs.mpe.core`).
"""

from sb3_adama.envs.mpe import clustering_v0, cooperative_navigation_v0, going_together_v0, predator_prey_v0
from sb3_adama.envs.mpe.core import BatchedWorld
from sb3_adama.envs.mpe.parallel import MPEParallelEnv
from sb3_adama.envs.mpe.registration import SCENARIOS, register_mpe_envs, scenario_name
from sb3_adama.envs.mpe.vec_env import MPEVecEnv, make_vec_env

__all__ = [
    "SCENARIOS",
    "BatchedWorld",
    "MPEParallelEnv",
    "MPEVecEnv",
    "clustering_v0",
    "cooperative_navigation_v0",
    "going_together_v0",
    "make_vec_env",
    "predator_prey_v0",
    "register_mpe_envs",
    "scenario_name",
]
