"""Policies for deterministic DOP: MADDPG's actors and the decomposed critic sum_i k_i(s) Q_i(o_i, a_i) + b(s)."""

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

from sb3_adama.common.utils import is_integer
from sb3_adama.envs.layout import AgentLayout
from sb3_adama.maddpg.policies import MADDPGPolicy, critic_mlp


class DecomposedCritic(nn.Module):
    """
    DOP's linearly decomposed critic (Wang et al., "DOP: Off-Policy Multi-Agent Decomposed Policy Gradients",
    ICLR 2021):

        Q_tot(s, a) = sum_i k_i(s) Q_i(o_i, a_i) + b(s),   k_i(s) = |w_i(s)| >= 0            (D1)

    with one utility network Q_i per agent on its local observation o_i and its own action a_i, and two mixing
    networks on the critic's observation s (the global state when the env appends one, else the concatenated
    observations): w(s) with one output per agent, made non-negative by the absolute value as in DOP, and the bias
    b(s). Since dQ_tot/dQ_i = k_i(s) >= 0, Q_tot never decreases when one Q_i increases (the monotonic mixing that
    lets each agent improve Q_tot by improving its own Q_i).

    k and b do not depend on the actions, so Q_tot is piecewise linear in the actions exactly when every Q_i is,
    that is when ``activation_fn`` is and no layer is normalized (MADDPG's ``critic_is_piecewise_linear`` applies
    unchanged).

    :param agent_layout: the agents' slices of the joint observation and action, and the critic's slice
    :param net_arch: hidden layers of each Q_i
    :param mixer_net_arch: hidden layers of w(s) and of b(s)
    :param activation_fn: activation of the Q_i and of the mixing networks
    :param layer_norm: normalize each hidden layer of the Q_i and of the mixing networks (LayerNorm before the
        activation)
    """

    def __init__(
        self,
        agent_layout: AgentLayout,
        net_arch: list[int],
        mixer_net_arch: list[int],
        activation_fn: type[nn.Module],
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        self.obs_slices = [(int(start), int(stop)) for start, stop in agent_layout["obs_slices"]]
        self.action_slices = [(int(start), int(stop)) for start, stop in agent_layout["action_slices"]]
        self.state_start, self.state_stop = (int(i) for i in agent_layout["critic_obs_slice"])
        n_agents = len(self.obs_slices)
        state_dim = self.state_stop - self.state_start
        self.q_nets = nn.ModuleList(
            critic_mlp(o_stop - o_start + a_stop - a_start, net_arch, activation_fn, layer_norm)
            for (o_start, o_stop), (a_start, a_stop) in zip(self.obs_slices, self.action_slices)
        )
        self.weight_net = critic_mlp(state_dim, mixer_net_arch, activation_fn, layer_norm, n_outputs=n_agents)
        self.bias_net = critic_mlp(state_dim, mixer_net_arch, activation_fn, layer_norm)

    def agent_values(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """The utilities Q_i(o_i, a_i), shape ``(batch, n_agents)``."""
        return th.cat(
            [
                q_net(th.cat([obs[:, o_start:o_stop], actions[:, a_start:a_stop]], dim=1))
                for q_net, (o_start, o_stop), (a_start, a_stop) in zip(self.q_nets, self.obs_slices, self.action_slices)
            ],
            dim=1,
        )

    def weights(self, obs: th.Tensor) -> th.Tensor:
        """The mixing weights k_i(s) = |w_i(s)| >= 0 of (D1), shape ``(batch, n_agents)``."""
        return self.weight_net(obs[:, self.state_start : self.state_stop]).abs()

    def bias(self, obs: th.Tensor) -> th.Tensor:
        """The state-conditioned bias b(s) of (D1), shape ``(batch, 1)``."""
        return self.bias_net(obs[:, self.state_start : self.state_stop])

    def mix(self, obs: th.Tensor, agent_values: th.Tensor) -> th.Tensor:
        """Q_tot of (D1) for given utilities ``(batch, n_agents)``: ``(batch, 1)``."""
        return (self.weights(obs) * agent_values).sum(dim=1, keepdim=True) + self.bias(obs)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return self.mix(obs, self.agent_values(obs, actions))


class DOPPolicy(MADDPGPolicy):
    """
    Policy of deterministic DOP (Wang et al., ICLR 2021, as used by Jiang & Lu, AAMAS 2023, Section 4.5): MADDPG's
    deterministic actors, one per agent on its local observation, and the decomposed critic
    :class:`DecomposedCritic` in place of MADDPG's joint one. ``critic(obs, actions)`` returns Q_tot, shape
    ``(batch, 1)``, so everything that reads the critic (the TD loss, the actors' objective, AdaMa's
    contributions) is MADDPG's.

    :param observation_space: the joint observation space
    :param action_space: the joint action space
    :param lr_schedule: initial learning rate of the optimizers (the controller sets the rates before every step)
    :param agent_layout: the agents' slices of the joint observation and action (``None``: one agent)
    :param net_arch: hidden layers of the actors and of each utility Q_i, a list for both or ``dict(pi=[...],
        qf=[...])``; default (64, 64)
    :param mixer_net_arch: hidden layers of the mixing networks w(s) and b(s); default (64,)
    :param activation_fn: activation of all networks (default ReLU)
    :param optimizer_class: optimizer of actors and critic (``th.optim.SGD`` reproduces the paper)
    :param optimizer_kwargs: extra arguments of the optimizer (not ``lr``)
    :param normalize_images: kept for SB3 compatibility; observations are flat vectors here
    :param n_critics: decomposed critics trained on the TD target (see :class:`MADDPGPolicy`)
    :param layer_norm: layer normalization in the utilities and the mixing networks (see :class:`MADDPGPolicy`)
    """

    critic: DecomposedCritic
    critic_target: DecomposedCritic

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        agent_layout: AgentLayout | None = None,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        mixer_net_arch: list[int] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        n_critics: int = 1,
        layer_norm: bool = False,
    ) -> None:
        if mixer_net_arch is not None and (
            not isinstance(mixer_net_arch, (list, tuple))
            or not all(is_integer(size) and size > 0 for size in mixer_net_arch)
        ):
            raise ValueError(
                f"mixer_net_arch must be a list of positive layer sizes (like [64]), got {mixer_net_arch!r}."
            )
        # Set before MADDPGPolicy.__init__, which builds the critic through make_critic.
        self.mixer_net_arch = None if mixer_net_arch is None else list(mixer_net_arch)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            agent_layout=agent_layout,
            net_arch=net_arch,
            activation_fn=activation_fn,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=normalize_images,
            n_critics=n_critics,
            layer_norm=layer_norm,
        )

    def make_critic(self, net_arch: list[int]) -> nn.Module:
        mixer_net_arch = [64] if self.mixer_net_arch is None else self.mixer_net_arch
        return DecomposedCritic(self.agent_layout, net_arch, mixer_net_arch, self.activation_fn, self.layer_norm)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["mixer_net_arch"] = self.mixer_net_arch
        return data


MlpPolicy = DOPPolicy
