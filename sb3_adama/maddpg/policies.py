"""Policies for MADDPG: one deterministic actor per agent and one joint critic."""

import copy
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_adama.common.utils import is_integer
from sb3_adama.envs.layout import AgentLayout, check_action_shapes, single_agent_layout, uncovered

# Activations under which an MLP is piecewise linear in its input: its Hessian is zero almost everywhere.
PIECEWISE_LINEAR_ACTIVATIONS = (
    nn.ReLU,
    nn.LeakyReLU,
    nn.PReLU,
    nn.RReLU,
    nn.ReLU6,
    nn.Hardtanh,
    nn.Hardsigmoid,
    nn.Hardshrink,
    nn.Softshrink,
    nn.Threshold,
    nn.Identity,
)


def _split_net_arch(net_arch: list[int] | dict[str, list[int]] | None) -> tuple[list[int], list[int]]:
    """``net_arch`` as in TD3: one list for both, or ``dict(pi=[...], qf=[...])``; default (64, 64) (Table 1)."""
    if net_arch is None:
        return [64, 64], [64, 64]
    if isinstance(net_arch, dict):
        if set(net_arch) - {"pi", "qf"} or not {"pi", "qf"} <= set(net_arch):
            raise ValueError(f"net_arch as a dict needs exactly the keys 'pi' and 'qf', got {sorted(net_arch)}.")
        return _layer_sizes(net_arch["pi"], "net_arch['pi']"), _layer_sizes(net_arch["qf"], "net_arch['qf']")
    sizes = _layer_sizes(net_arch, "net_arch")
    return sizes, list(sizes)


def _layer_sizes(sizes: Any, name: str) -> list[int]:
    """Hidden layer sizes: a list of whole numbers >= 1 (empty: no hidden layer)."""
    if isinstance(sizes, (str, bytes)) or not isinstance(sizes, (list, tuple)) or not all(
        is_integer(size) and size >= 1 for size in sizes
    ):
        raise ValueError(
            f"{name} must be a list of hidden layer sizes (whole numbers >= 1), for example [256, 256], or "
            f"dict(pi=[...], qf=[...]); got {sizes!r}."
        )
    return [int(size) for size in sizes]


class Actor(nn.Module):
    """
    A deterministic actor pi_i(o_i) in [-1, 1] (tanh-bounded), reading one agent's local observation.

    :param obs_dim: size of the agent's observation
    :param action_dim: size of the agent's action
    :param net_arch: hidden layer sizes
    :param activation_fn: activation between hidden layers
    """

    def __init__(self, obs_dim: int, action_dim: int, net_arch: list[int], activation_fn: type[nn.Module]) -> None:
        super().__init__()
        self.mu = nn.Sequential(*create_mlp(obs_dim, action_dim, net_arch, activation_fn, squash_output=True))

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return self.mu(obs)

    def forward_with_inputs(self, obs: th.Tensor) -> tuple[th.Tensor, list[th.Tensor]]:
        """The action and each layer's input, kept for :meth:`jvp`."""
        inputs = []
        x = obs
        for module in self.mu:
            inputs.append(x)
            x = module(x)
        return x, inputs

    def jvp(self, inputs: list[th.Tensor], output: th.Tensor, tangents: list[th.Tensor]) -> th.Tensor:
        """
        (d pi / d theta) t per sample: the action's change along the parameter tangent ``tangents`` (one tensor per
        parameter, in ``parameters()`` order), pushed forward through the layers of a forward pass already done
        (``forward_with_inputs``), so no layer is recomputed.
        """
        tangent_of = {id(param): tangent for param, tangent in zip(self.parameters(), tangents)}
        outputs = [*inputs[1:], output]
        dx: th.Tensor | None = None  # the observation has no tangent
        with th.no_grad():
            for module, x, y in zip(self.mu, inputs, outputs):
                x, y = x.detach(), y.detach()
                if isinstance(module, nn.Linear):
                    dy = x @ tangent_of[id(module.weight)].T
                    if module.bias is not None:
                        dy = dy + tangent_of[id(module.bias)]
                    if dx is not None:
                        dy = dy + dx @ module.weight.T
                elif dx is None:
                    dy = None
                elif isinstance(module, nn.ReLU):
                    dy = dx * y.sign()  # y >= 0: its sign is ReLU's derivative (0 at 0, as autograd has it)
                elif isinstance(module, nn.Tanh):
                    dy = dx * (1 - y * y)
                elif isinstance(module, nn.Identity):
                    dy = dx
                else:
                    # Any other layer: torch's forward-mode AD, this layer only.
                    names = [name for name, _ in module.named_parameters()]
                    params = tuple(param.detach() for _, param in module.named_parameters())
                    param_tangents = tuple(tangent_of[id(param)] for _, param in module.named_parameters())
                    _, dy = th.func.jvp(
                        # Called at once, in this iteration: binding the loop's module and names is what is meant.
                        lambda inp, *ps: th.func.functional_call(module, dict(zip(names, ps)), (inp,)),  # noqa: B023
                        (x, *params),
                        (dx, *param_tangents),
                    )
                dx = dy
        return th.zeros_like(output) if dx is None else dx


