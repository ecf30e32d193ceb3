from sb3_adama.dop.dop import DOP
from sb3_adama.dop.policies import DecomposedCritic, DOPPolicy, MlpPolicy

__all__ = ["DOP", "DOPPolicy", "DecomposedCritic", "MlpPolicy"]
