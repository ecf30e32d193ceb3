from sb3_adama.maddpg.maddpg import MADDPG
from sb3_adama.maddpg.policies import MADDPGPolicy, MlpPolicy

__all__ = ["MADDPG", "MADDPGPolicy", "MlpPolicy"]