# Layers applied elementwise: on zero-padded units they cannot change the real ones.
ELEMENTWISE_ACTIVATIONS = (
    nn.ReLU, nn.LeakyReLU, nn.PReLU, nn.ReLU6, nn.Hardtanh, nn.Identity, nn.Tanh, nn.Sigmoid, nn.ELU, nn.SELU,
    nn.CELU, nn.GELU, nn.SiLU, nn.Mish, nn.Softplus, nn.Hardswish, nn.Hardsigmoid, nn.Tanhshrink, nn.Softsign,
)  # fmt: skip


# Below this many multiply-adds per matrix, torch's CPU baddbmm sums in a loop of its own instead of calling BLAS
# once per matrix as nn.Linear does (aten/src/ATen/native/LinearAlgebra.cpp, bmm_out_or_baddbmm_): another
# summation order. tests/test_batched_actors.py checks the float64 actions bit for bit on both sides of it.
SMALL_PRODUCT = 400


class BatchedActors:
    """
    Every actor in one batched forward, for acting (``predict``, exploration, evaluation): one ``baddbmm`` per layer
    over weights stacked from ``actors``, instead of one small module call per actor and layer.

    ``actors`` stay the only parameters: the stacked weights are copies, never trained, refreshed from the actors at
    every call (one copy of the weights, so that every kind of write is seen: an optimizer step, ``load``,
    ``set_parameters``, and in-place writes through ``.data`` such as SB3's ``polyak_update``, which no version
    counter records), and laid out again when the actors' modules or tensors are replaced (``to(device)``, a new
    ``.data``). Nothing has to remember to refresh them. Agents whose observation or action sizes differ
    are batched too: inputs are zero-padded to the largest observation, weights to the largest layer (zero rows and
    columns), and each agent's action is sliced out. A padded unit's pre-activation is 0 and its outgoing weights are
    0, so no padding reaches a real output.

    In float64 the actions are the loop's bit for bit: a layer's batched product is one ``baddbmm`` only where torch
    computes it matrix by matrix with the BLAS call ``nn.Linear`` makes (on the CPU with one torch thread, every
    agent's layer of one shape, at least ``SMALL_PRODUCT`` multiply-adds); elsewhere (a smaller product, which torch
    sums in its own loop; padded sizes, with which BLAS picks another kernel; several threads, which split the two
    products differently; another device) each agent's product is its own ``addmm`` at its own sizes, still without
    the module calls. In lower precision every layer is one ``baddbmm``: the same terms, summed
    in another order where sizes are padded or small (float32 rounding, a few units in the last place).

    :param actors: the actors (:class:`Actor`, or any ``nn.Sequential`` of ``nn.Linear`` and elementwise activations
        under ``mu``), all with the same layer kinds in the same order
    :param obs_slices: each agent's slice of the joint observation
    :param action_slices: each agent's slice of the joint action
    """

    def __init__(
        self, actors: nn.ModuleList, obs_slices: list[tuple[int, int]], action_slices: list[tuple[int, int]]
    ) -> None:
        self.actors = actors
        self.obs_slices = [(int(a), int(b)) for a, b in obs_slices]
        self.action_slices = [(int(a), int(b)) for a, b in action_slices]
        self._key: tuple | None = None
        self._modules: tuple = ()
        self._params: list[th.Tensor] = []
        self._linears: list[nn.Linear] = []

    @staticmethod
    def supports(actors: nn.ModuleList) -> bool:
        """Whether the actors are MLPs of the same layer kinds that can be stacked."""
        kinds = []
        for actor in actors:
            layers = getattr(actor, "mu", None)
            if not isinstance(layers, nn.Sequential):
                return False
            if not all(isinstance(layer, (nn.Linear, *ELEMENTWISE_ACTIVATIONS)) for layer in layers):
                return False
            if any(isinstance(layer, nn.PReLU) and layer.num_parameters != 1 for layer in layers):
                return False
            kinds.append([type(layer) for layer in layers])
        return bool(kinds) and all(kind == kinds[0] for kind in kinds)

    def _layout_key(self) -> tuple:
        # Which modules, which parameter objects the linear layers hold (layer.weight = nn.Parameter(...)), then
        # each parameter's storage, type and shape (to() and a new .data swap the storage; the values are copied at
        # every call). Cheap: no walk over the module tree per call.
        modules = tuple(map(id, self.actors))
        if modules != self._modules:
            self._modules = modules
            self._params = list(self.actors.parameters())
            self._linears = [layer for actor in self.actors for layer in actor.mu if isinstance(layer, nn.Linear)]
        held = tuple((id(layer.weight), id(layer.bias)) for layer in self._linears)
        return modules, held, tuple((p.data_ptr(), p.dtype, p.device, p.shape) for p in self._params)

    def _refresh(self) -> None:
        """Copy the actors' current values into the stacked weights (all of them, in one call)."""
        with th.no_grad():
            th._foreach_copy_(self._targets, self._sources)

    def _build(self) -> None:
        self._modules = ()  # the key below gathers the actors' parameters afresh
        n = len(self.actors)
        layers = [list(actor.mu) for actor in self.actors]
        reference = next(self.actors.parameters())
        self._steps: list[tuple[str, Any]] = []
        self._targets: list[th.Tensor] = []  # views of the stacked weights, and the parameters they copy
        self._sources: list[th.Tensor] = []
        for k, layer in enumerate(layers[0]):
            if isinstance(layer, nn.Linear):
                linears = [agent_layers[k] for agent_layers in layers]
                in_size = max(linear.in_features for linear in linears)
                out_size = max(linear.out_features for linear in linears)
                # (agents, out, in), used transposed: each agent's matrix is then laid out as nn.Linear's weight.
                weight = reference.new_zeros((n, out_size, in_size))
                bias = reference.new_zeros((n, 1, out_size))
                for i, linear in enumerate(linears):
                    self._targets.append(weight[i, : linear.out_features, : linear.in_features])
                    self._sources.append(linear.weight)
                    if linear.bias is not None:
                        self._targets.append(bias[i, 0, : linear.out_features])
                        self._sources.append(linear.bias)
                sizes = [(linear.in_features, linear.out_features) for linear in linears]
                equal = len(set(sizes)) == 1
                self._steps.append(("linear", (bias, weight.transpose(1, 2), sizes, equal)))
            else:
                # Elementwise, and the same module kind for every agent; parametrised ones (PReLU, one weight)
                # need each agent's own copy.
                if any(True for _ in layer.parameters()):
                    self._steps.append(("per_agent", [agent_layers[k] for agent_layers in layers]))
                else:
                    self._steps.append(("shared", layer))
        obs_sizes = [stop - start for start, stop in self.obs_slices]
        action_sizes = [stop - start for start, stop in self.action_slices]
        self._in_size, self._out_size = max(obs_sizes), max(action_sizes)
        first = self.obs_slices[0][0]
        contiguous = all(start == first + i * obs_sizes[0] for i, (start, _) in enumerate(self.obs_slices))
        self._equal_obs = contiguous and len(set(obs_sizes)) == 1
        self._equal_actions = len(set(action_sizes)) == 1
        if not self._equal_obs:
            # Agent i's padded input: its observation, then zeros (index 0, masked out).
            index = th.zeros((n, self._in_size), dtype=th.long, device=reference.device)
            mask = reference.new_zeros((n, self._in_size))
            for i, (start, stop) in enumerate(self.obs_slices):
                index[i, : stop - start] = th.arange(start, stop, device=reference.device)
                mask[i, : stop - start] = 1
            self._obs_index, self._obs_mask = index, mask
        if not self._equal_actions:
            self._action_index = th.cat(
                [th.arange(i * self._out_size, i * self._out_size + size, device=reference.device)
                 for i, size in enumerate(action_sizes)]  # fmt: skip
            )
        self._key = self._layout_key()

    def __call__(self, obs: th.Tensor) -> th.Tensor:
        """The joint action for joint observations ``obs`` of shape ``(batch, obs_dim)``; no gradients."""
        if self._key != self._layout_key():
            self._build()
        self._refresh()
        n, batch = len(self.obs_slices), obs.shape[0]
        with th.no_grad():
            if self._equal_obs:
                start = self.obs_slices[0][0]
                x = obs[:, start : start + n * self._in_size].reshape(batch, n, self._in_size).transpose(0, 1)
            else:
                x = (obs[:, self._obs_index] * self._obs_mask).transpose(0, 1)
            for kind, step in self._steps:
                if kind == "linear":
                    x = self._linear(x, *step)
                elif kind == "shared":
                    x = step(x)
                else:
                    x = th.stack([layer(x[i]) for i, layer in enumerate(step)])
            joint = x.transpose(0, 1).reshape(batch, n * self._out_size)
            return joint if self._equal_actions else joint[:, self._action_index]

    @staticmethod
    def _linear(
        x: th.Tensor, bias: th.Tensor, weight: th.Tensor, sizes: list[tuple[int, int]], equal: bool
    ) -> th.Tensor:
        """One layer for every agent: ``x`` (agents, batch, in) to (agents, batch, out)."""
        in_size, out_size = weight.shape[1:]
        # With several threads torch splits the batched product otherwise than MKL splits nn.Linear's: per agent.
        exact_batched = (
            equal
            and x.device.type == "cpu"
            and th.get_num_threads() == 1
            and x.shape[1] * in_size * out_size >= SMALL_PRODUCT
        )
        if x.dtype != th.float64 or exact_batched:
            return th.baddbmm(bias, x, weight)
        out = x.new_zeros((len(sizes), x.shape[1], out_size))
        for i, (n_in, n_out) in enumerate(sizes):
            out[i, :, :n_out] = th.addmm(bias[i, 0, :n_out], x[i, :, :n_in], weight[i, :n_in, :n_out])
        return out


