"""sb3-adama: AdaMa adaptive learning rates for cooperative multi-agent RL on Stable-Baselines3."""

from sb3_adama.common.callbacks import LearningRateLogger
from sb3_adama.common.lr_controllers import AdaMa, FixedLR, LRController
from sb3_adama.dop import DOP
from sb3_adama.envs import JointActionWrapper
from sb3_adama.envs.mamujoco import register_mamujoco_envs
from sb3_adama.envs.mpe import register_mpe_envs
from sb3_adama.maddpg import MADDPG
from sb3_adama.version import __version__

register_mpe_envs()
register_mamujoco_envs()

__all__ = [
    "DOP",
    "MADDPG",
    "AdaMa",
    "FixedLR",
    "JointActionWrapper",
    "LRController",
    "LearningRateLogger",
    "__version__",
]
