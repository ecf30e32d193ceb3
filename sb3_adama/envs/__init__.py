"""Environments: the PettingZoo-to-Gymnasium joint-action adapter and the package's own scenarios."""

from sb3_adama.envs.layout import AgentLayout, make_agent_layout
from sb3_adama.envs.mpe import make_vec_env
from sb3_adama.envs.wrappers import JointActionWrapper

__all__ = ["AgentLayout", "JointActionWrapper", "make_agent_layout", "make_vec_env"]