def critic_mlp(
    input_dim: int,
    net_arch: list[int],
    activation_fn: type[nn.Module],
    layer_norm: bool = False,
    n_outputs: int = 1,
) -> nn.Sequential:
    """
    A critic's network: SB3's ``create_mlp`` (its layers and parameter names), or, with ``layer_norm``, each hidden
    layer as Linear, LayerNorm, activation (layer normalization in the critic, as in DroQ, Hiraoka et al. 2022, and
    SBX's ``layer_norm`` option); the output layer is linear.
    """
    if not layer_norm:
        return nn.Sequential(*create_mlp(input_dim, n_outputs, net_arch, activation_fn))
    layers: list[nn.Module] = []
    size = input_dim
    for hidden in net_arch:
        layers += [nn.Linear(size, hidden), nn.LayerNorm(hidden), activation_fn()]
        size = hidden
    layers.append(nn.Linear(size, n_outputs))
    return nn.Sequential(*layers)


class JointCritic(nn.Module):
    """
    The single shared critic Q(o, a) of MADDPG (paper, Section 3.1, Figure 1).

    It reads the critic's part of the joint observation (the concatenated observations, or the global state
    when the env appends one) and the joint action.

    :param critic_obs_slice: ``(start, stop)`` of the critic's input within the joint observation
    :param action_dim: size of the joint action
    :param net_arch: hidden layer sizes
    :param activation_fn: activation between hidden layers
    :param layer_norm: normalize each hidden layer (LayerNorm before the activation)
    """

    def __init__(
        self,
        critic_obs_slice: tuple[int, int],
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module],
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        self.obs_start, self.obs_stop = (int(i) for i in critic_obs_slice)
        self.q_net = critic_mlp(self.obs_stop - self.obs_start + action_dim, net_arch, activation_fn, layer_norm)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return self.q_net(th.cat([obs[:, self.obs_start : self.obs_stop], actions], dim=1))


class CriticEnsemble(nn.Module):
    """
    Several critics trained on the same TD target (TD3's clipped double Q, Fujimoto et al. 2018, with two).

    ``critic(obs, actions)`` is the first critic's Q: the one the actors ascend, and so the one whose update AdaMa's
    critic contribution measures (the others do not enter J). :meth:`q_values` gives every critic's Q; the TD
    target takes their minimum.

    :param critics: the critics, each ``critic(obs, actions) -> (batch, 1)``
    """

    def __init__(self, critics: list[nn.Module]) -> None:
        super().__init__()
        self.critics = nn.ModuleList(critics)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return self.critics[0](obs, actions)

    def q_values(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
        return tuple(critic(obs, actions) for critic in self.critics)

    def _load_from_state_dict(self, state_dict: dict[str, Any], prefix: str, *args: Any, **kwargs: Any) -> None:
        # Models and checkpoints saved before the critics were named ``critics`` (they were ``q_nets``) still load.
        old = prefix + "q_nets."
        for key in [key for key in state_dict if key.startswith(old)]:
            state_dict[prefix + "critics." + key[len(old) :]] = state_dict.pop(key)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)


def q_values(critic: nn.Module, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, ...]:
    """Every critic's Q: one for a single critic, one per critic of a :class:`CriticEnsemble`."""
    if isinstance(critic, CriticEnsemble):
        return critic.q_values(obs, actions)
    return (critic(obs, actions),)


class MADDPGPolicy(BasePolicy):
    """
    Policy of single-critic MADDPG (Lowe et al. 2017, as used by Jiang & Lu, AAMAS 2023): one deterministic
    actor per agent, one joint critic over the joint observation and the joint action, and target copies.

    Public surface: ``actors`` / ``actors_target`` (``nn.ModuleList`` in agent order, each on the agent's
    local observation), ``critic(obs, actions)`` / ``critic_target`` (Q of shape ``(batch, 1)`` for joint
    observations and joint actions in [-1, 1]), ``forward(obs)`` (the joint action, differentiable),
    ``critic_optimizer`` and ``actors_optimizer`` (one param group per agent, so each actor has its own
    learning rate).

    :param observation_space: the joint observation space
    :param action_space: the joint action space
    :param lr_schedule: initial learning rate of the optimizers (MADDPG's controller sets the rates before
        every step)
    :param agent_layout: the agents' slices of the joint observation and action (see
        ``sb3_adama.envs.layout.make_agent_layout``); ``None`` means one agent owning everything (DDPG)
    :param net_arch: hidden layers of actors and critic, a list for both or ``dict(pi=[...], qf=[...])``;
        default (64, 64)
    :param activation_fn: activation of actors and critic (default ReLU, the paper's Table 1)
    :param optimizer_class: optimizer of actors and critic (``th.optim.SGD`` reproduces the paper)
    :param optimizer_kwargs: extra arguments of the optimizer (not ``lr``)
    :param normalize_images: kept for SB3 compatibility; observations are flat vectors here
    :param n_critics: critics trained on the TD target (2: TD3's clipped double Q); with more than one,
        ``critic`` is a :class:`CriticEnsemble`, the target is the minimum of their target Q, the critics share
        the critic's optimizer and rate l_c, and the actors ascend the first one
    :param layer_norm: layer normalization in the critic(s), each hidden layer Linear, LayerNorm, activation
        (beyond the paper; off by default; the actors are unchanged). Q is then smooth in the actions, so AdaMa's
        order 2 takes its action Hessian even with ReLU
    """

    actors: nn.ModuleList
    actors_target: nn.ModuleList
    critic: nn.Module
    critic_target: nn.Module

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        agent_layout: AgentLayout | None = None,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        n_critics: int = 1,
        layer_norm: bool = False,
    ) -> None:
        super().__init__(
            observation_space,
            action_space,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=True,
        )
        if not is_integer(n_critics) or n_critics < 1:
            raise ValueError(f"n_critics must be an integer >= 1 (2 for TD3's clipped double Q), got {n_critics!r}.")
        self.n_critics = int(n_critics)
        if not isinstance(layer_norm, (bool, np.bool_)):
            raise ValueError(
                f"layer_norm must be True or False (layer normalization in the critic), got {layer_norm!r}."
            )
        self.layer_norm = bool(layer_norm)
        if "lr" in self.optimizer_kwargs:
            raise ValueError("Do not pass `lr` in optimizer_kwargs: MADDPG's lr_controller sets every rate.")
        if self.optimizer_kwargs.get("maximize"):
            raise ValueError(
                "optimizer_kwargs maximize=True would make the critic ascend its TD loss and the actors descend "
                "their objective: MADDPG's losses are written to be minimised. Drop maximize."
            )
        if agent_layout is None:
            agent_layout = single_agent_layout(observation_space.shape[0], action_space.shape[0])
        self._check_layout(agent_layout)
        self.agent_layout = agent_layout
        self.net_arch = net_arch
        if not (isinstance(activation_fn, type) and issubclass(activation_fn, nn.Module)):
            raise ValueError(
                f"activation_fn must be a torch.nn.Module class such as torch.nn.ReLU (in an rl-zoo config: nn.ReLU), "
                f"got {activation_fn!r}."
            )
        self.activation_fn = activation_fn
        self._build(lr_schedule)

    def _check_layout(self, layout: AgentLayout) -> None:
        """The layout's slices must lie in the spaces, and make up the joint action (a layout given in policy_kwargs
        may leave observation entries unread; MADDPG refuses that of a layout it takes from the env)."""
        n_obs, n_act = self.observation_space.shape[0], self.action_space.shape[0]
        described = f"observation slices {layout['obs_slices']}, critic slice {layout['critic_obs_slice']}"
        obs_read = [*layout["obs_slices"], layout["critic_obs_slice"]]
        if max(stop for _, stop in obs_read) > n_obs:
            raise ValueError(
                f"The agent layout ({described}) reads beyond the observation of {n_obs} entries: it belongs to "
                "another env (another number of agents, or other observation sizes). Build the model on the env the "
                "layout came from, or leave agent_layout out of policy_kwargs to take the env's own."
            )
        action_slices = layout["action_slices"]
        if max(stop for _, stop in action_slices) != n_act or uncovered(action_slices, n_act):
            raise ValueError(
                f"The agent layout's action slices {action_slices} do not make up the joint action of {n_act} "
                "entries: the layout belongs to another env. Build the env with JointActionWrapper so that both agree."
            )
        if layout.get("action_shapes") is not None:
            check_action_shapes(layout["action_shapes"], action_slices)

    @property
    def n_agents(self) -> int:
        return len(self.agent_layout["agents"])

    def _build(self, lr_schedule: Schedule) -> None:
        actor_arch, critic_arch = _split_net_arch(self.net_arch)
        self.actors = nn.ModuleList(
            Actor(stop - start, a_stop - a_start, actor_arch, self.activation_fn)
            for (start, stop), (a_start, a_stop) in zip(
                self.agent_layout["obs_slices"], self.agent_layout["action_slices"]
            )
        )
        if self.n_critics == 1:
            self.critic = self.make_critic(critic_arch)
        else:
            self.critic = CriticEnsemble([self.make_critic(critic_arch) for _ in range(self.n_critics)])
        self.actors_target = copy.deepcopy(self.actors)
        self.critic_target = copy.deepcopy(self.critic)
        self.actors_target.requires_grad_(False)
        self.critic_target.requires_grad_(False)
        self.actors_target.train(False)
        self.critic_target.train(False)

        if not (isinstance(self.optimizer_class, type) and issubclass(self.optimizer_class, th.optim.Optimizer)) or (
            issubclass(self.optimizer_class, th.optim.LBFGS)
        ):
            raise ValueError(
                f"optimizer_class must be a torch optimizer that steps without a closure and takes one parameter "
                f"group per actor (th.optim.Adam, SGD, RMSprop, ...), got {self.optimizer_class!r}."
            )
        lr = lr_schedule(1)
        self.critic_optimizer = self.optimizer_class(self.critic.parameters(), lr=lr, **self.optimizer_kwargs)
        self.actors_optimizer = self.optimizer_class(
            [{"params": list(actor.parameters())} for actor in self.actors], lr=lr, **self.optimizer_kwargs
        )

    def make_critic(self, net_arch: list[int]) -> nn.Module:
        """Build the critic; algorithms with another critic (DOP's decomposed one) override this."""
        layout, n_actions = self.agent_layout, self.action_space.shape[0]
        return JointCritic(layout["critic_obs_slice"], n_actions, net_arch, self.activation_fn, self.layer_norm)

    @property
    def critic_is_piecewise_linear(self) -> bool:
        """Whether Q is piecewise linear in the actions (its action Hessian is then zero almost everywhere): with a
        piecewise-linear activation and no layer normalization, which divides by a norm of the layer."""
        return not self.layer_norm and issubclass(self.activation_fn, PIECEWISE_LINEAR_ACTIVATIONS)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                lr_schedule=self._dummy_schedule,
                agent_layout=self.agent_layout,
                net_arch=self.net_arch,
                activation_fn=self.activation_fn,
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
                n_critics=self.n_critics,
                layer_norm=self.layer_norm,
            )
        )
        return data

    @staticmethod
    def joint_action(actors: nn.ModuleList, obs: th.Tensor, obs_slices: list[tuple[int, int]]) -> th.Tensor:
        """Each actor on its own slice of the joint observation, concatenated in agent order."""
        return th.cat([actor(obs[:, start:stop]) for actor, (start, stop) in zip(actors, obs_slices)], dim=1)

    def forward(self, obs: th.Tensor, deterministic: bool = True) -> th.Tensor:
        return self.joint_action(self.actors, obs, self.agent_layout["obs_slices"])

    def act(self, obs: th.Tensor) -> th.Tensor:
        """
        The joint action for acting, without gradients: every actor in one batched forward
        (:class:`BatchedActors`) where the actors allow it, else :meth:`forward`.
        """
        batched = self.__dict__.get("_batched_actors")
        if batched is None or (batched is not False and batched.actors is not self.actors):
            batched = False
            if BatchedActors.supports(self.actors):
                layout = self.agent_layout
                batched = BatchedActors(self.actors, layout["obs_slices"], layout["action_slices"])
            # Not an attribute nn.Module tracks: the stacked weights are no parameters and are not saved.
            self.__dict__["_batched_actors"] = batched
        if batched is False:
            with th.no_grad():
                return self(obs)
        return batched(obs)

    def forward_with_inputs(self, obs: th.Tensor) -> tuple[th.Tensor, list[tuple[th.Tensor, list[th.Tensor]]]]:
        """The joint action, and for each actor its action and layer inputs (for ``Actor.jvp``)."""
        caches = [
            actor.forward_with_inputs(obs[:, start:stop])
            for actor, (start, stop) in zip(self.actors, self.agent_layout["obs_slices"])
        ]
        return th.cat([action for action, _ in caches], dim=1), caches

    def target_action(self, obs: th.Tensor) -> th.Tensor:
        return self.joint_action(self.actors_target, obs, self.agent_layout["obs_slices"])

    def obs_to_tensor(self, observation: Any) -> tuple[th.Tensor, bool]:
        # The one way in from numpy (predict, and MADDPG's exploration): an env's float64 (or integer) observations
        # are read as float32, as SB3 reads a Box (a no-op for float32).
        obs, vectorized = super().obs_to_tensor(observation)
        return obs.float(), vectorized  # type: ignore[union-attr]

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        # Exploration noise is added by MADDPG while collecting; the policy itself is deterministic.
        return self.act(observation)  # type: ignore[arg-type]

    def set_training_mode(self, mode: bool) -> None:
        self.actors.train(mode)
        self.critic.train(mode)
        self.training = mode


MlpPolicy = MADDPGPolicy
