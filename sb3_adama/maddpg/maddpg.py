"""Single-critic MADDPG with learning rates from a pluggable controller (AdaMa)."""

import io
import math
import pathlib
import warnings
from collections.abc import Iterable, Sequence
from typing import Any, ClassVar, NamedTuple, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common import utils as sb3_utils
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, RolloutReturn, TrainFreq, TrainFrequencyUnit
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import VecEnv, VecTransposeImage
from torch.nn import functional as F

from sb3_adama.common.callbacks import controller_values, excluded_formats
from sb3_adama.common.lr_controllers import (
    LRController,
    check_order_and_direction,
    make_lr_controller,
    settings_by_alias,
    settings_for,
)
from sb3_adama.common.optim_directions import check_supported, update_direction, update_directions
from sb3_adama.common.utils import is_integer, is_plain_sgd
from sb3_adama.envs.layout import layout_difference, single_agent_layout, unread_entries
from sb3_adama.envs.registry import as_gymnasium_env
from sb3_adama.envs.wrappers import BOUNDED_ACTIONS_ADVICE, UNBOUNDED_ACTIONS, bounds_are_finite
from sb3_adama.maddpg.policies import MADDPGPolicy, MlpPolicy, q_values

SelfMADDPG = TypeVar("SelfMADDPG", bound="MADDPG")

# Version of the extra state MADDPG saves beside SB3's (random generators, exploration position).
_SAVE_FORMAT_VERSION = 1
DEFAULT_LEARNING_RATE = 2e-2  # MADDPG's budget l for its default controller, AdaMa on Adam


class ActorObjective(NamedTuple):
    """J = mean Q(o, pi(o)) at one minibatch, with what its gradients and the contributions are taken from."""

    # J, differentiable in the actions (and the critic).
    value: th.Tensor
    # pi(o), differentiable in the actors' parameters.
    actions_pi: th.Tensor
    # pi(o) detached, the leaf J was differentiated at.
    actions: th.Tensor
    # dJ/da (with its graph for order 2's Hessian-vector product).
    dj_da: th.Tensor
    # dJ/dphi, empty unless the controller needs the critic contribution.
    dj_dphi: list[th.Tensor]
    # Each actor's action and layer inputs (for Actor.jvp), or None when no contribution needs them.
    actor_caches: list[tuple[th.Tensor, list[th.Tensor]]] | None


class ActorStep(NamedTuple):
    """The actors' side of one update: J, the descent gradients -g_i, and the contributions (None if not needed)."""

    objective: th.Tensor
    descent_grads: list[list[th.Tensor]]
    critic_contribution: float | None
    actor_contributions: np.ndarray | None


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _count(value: Any, name: str, minimum: int | None, what: str) -> int:
    """An int count (a whole float such as YAML's or ``literal_eval``'s ``1e4`` becomes one), at least ``minimum``."""
    if _is_number(value) and np.isfinite(value) and float(value).is_integer():
        if minimum is None or value >= minimum:
            return int(value)
    bound = "" if minimum is None else f" >= {minimum}"
    raise ValueError(f"{name} must be a whole number{bound} ({what}), got {value!r}.")


def _check_rates(tau: Any, gamma: Any) -> None:
    """SB3 takes these unchecked and fails (or trains on NaN) much later; refuse them at construction instead."""
    if not _is_number(gamma) or not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be a number in [0, 1] (the discount), got {gamma!r}.")
    if not _is_number(tau) or not 0.0 <= tau <= 1.0:
        raise ValueError(f"tau must be a number in [0, 1] (the Polyak step of the targets; 1: copies), got {tau!r}.")


class _WithinRollout:
    """
    A callback as SB3's ``collect_rollouts`` sees it for one vector step of a longer rollout: ``update_locals`` and
    ``on_step`` reach the user's callbacks at every step, ``on_rollout_start`` / ``on_rollout_end`` only once per
    rollout (MADDPG calls those itself).
    """

    def __init__(self, callback: BaseCallback) -> None:
        self._callback = callback

    def on_rollout_start(self) -> None:
        pass

    def on_rollout_end(self) -> None:
        pass

    def update_locals(self, locals_: dict[str, Any]) -> None:
        self._callback.update_locals(locals_)

    def on_step(self) -> bool:
        return self._callback.on_step()


def _check_spaces(observation_space: spaces.Space, action_space: spaces.Space) -> None:
    """
    The networks read one flat observation (of any numeric dtype, read as float32, as SB3 reads a Box) and act in
    one flat, bounded float box. JointActionWrapper makes both of a PettingZoo env's; a plain Gymnasium env (one
    agent) or a VecEnv must have them: said here, where SB3 would fail later in a matrix product or an assertion.
    """
    if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
        raise ValueError(
            f"MADDPG and DOP read one flat Box observation; the env's is {observation_space}. Wrap a Gymnasium env "
            "in gymnasium.wrappers.FlattenObservation (it flattens Box, Dict and Tuple spaces) before vectorizing "
            "it. For a PettingZoo env JointActionWrapper flattens each agent's observation: apply observation "
            "wrappers (frame stacking, resizing) to the parallel env, inside JointActionWrapper."
        )
    if not isinstance(action_space, spaces.Box):
        raise ValueError(
            f"MADDPG and DOP act in continuous Box actions; the env's action space is {action_space}. Use the env's "
            "continuous variant where it has one, or train discrete actions with an algorithm made for them (DQN)."
        )
    if len(action_space.shape) != 1 or action_space.shape[0] == 0:
        raise ValueError(
            f"MADDPG and DOP act in one flat Box action of at least one entry; the env's is {action_space}. Reshape "
            "it in a gymnasium.ActionWrapper whose action_space is Box(low.reshape(-1), high.reshape(-1)) and whose "
            "action() reshapes back."
        )
    if not np.issubdtype(action_space.dtype, np.floating):
        raise ValueError(
            f"The env's action space {action_space} is of dtype {action_space.dtype}; MADDPG and DOP act with "
            "continuous values. Declare a float Box, and round in the env."
        )
    if not bounds_are_finite(action_space):
        raise ValueError(f"The env's action space {action_space} has {UNBOUNDED_ACTIONS}; {BOUNDED_ACTIONS_ADVICE}")


def _check_policy_kwargs(policy_class: type, policy_kwargs: dict[str, Any], algorithm: str) -> None:
    """A ``ValueError`` naming the keys of ``policy_kwargs`` that ``policy_class`` does not take (a typo, say)."""
    import difflib
    import inspect

    parameters = inspect.signature(policy_class.__init__).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return  # a policy of one's own that takes anything
    known = set(parameters) - {"self", "observation_space", "action_space", "lr_schedule"}
    unknown = sorted(set(policy_kwargs) - known)
    if not unknown:
        return
    hints = []
    for key in unknown:
        if key == "mixer_net_arch":
            hints.append(f"{key} (DOP's mixing networks: use DOP)")
        else:
            close = difflib.get_close_matches(key, known, 1)
            hints.append(f"{key} (did you mean {close[0]}?)" if close else key)
    raise ValueError(
        f"policy_kwargs {', '.join(hints)}: not an argument of {algorithm}'s policy {policy_class.__name__}, "
        f"which takes {sorted(known)}."
    )


def _mismatch(model: Any, env: GymEnv, given_to: str = "set_env") -> str:
    """
    Why ``env``'s joint spaces are not ``model``'s (a model, or the data a saved one was loaded from): their sizes,
    or (the sizes alike) the bounds of the boxes.
    """
    for name in ("observation_space", "action_space"):
        ours = model[name] if isinstance(model, dict) else getattr(model, name)  # a model, or its saved data
        theirs = getattr(env, name)
        if getattr(ours, "shape", None) == getattr(theirs, "shape", None) and ours != theirs:
            what = "observation" if name == "observation_space" else "action"
            return (
                f"the env given to {given_to} has the model's {what} sizes but other bounds: every agent's {what} "
                "box must have the bounds it had in training (the actors' outputs are scaled to them). Give the env "
                "the same spaces, or train a model on this one."
            )
    return (
        f"the env given to {given_to} is not laid out as the model's was (its agents' observation or action sizes "
        "differ). Give it the env the model was trained on, or one with the same agents."
    )


def _saved_data(path: Any) -> dict[str, Any] | None:
    """
    The model data SB3's save wrote into the zip file at ``path`` (its ``data`` entry, read as JSON; ``{}`` for a
    zip file without readable model data), or None when ``path`` is a stream or no zip file (SB3 says so itself).
    """
    import json
    import zipfile

    if not isinstance(path, (str, pathlib.Path)):
        return None
    path = pathlib.Path(path)
    if not path.is_file() and path.with_suffix(".zip").is_file():
        path = path.with_suffix(".zip")  # SB3 adds .zip to a name without it
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data")) if "data" in archive.namelist() else {}
    except (OSError, zipfile.BadZipFile):
        return None
    except ValueError:
        return {}
    return data if isinstance(data, dict) else {}


def _policy_module(data: dict[str, Any]) -> str | None:
    policy = data.get("policy_class")
    module = policy.get("__module__") if isinstance(policy, dict) else None
    return module if isinstance(module, str) else None


def _saved_algorithm(data: dict[str, Any] | None) -> str | None:
    """
    ``"DOP"`` or ``"MADDPG"`` when the saved ``data`` are of a model with the package's policy of that algorithm
    (read from the module of its saved policy class), else None (a policy of one's own, a stream, no such file).
    """
    module = _policy_module(data) if data else None
    if module is None:
        return None
    return "DOP" if module.startswith("sb3_adama.dop") else "MADDPG" if module.startswith("sb3_adama.maddpg") else None


def _not_a_model_for(cls_name: str, path: Any, data: dict[str, Any] | None) -> str | None:
    """
    Why the file at ``path``, whose saved ``data`` these are, cannot be a model ``cls_name.load`` loads, or None
    when it may be one. Said here, where SB3 would fail with a KeyError about spaces, or with a TypeError from
    inside another algorithm's policy.
    """
    if data is None:
        return None
    if "observation_space" not in data or "policy_class" not in data:
        return (
            f"{path} is a zip file but not a saved model (no model data in it, as SB3's save writes): give a file "
            f"written by {cls_name}.save."
        )
    module = _policy_module(data)
    if module is not None and module.split(".")[0] in ("stable_baselines3", "sb3_contrib"):
        library, part = (module.split(".") + [""])[:2]
        if part in ("", "common"):  # PPO, A2C, ...: their policies are in common/
            return (
                f"{path} holds a model of another {library} algorithm (its policy from {module}), not one of "
                "sb3_adama's: load it with that algorithm's load."
            )
        return (
            f"{path} holds a model of {library}'s {part.upper()} (its policy from {module}), not one of "
            f"sb3_adama's: load it with that algorithm's load, e.g. {library}.{part.upper()}.load."
        )
    return None


def _unwrapped_constant(learning_rate: Any) -> Any:
    """The number in SB3's ``ConstantSchedule`` (SB3 2.6 and newer), in which rl-zoo wraps a config's number."""
    constant = getattr(sb3_utils, "ConstantSchedule", None)
    return learning_rate.val if constant is not None and isinstance(learning_rate, constant) else learning_rate


def _group_dots(xs: Sequence[Sequence[th.Tensor]], ys: Sequence[Sequence[th.Tensor]]) -> np.ndarray:
    """<x_k, y_k> for each pair of parameter lists, with one synchronisation for all of them."""
    dots = [
        th.dot(th.cat([x.reshape(-1) for x in xs_k]), th.cat([y.reshape(-1) for y in ys_k]))
        for xs_k, ys_k in zip(xs, ys)
    ]
    return th.stack(dots).cpu().numpy().astype(np.float64)


# SB3's policy arguments for a features extractor, which MADDPG's per-agent networks do not have.
_FEATURES_EXTRACTOR_KWARGS = {"features_extractor_class", "features_extractor_kwargs", "share_features_extractor"}


class MADDPG(OffPolicyAlgorithm):
    """
    Single-critic MADDPG whose learning rates come from a controller, by default AdaMa.

    Paper: Jiechuan Jiang and Zongqing Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement
    Learning", AAMAS 2023 (MADDPG: Lowe et al., NeurIPS 2017). One deterministic actor per agent and one
    joint critic Q(o, a) shared by the team (Section 3.1); every gradient of a step is taken at the same
    pre-update parameters (a simultaneous update, Algorithm 1), and the critic's rate l_c and the actors'
    rates l_a come from ``lr_controller`` before each parameter step (Section 3.2-3.4).

    The env is a joint-action view of a cooperative multi-agent env (``sb3_adama.envs.JointActionWrapper``
    or a vector env with the same layout); a plain single-agent Box env trains as one agent (DDPG).

    :param policy: the policy model to use (``"MlpPolicy"``)
    :param env: the environment to learn from: a Gymnasium env or vector env, a PettingZoo ``ParallelEnv`` (wrapped
        in ``JointActionWrapper``), or a name the package's tools take (a Gymnasium id, ``"gt"``, a PettingZoo
        registry id such as ``"mpe/simple_spread-v4"``, a module path such as ``"mpe2.simple_spread_v4"``)
    :param learning_rate: the learning-rate budget l = l_c + ||l_a|| given to the controller when
        ``lr_controller`` is a name and ``lr_controller_kwargs`` does not set it (``"fixed"``: l_c = ||l_a|| = l / 2)
    :param lr_controller: the learning-rate controller: an ``LRController`` instance or one of the names
        ``"adama"``, ``"fixed"``, ``"adaptive_direction"``, ``"adaptive_magnitude"``
    :param lr_controller_kwargs: keyword arguments of the named controller
    :param buffer_size: size of the replay buffer
    :param learning_starts: how many steps to collect with uniform random actions before learning starts
    :param batch_size: minibatch size of each gradient step (1024, Table 1)
    :param tau: the Polyak coefficient of the target update (1.0 = hard copy)
    :param gamma: the discount factor
    :param train_freq: update the model every ``train_freq`` steps, or pass a tuple like ``(1, "episode")``
        (the default: one update per finished episode, as the paper). With several envs, episodes finished
        by any env count, and those short of a whole ``train_freq`` are carried to the next update, so the update
        rate per episode stays the same. ``learn(total_timesteps)`` stops at its budget also inside an episode
        (SB3 would run on to the episode's end); the next ``learn(..., reset_num_timesteps=False)`` goes on.
    :param gradient_steps: gradient steps per ``train_freq`` (-1: as many as env steps collected)
    :param target_update_interval: update the targets every this many gradient steps
        (``tau=1.0, target_update_interval=20``: the paper's MPE setting; ``tau=0.02, target_update_interval=1``:
        its MuJoCo setting)
    :param exploration_initial_eps: initial weight eps of the uniform noise in (1 - eps) a + eps U[-1, 1]
        (Section 4.6)
    :param exploration_final_eps: final eps
    :param exploration_episodes: episodes over which eps is annealed linearly, then kept constant
    :param action_noise: extra action noise added after the eps-mixture (none by default; SB3's
        ``NormalActionNoise`` is Gaussian exploration, for which set the eps to 0)
    :param policy_delay: update the actors (and the targets) every this many critic updates (TD3: 2); the
        learning-rate controller steps with the actors, so l_c stays as last set in between. The targets then
        update at the updates that are multiples of both ``policy_delay`` and ``target_update_interval``
    :param target_policy_noise: std of the Gaussian noise added to the target actions of the TD target (TD3's
        target policy smoothing: 0.2); 0 adds none
    :param target_noise_clip: the target noise is clipped to [-target_noise_clip, target_noise_clip]
    :param replay_buffer_class: replay buffer class to use (``None``: SB3's ``ReplayBuffer``)
    :param replay_buffer_kwargs: keyword arguments of the replay buffer
    :param optimize_memory_usage: SB3's memory-efficient replay buffer
    :param n_steps: n-step returns (SB3's ``NStepReplayBuffer``) when > 1
    :param stats_window_size: window of episodes for the rollout statistics
    :param tensorboard_log: the log location for tensorboard (if None, no logging)
    :param policy_kwargs: arguments of the policy (``net_arch``, ``activation_fn``, ``optimizer_class``,
        ``optimizer_kwargs``; ``agent_layout`` is filled from the env)
    :param verbose: verbosity level: 0 none, 1 info, 2 debug
    :param seed: seed of the pseudo-random generators
    :param device: device (cpu, cuda, ...) on which the code should run
    :param _init_setup_model: whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    # DOP sets it: which of the two a saved model must be to be loaded by this class.
    _decomposed_critic: ClassVar[bool] = False
    policy: MADDPGPolicy
    # The TD3 options' defaults, also for models saved before they existed (a load sets only what was saved).
    policy_delay: int = 1
    target_policy_noise: float = 0.0
    target_noise_clip: float = 0.5
    # (n_updates, values) of every controller step while a LearningRateLogger trains with the model, else None.
    controller_trace: list[tuple[int, dict[str, float]]] | None = None
    _divergence_warned: bool = False  # a diverged critic is said once
    # Finished episodes not yet answered by gradient steps (train_freq in episodes), also for models saved before it.
    _episodes_toward_update: int = 0

    def __init__(
        self,
        policy: str | type[MADDPGPolicy],
        env: GymEnv | str | None,
        learning_rate: float = DEFAULT_LEARNING_RATE,
        lr_controller: str | LRController = "adama",
        lr_controller_kwargs: dict[str, Any] | None = None,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1024,
        batch_size: int = 1024,
        tau: float = 1.0,
        gamma: float = 0.95,
        train_freq: int | tuple[int, str] = (1, "episode"),
        gradient_steps: int = 1,
        target_update_interval: int = 20,
        exploration_initial_eps: float = 1.0,
        exploration_final_eps: float = 0.1,
        exploration_episodes: int = 10_000,
        action_noise: ActionNoise | None = None,
        policy_delay: int = 1,
        target_policy_noise: float = 0.0,
        target_noise_clip: float = 0.5,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        n_steps: int = 1,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        learning_rate = _unwrapped_constant(learning_rate)
        if (
            callable(learning_rate)
            or not _is_number(learning_rate)
            or not np.isfinite(learning_rate)
            or learning_rate <= 0
        ):
            raise ValueError(
                f"learning_rate must be a positive float (the rate budget l handed to the lr_controller), got "
                f"{learning_rate!r}. {type(self).__name__}'s rates come from its lr_controller, not from a schedule: "
                "give a number (in an rl-zoo config, `learning_rate: 0.001`, not `lin_0.001`)."
            )
        # Unchecked, batch_size=0 trains on NaN losses and gamma="abc" fails only at the first gradient step.
        batch_size = _count(batch_size, "batch_size", 1, "transitions per gradient step")
        buffer_size = _count(buffer_size, "buffer_size", 1, "transitions kept")
        learning_starts = _count(learning_starts, "learning_starts", 0, "env steps before learning")
        # Any whole number: -1 (or below) as many gradient steps as env steps collected, 0 none.
        gradient_steps = _count(gradient_steps, "gradient_steps", None, "per train_freq; -1: one per env step")
        _check_rates(tau, gamma)
        if isinstance(lr_controller, LRController) and lr_controller.n_agents is not None:
            # Two models stepping one controller would each move the other's rates and running statistics.
            raise ValueError(
                f"This {type(lr_controller).__name__} is already in use by another model (set up for "
                f"{lr_controller.n_agents} agents, {lr_controller.n_updates} updates): give each model a controller "
                "of its own (a new instance, or the alias and lr_controller_kwargs)."
            )
        if env is None and _init_setup_model:
            # SB3 fails later, on a missing attribute: the networks' sizes come from the env.
            raise ValueError(
                f"{type(self).__name__} needs an env to size its networks: a PettingZoo parallel env, a registered "
                f"env id (e.g. 'gt') or a JointActionWrapper. To use a saved model, {type(self).__name__}.load(path)."
            )
        if target_update_interval < 1:
            raise ValueError(f"target_update_interval must be >= 1, got {target_update_interval}.")
        if not 0.0 <= exploration_final_eps <= 1.0 or not 0.0 <= exploration_initial_eps <= 1.0:
            raise ValueError("exploration_initial_eps and exploration_final_eps must lie in [0, 1].")
        if exploration_episodes < 0:
            raise ValueError(f"exploration_episodes must be >= 0, got {exploration_episodes}.")
        if not is_integer(n_steps) or n_steps < 1:
            raise ValueError(f"n_steps must be an integer >= 1 (1: one-step TD targets), got {n_steps!r}.")
        if not is_integer(policy_delay) or policy_delay < 1:
            raise ValueError(f"policy_delay must be an integer >= 1 (TD3: 2), got {policy_delay!r}.")
        if not _is_number(target_policy_noise) or not np.isfinite(target_policy_noise) or target_policy_noise < 0:
            raise ValueError(f"target_policy_noise must be >= 0 (TD3: 0.2; 0 for none), got {target_policy_noise!r}.")
        if not _is_number(target_noise_clip) or not np.isfinite(target_noise_clip) or target_noise_clip <= 0:
            raise ValueError(f"target_noise_clip must be > 0 (TD3: 0.5), got {target_noise_clip!r}.")
        super().__init__(
            policy,
            as_gymnasium_env(env),
            float(learning_rate),
            buffer_size,
            learning_starts,
            batch_size,
            tau,
            gamma,
            train_freq,
            gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            n_steps=n_steps,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            supported_action_spaces=(spaces.Box,),
            support_multi_env=True,
        )
        self.lr_controller = make_lr_controller(lr_controller, lr_controller_kwargs, float(learning_rate))
        if isinstance(lr_controller, str) and float(learning_rate) != DEFAULT_LEARNING_RATE:
            own = settings_for(lr_controller_kwargs or {}, lr_controller.lower(), owner=lr_controller.lower())
            if "l" in own or {"critic_lr", "actor_lr_norm"} <= set(own):
                # A warning, not an error: a config may carry a learning_rate beside several controllers' settings
                # (Table 2's entries), of which the one chosen sets its rates itself.
                warnings.warn(
                    f"learning_rate={learning_rate!r} is not used: lr_controller_kwargs {lr_controller_kwargs} set the "
                    f"rates of {lr_controller!r} themselves. Give the rates there, or leave learning_rate out.",
                    stacklevel=2,
                )
        self.lr_controller_kwargs = lr_controller_kwargs
        # The alias it was built from (saved): load rebuilds the controller by it for a new learning_rate or kwargs.
        self._lr_controller_alias = lr_controller.lower() if isinstance(lr_controller, str) else None
        self.target_update_interval = target_update_interval
        self.policy_delay = int(policy_delay)
        self.target_policy_noise = float(target_policy_noise)
        self.target_noise_clip = float(target_noise_clip)
        self.exploration_initial_eps = exploration_initial_eps
        self.exploration_final_eps = exploration_final_eps
        self.exploration_episodes = exploration_episodes
        # Episodes finished since the model was created: the position of the exploration schedule.
        self._n_finished_episodes = 0
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ set-up and persistence

    def _get_policy_from_name(self, policy_name: str) -> type[BasePolicy]:
        if policy_name not in self.policy_aliases:  # SB3 says only "Policy CnnPolicy unknown"
            raise ValueError(
                f"Policy {policy_name!r} unknown: {type(self).__name__} has {sorted(self.policy_aliases)}. Its "
                "networks read the joint observation as one flat vector (JointActionWrapper joins the agents' Box "
                "observations into one, an image as its flat pixels), so it has no CnnPolicy or MultiInputPolicy: "
                "pass 'MlpPolicy', or a policy class."
            )
        return self.policy_aliases[policy_name]

    @staticmethod
    def _wrap_env(env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        # SB3 wraps every env it is given here (construction, load(env=...), set_env): PettingZoo envs and names first.
        vec_env = OffPolicyAlgorithm._wrap_env(maybe_make_env(as_gymnasium_env(env), verbose), verbose, monitor_wrapper)
        # SB3 has put an image channel-first (VecTransposeImage): a refusal names the space as the user's env has it.
        seen = vec_env.venv if isinstance(vec_env, VecTransposeImage) else vec_env
        _check_spaces(seen.observation_space, vec_env.action_space)
        return vec_env

    def _setup_model(self) -> None:
        # SB3 adds the noise to the joint action as is: one sized for another env fails only at the first noisy step.
        noise_mean = getattr(self.action_noise, "_mu", None)
        n_actions = self.action_space.shape[0]
        if noise_mean is not None and np.ndim(noise_mean) > 0 and np.shape(noise_mean)[-1] not in (1, n_actions):
            raise ValueError(
                f"action_noise {self.action_noise} has {np.shape(noise_mean)[-1]} entries, the env's joint action "
                f"{n_actions}: build it for this env, for example NormalActionNoise(np.zeros({n_actions}), "
                f"0.1 * np.ones({n_actions}))."
            )
        extractor_kwargs = sorted(set(self.policy_kwargs) & _FEATURES_EXTRACTOR_KWARGS)
        if extractor_kwargs:
            raise ValueError(
                f"policy_kwargs {extractor_kwargs}: {type(self).__name__} has no features extractor, each actor "
                "reads its agent's slice of the flat observation and the critic its own slice, through MLPs "
                "(net_arch, activation_fn). "
                "Drop these; to encode an agent's observation first (images, dicts), wrap each agent's observation "
                "on the PettingZoo env so that it becomes a flat Box."
            )
        _check_policy_kwargs(self.policy_class, self.policy_kwargs, type(self).__name__)
        saved_random_state = self.__dict__.pop("_saved_random_state", None)
        seed = self.seed
        if saved_random_state is not None:
            # A load: SB3 would re-seed every generator (and the env) here; the saved states replace that.
            self.seed = None
        if "agent_layout" not in self.policy_kwargs:
            layout = self._agent_layout_from_env()
            n_obs = self.observation_space.shape[0]
            unread = unread_entries(layout, n_obs)
            if unread:
                raise ValueError(
                    f"The env's agent layout (observation slices {layout['obs_slices']}, critic slice "
                    f"{layout['critic_obs_slice']}) leaves observation entries {unread} of {n_obs} unread by every "
                    "network. A wrapper outside JointActionWrapper that changes the observation (frame stacking, "
                    "VecFrameStack, a resizing observation wrapper) does this, as the layout still describes the "
                    "inner env's observation: apply such a wrapper to each agent's observation on the PettingZoo "
                    "env, inside JointActionWrapper."
                )
            # A copy: SB3 keeps the caller's dict, and a second model built from it would take this layout as given.
            self.policy_kwargs = {**self.policy_kwargs, "agent_layout": layout}
            self._layout_from_env = True
        else:
            # Given by the user (a layout of their own, checked against no env) or restored by load (its flag too).
            self.__dict__.setdefault("_layout_from_env", False)
        self._rng = np.random.default_rng(self.seed)
        super()._setup_model()
        self.seed = seed
        if saved_random_state is not None:
            self._set_random_state(saved_random_state)
        self.actors = self.policy.actors
        self.critic = self.policy.critic
        self._controller_at_load()
        self.lr_controller.setup(self.policy.n_agents)
        # A controller of the user's own sets these as class attributes: checked here, not at the first update.
        check_order_and_direction(
            getattr(self.lr_controller, "order", 1),
            getattr(self.lr_controller, "direction", None),
            owner=f"{type(self.lr_controller).__name__}.",
        )
        self._hessian_is_zero = self.policy.critic_is_piecewise_linear
        self._plain_sgd = all(
            is_plain_sgd(optimizer) for optimizer in (self.policy.critic_optimizer, self.policy.actors_optimizer)
        )
        measures = self.lr_controller.needs_critic_contribution or self.lr_controller.needs_actor_contributions
        if measures and getattr(self.lr_controller, "direction", None) == "optimizer" and not self._plain_sgd:
            # The contributions are measured along each optimizer's own update: one it does not know fails here.
            for optimizer in (self.policy.critic_optimizer, self.policy.actors_optimizer):
                check_supported(optimizer)
        if getattr(self.lr_controller, "order", None) == 2 and self._hessian_is_zero:
            warnings.warn(
                "AdaMa order=2 with a piecewise-linear critic (ReLU-like activations): the critic's action "
                "Hessian is zero almost everywhere, so the second-order term vanishes and order 2 equals order 1. "
                "Use order='lookahead', or a smooth critic (policy_kwargs=dict(activation_fn=th.nn.Tanh)).",
                stacklevel=2,
            )
        self._apply_learning_rates()

    def _controller_at_load(self) -> None:
        """
        At load, ``custom_objects`` or keyword arguments may change the rates, as in SB3: an ``lr_controller``
        alias is built (with ``lr_controller_kwargs`` and ``learning_rate``, given or saved), and a new
        ``learning_rate`` or ``lr_controller_kwargs`` alone rebuilds the saved controller's alias with them. Either
        way the controller starts again: its running statistics (AdaMa's averages, ``m = "auto"``) are new.
        """
        changed = self.__dict__.pop("_lr_changed_at_load", set())
        if isinstance(self.lr_controller, LRController) and (not changed or "lr_controller" in changed):
            if changed:
                self._lr_controller_alias = None  # an instance given to load, used as it is
            return  # construction, or a load that changes no rate (the saved controller)
        alias = self.lr_controller if isinstance(self.lr_controller, str) else self.__dict__.get("_lr_controller_alias")
        if not isinstance(alias, str):
            raise ValueError(
                f"load was given {', '.join(sorted(changed))}, but this model's {type(self.lr_controller).__name__} "
                "was given to it as an instance (or saved by an older sb3-adama), so it cannot be rebuilt with them: "
                "pass the controller to use instead, custom_objects={'lr_controller': AdaMa(l=...)} (or an alias "
                "with 'lr_controller_kwargs')."
            )
        saved = self.__dict__.get("_lr_controller_alias")
        if (
            "lr_controller_kwargs" not in changed
            and self.lr_controller_kwargs
            and settings_by_alias(self.lr_controller_kwargs) is None
            and alias.lower() != saved
        ):
            raise ValueError(
                f"load was given lr_controller={alias!r}, but the saved lr_controller_kwargs "
                f"{self.lr_controller_kwargs} are {saved!r}'s: give {alias!r}'s too, custom_objects="
                f"{{'lr_controller': {alias!r}, 'lr_controller_kwargs': {{...}}}} (None for its defaults)."
            )
        if "learning_rate" in changed and "lr_controller_kwargs" not in changed:
            own = settings_for(self.lr_controller_kwargs, alias.lower(), owner=alias.lower())
            if "l" in own or {"critic_lr", "actor_lr_norm"} <= set(own):
                raise ValueError(
                    f"load was given learning_rate={self.learning_rate!r}, but the saved lr_controller_kwargs "
                    f"{self.lr_controller_kwargs} set the rates themselves, so it would change nothing: pass "
                    "custom_objects={'lr_controller_kwargs': {...}} with the new rates instead."
                )
        self.lr_controller = make_lr_controller(alias, self.lr_controller_kwargs, self.learning_rate)
        self._lr_controller_alias = alias.lower()

    def _agent_layout_from_env(self, env: VecEnv | None = None) -> dict[str, Any]:
        env = self.env if env is None else env
        if env is not None:
            try:
                return env.get_attr("agent_layout")[0]
            except AttributeError:
                pass
        return single_agent_layout(self.observation_space.shape[0], self.action_space.shape[0])

    def _check_env_layout(self, env: VecEnv) -> None:
        """
        A model built from an env's agent layout trains and acts only on envs of that layout: the same agents with
        the same observation and action sizes in the same order. SB3's own check compares the joint spaces only, so
        agents of swapped sizes (or other names) would pass it and each actor would read another agent's entries.
        """
        if not self._layout_from_env:
            return
        difference = layout_difference(self.policy.agent_layout, self._agent_layout_from_env(env))
        if difference is not None:
            raise ValueError(
                f"The env's agents are laid out otherwise than the model's: {difference}. The model's actors and "
                "critic read the joint observation and action by the layout it was built for: give it an env with "
                "the same agents, observation and action sizes, in the same order, or train a new model on this env."
            )

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        env = self._wrap_env(env, self.verbose)
        self._check_env_layout(env)
        try:
            super().set_env(env, force_reset=force_reset)
        except ValueError as error:
            if "spaces do not match" not in str(error):
                raise
            raise ValueError(f"{error}: {_mismatch(self, env)}") from error

    @classmethod
    def load(  # type: ignore[override]
        cls,
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ):
        """
        SB3's ``load``. ``custom_objects`` (or keyword arguments) with ``learning_rate``, ``lr_controller`` or
        ``lr_controller_kwargs`` give the model a new controller, built as the constructor would build it, in
        place of the saved one (whose running statistics are then not kept); without them the saved one goes on.
        ``learning_rate=0.0``, which rl-zoo's ``enjoy`` gives to load a model only to act, keeps the saved controller.
        """
        # rl-zoo's --trained-agent passes the config's learning_rate, wrapped in a schedule (the caller's dict kept).
        if custom_objects and "learning_rate" in custom_objects:
            custom_objects = {**custom_objects, "learning_rate": _unwrapped_constant(custom_objects["learning_rate"])}
        if "learning_rate" in kwargs:
            kwargs["learning_rate"] = _unwrapped_constant(kwargs["learning_rate"])
        given = {**(custom_objects or {}), **kwargs}
        changed = {"learning_rate", "lr_controller", "lr_controller_kwargs"} & set(given)
        rate = given.get("learning_rate")
        if "learning_rate" in changed and _is_number(rate) and rate == 0:
            # rl-zoo's enjoy loads every model with learning_rate 0.0, a model only to act: the controller is kept.
            changed.discard("learning_rate")
        elif "learning_rate" in changed and not (_is_number(rate) and np.isfinite(rate) and rate > 0):
            raise ValueError(
                f"load was given learning_rate={rate!r}: a new rate budget l is a positive float (0.0 loads the "
                "model with its saved controller)."
            )
        if changed:
            # Read by _setup_model, which SB3's load calls once the saved attributes and these are in place.
            kwargs["_lr_changed_at_load"] = changed
        data = _saved_data(path)
        problem = _not_a_model_for(cls.__name__, path, data)
        if problem is not None:
            raise ValueError(problem)
        saved_by = _saved_algorithm(data)
        if saved_by == "MADDPG" and cls._decomposed_critic:
            raise ValueError(
                f"{path} holds a MADDPG model (its policy is sb3_adama's MADDPGPolicy, with a joint critic): load it "
                f"with MADDPG.load, not {cls.__name__}.load."
            )
        if saved_by == "DOP" and not cls._decomposed_critic:
            # MADDPG(DOPPolicy) is allowed (DOP's critic in MADDPG's update, which is DOP's): said, not refused.
            warnings.warn(
                f"{path} holds DOP's policy (a decomposed critic): {cls.__name__}.load gives a {cls.__name__} that "
                "trains it as DOP does, named MADDPG in its logs. DOP.load gives the DOP model it was saved as.",
                stacklevel=2,
            )
        try:
            model = super().load(path, env, device, custom_objects, print_system_info, force_reset, **kwargs)
        except ValueError as error:
            if env is None or "spaces do not match" not in str(error):
                raise
            from stable_baselines3.common.save_util import load_from_zip_file

            if isinstance(path, io.BufferedIOBase) and path.seekable():
                path.seek(0)
            data, _, _ = load_from_zip_file(path, custom_objects=custom_objects, device="cpu")
            raise ValueError(f"{error}: {_mismatch(data, env, 'load')}") from error
        if env is not None:
            model._check_env_layout(model.env)
        return model

    def set_random_seed(self, seed: int | None = None) -> None:
        super().set_random_seed(seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def _get_random_state(self) -> dict[str, Any]:
        """Every generator training draws from: exploration noise (ours), replay sampling (numpy's global), torch."""
        return {
            "version": _SAVE_FORMAT_VERSION,
            "exploration": self._rng.bit_generator.state,
            "numpy_global": np.random.get_state(),
            "torch": th.get_rng_state().numpy(),
        }

    def _set_random_state(self, state: dict[str, Any]) -> None:
        if state.get("version") != _SAVE_FORMAT_VERSION:
            raise ValueError(
                f"This model was saved with MADDPG state format {state.get('version')}, this version of sb3-adama "
                f"reads format {_SAVE_FORMAT_VERSION}. Load it with the sb3-adama version that saved it."
            )
        self._rng = np.random.default_rng()
        self._rng.bit_generator.state = state["exploration"]
        np.random.set_state(state["numpy_global"])
        th.set_rng_state(th.from_numpy(np.asarray(state["torch"], dtype=np.uint8)))

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """
        Save the model: networks, targets, optimizers' states, the lr_controller's state, the exploration
        schedule and every random generator's state, so that training continues exactly where it stopped
        (use ``save_replay_buffer`` too for that).

        :param path: path to the file where the model should be saved
        :param exclude: names of attributes that should be excluded in addition to the default ones
        :param include: names of attributes that might be excluded but should be included anyway
        """
        self._saved_random_state = self._get_random_state()
        try:
            super().save(path, exclude=exclude, include=include)
        finally:
            del self._saved_random_state

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "actors", "critic", "_rng", "controller_trace"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.critic_optimizer", "policy.actors_optimizer"], []

    # ------------------------------------------------------------------ acting

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray | dict[str, np.ndarray], tuple[np.ndarray, ...] | None]:
        """
        SB3's ``predict`` (the joint action for a joint observation), and for a PettingZoo parallel env's observation,
        a dict of each agent's observation, a dict of each agent's action (in its action box, shape and dtype), to
        pass to its ``step``. Only the agents' own observations are read: a global state the critic sees is not
        needed. Agents left out of the dict (those that have finished, as PettingZoo leaves them out) get no action.
        """
        if not isinstance(observation, dict):
            return super().predict(observation, state, episode_start, deterministic)
        layout = self.policy.agent_layout
        agents, obs_slices = layout["agents"], layout["obs_slices"]
        # The layout keeps agents' names as text (a saved model is JSON): the env's own keys (PettingZoo allows any
        # hashable, e.g. integers) are matched by their text, and the actions are keyed by them.
        # Agents missing from the dict (finished ones, which PettingZoo leaves out) get no action; each actor reads
        # only its own observation, so the others' actions do not depend on them.
        keys = {str(key): key for key in observation}
        if len(keys) != len(observation) or not keys or not set(keys) <= set(agents):
            raise ValueError(
                f"predict got a dict of observations for {sorted(keys)}, but the model's agents are {agents}: "
                "give one observation per agent in the episode (a PettingZoo parallel env's observation dict), or "
                "the joint observation as one array."
            )
        joint = np.zeros(self.observation_space.shape, dtype=np.float32)
        for agent, (start, stop) in zip(agents, obs_slices):
            if agent not in keys:
                continue
            own = np.asarray(observation[keys[agent]], dtype=np.float32).reshape(-1)
            if own.size != stop - start:
                raise ValueError(
                    f"The observation of agent {agent!r} has {own.size} values, the model's actor for it reads "
                    f"{stop - start} (one unbatched observation per agent)."
                )
            joint[start:stop] = own
        actions, state = super().predict(joint, state, episode_start, deterministic)
        shapes = layout.get("action_shapes") or [[stop - start] for start, stop in layout["action_slices"]]
        dtypes = layout.get("action_dtypes") or ["float32"] * len(agents)
        bounds = layout.get("action_bounds") or [None] * len(agents)
        own_actions = {}
        for agent, (start, stop), shape, dtype, bound in zip(agents, layout["action_slices"], shapes, dtypes, bounds):
            if agent not in keys:
                continue
            own = actions[start:stop].reshape(shape).astype(dtype, copy=False)
            if bound is not None and np.dtype(dtype) != np.float32:
                # The joint box is float32: a float64 bound such as 0.3 is 0.30000001 there (the layout's docs).
                own = np.clip(own, np.reshape(bound[0], shape), np.reshape(bound[1], shape)).astype(dtype, copy=False)
            own_actions[keys[agent]] = own
        return own_actions, state

    # ------------------------------------------------------------------ exploration and collection

    @property
    def exploration_rate(self) -> float:
        """The current eps of the (1 - eps) a + eps U[-1, 1] exploration (Section 4.6)."""
        if self.exploration_episodes == 0:
            return self.exploration_final_eps
        fraction = min(1.0, self._n_finished_episodes / self.exploration_episodes)
        return self.exploration_initial_eps + fraction * (self.exploration_final_eps - self.exploration_initial_eps)

    def _sample_action(
        self,
        learning_starts: int,
        action_noise: ActionNoise | None = None,
        n_envs: int = 1,
    ) -> tuple[np.ndarray, np.ndarray]:
        # The noise is drawn at every step, warm-up included, so a run's random stream does not depend on
        # when learning starts.
        noise = self._rng.uniform(-1.0, 1.0, size=(n_envs, *self.action_space.shape))
        if self.num_timesteps < learning_starts:
            scaled_action = noise
        else:
            assert self._last_obs is not None, "self._last_obs was not set"
            with th.no_grad():
                obs, _ = self.policy.obs_to_tensor(self._last_obs)
                action = self.policy.act(obs).cpu().numpy()
            eps = self.exploration_rate
            scaled_action = (1.0 - eps) * action + eps * noise
            if action_noise is not None:
                scaled_action = scaled_action + action_noise()
        buffer_action = np.clip(scaled_action, -1.0, 1.0).astype(np.float32)
        return self.policy.unscale_action(buffer_action), buffer_action

    def _store_transition(
        self,
        replay_buffer: ReplayBuffer,
        buffer_action: np.ndarray,
        new_obs: np.ndarray | dict[str, np.ndarray],
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        self._n_finished_episodes += int(np.sum(dones))
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def _on_step(self) -> None:
        self.logger.record("rollout/exploration_rate", self.exploration_rate)

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        train_freq: TrainFreq,
        replay_buffer: ReplayBuffer,
        action_noise: ActionNoise | None = None,
        learning_starts: int = 0,
        log_interval: int | None = None,
    ) -> RolloutReturn:
        if train_freq.unit == TrainFrequencyUnit.STEP:
            return super().collect_rollouts(
                env, callback, train_freq, replay_buffer, action_noise, learning_starts, log_interval
            )
        # Episodes as the unit: SB3 counts episodes with one env only, and runs past total_timesteps to the end of
        # the episode (for ever, in an env whose episodes never end). Step the envs together one vector step at a
        # time until enough episodes (from any env) have finished or this learn() call's budget is spent; the
        # rollout callbacks still fire once per rollout, on_step at every step.
        one_step = TrainFreq(1, TrainFrequencyUnit.STEP)
        each_step: Any = _WithinRollout(callback)  # SB3's collect_rollouts types it as a BaseCallback
        callback.on_rollout_start()
        n_steps = n_episodes = 0
        while n_episodes < train_freq.frequency and self.num_timesteps < self._total_timesteps:
            rollout = super().collect_rollouts(
                env, each_step, one_step, replay_buffer, action_noise, learning_starts, log_interval
            )
            n_steps += rollout.episode_timesteps
            n_episodes += rollout.n_episodes
            if not rollout.continue_training:
                return RolloutReturn(n_steps, n_episodes, continue_training=False)
        callback.on_rollout_end()
        return RolloutReturn(n_steps, n_episodes, continue_training=True)

    def learn(
        self: SelfMADDPG,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMADDPG:
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        callback.on_training_start(locals(), globals())
        try:
            self._learn_loop(total_timesteps, callback, log_interval)
            callback.on_training_end()
        except RuntimeError as error:
            if "needs reset" not in str(error) or reset_num_timesteps:
                raise
            # SB3's Monitor, on an env that was never reset: a model loaded (or given set_env) with
            # force_reset=False onto a new env goes on from the saved last observation, which that env is not at.
            raise RuntimeError(
                f"{error}: the model goes on from its last observation (force_reset=False), but this env was never "
                "reset. Give load (or set_env) the env the model was trained with (model.get_env()) to continue an "
                "episode, or leave force_reset at True to start a new one."
            ) from error
        finally:
            # A LearningRateLogger ends the trace at the end of training; a learn() cut short (an exception, Ctrl-C)
            # would leave it growing by one entry per controller step for the rest of the model's life.
            self.controller_trace = None
        return self

    def _learn_loop(self, total_timesteps: int, callback: BaseCallback, log_interval: int) -> None:
        assert self.env is not None and isinstance(self.train_freq, TrainFreq)
        while self.num_timesteps < total_timesteps:
            rollout = self.collect_rollouts(
                self.env,
                train_freq=self.train_freq,
                action_noise=self.action_noise,
                callback=callback,
                learning_starts=self.learning_starts,
                replay_buffer=self.replay_buffer,  # type: ignore[arg-type]
                log_interval=log_interval,
            )
            if not rollout.continue_training:
                break
            if self.num_timesteps > self.learning_starts:
                gradient_steps = self._gradient_steps_for(rollout)
                if gradient_steps > 0:
                    self.train(gradient_steps=gradient_steps, batch_size=self.batch_size)

    def _gradient_steps_for(self, rollout: RolloutReturn) -> int:
        """``gradient_steps`` per ``train_freq``; with episodes as the unit, per ``frequency`` finished episodes."""
        assert isinstance(self.train_freq, TrainFreq)
        if self.gradient_steps < 0:
            return rollout.episode_timesteps
        if self.train_freq.unit == TrainFrequencyUnit.EPISODE:
            # Episodes short of a whole frequency (several envs finish k at once; a learn() call's budget ends inside
            # an episode) are carried to the next rollout, so the rate stays gradient_steps per frequency episodes.
            episodes = self._episodes_toward_update + rollout.n_episodes
            self._episodes_toward_update = episodes % self.train_freq.frequency
            return self.gradient_steps * (episodes // self.train_freq.frequency)
        return self.gradient_steps

    # ------------------------------------------------------------------ the update

    def _apply_learning_rates(self) -> None:
        """Give the optimizers the controller's rates: the only place rates come from (checked: a controller of the
        user's own could hand out a NaN, or a negative rate, which would turn descent into ascent)."""
        controller = self.lr_controller
        n_agents = self.policy.n_agents
        actor_array = np.asarray(controller.actor_lrs if controller.actor_lrs is not None else [])
        if (
            not _is_number(controller.critic_lr)
            or actor_array.shape != (n_agents,)
            or not (np.issubdtype(actor_array.dtype, np.floating) or np.issubdtype(actor_array.dtype, np.integer))
        ):
            raise ValueError(
                f"{type(controller).__name__} gave l_c = {controller.critic_lr!r} and l_a = "
                f"{' '.join(repr(controller.actor_lrs).split())} "
                f"at update {self._n_updates}: l_c must be one number and l_a one number per agent, shape "
                f"({n_agents},)."
            )
        critic_lr = float(controller.critic_lr)
        actor_lrs = [float(lr) for lr in actor_array]
        if not all(math.isfinite(lr) and lr >= 0 for lr in (critic_lr, *actor_lrs)):
            raise ValueError(
                f"{type(self.lr_controller).__name__} gave the rates l_c = {critic_lr}, l_a = {actor_lrs} at update "
                f"{self._n_updates}: learning rates must be finite and >= 0."
            )
        self.policy.critic_optimizer.param_groups[0]["lr"] = critic_lr
        for group, lr in zip(self.policy.actors_optimizer.param_groups, actor_lrs):
            group["lr"] = lr

    def _update_learning_rate(self, optimizers: list[th.optim.Optimizer] | th.optim.Optimizer) -> None:
        # SB3's schedule would overwrite the controller's rates.
        self._apply_learning_rates()

    def train(self, gradient_steps: int, batch_size: int = 1024) -> None:
        self.policy.set_training_mode(True)
        critic_params = list(self.critic.parameters())
        actor_params = [list(actor.parameters()) for actor in self.actors]
        critic_losses, actor_objectives = [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = data.discounts if data.discounts is not None else self.gamma
            # An env's float64 (or integer) observations are read as float32, as SB3 reads a Box (a no-op for float32).
            obs, next_obs = data.observations.float(), data.next_observations.float()

            # TD target y = r + gamma (1 - done) Q^-(o', pi^-(o')) and TD loss delta(phi) (Section 3.1); with several
            # critics, y takes the least of their targets and delta sums their losses (TD3's clipped double Q).
            target_q = self._td_target(next_obs, data.rewards, data.dones, discounts)
            current_q = q_values(self.critic, obs, data.actions)
            losses = [F.mse_loss(q, target_q) for q in current_q]
            critic_loss = sum(losses[1:], losses[0])
            critic_grads = th.autograd.grad(critic_loss, critic_params)
            # With policy_delay > 1 (TD3), the actors, the controller and the targets step every policy_delay updates.
            update_actors = self._n_updates % self.policy_delay == 0

            if update_actors:
                # Actors' objective J = mean Q(o, pi_1(o_1), ..., pi_N(o_N)), its gradients g_i = dJ/dtheta_i (as
                # -g_i, what the optimizers descend) and the contributions the controller asks for, all at the
                # pre-update parameters: the critic's c (eq. 2) and the actors' d (eq. 1 or 3).
                objective, descent_grads, critic_contribution, actor_contributions = (
                    self._actor_gradients_and_contributions(obs, critic_grads)
                )

                # Learning-rate step: eq. (2) for l_c and ||l_a||, then eq. (1) or (3) for the direction of l_a.
                self.lr_controller.step(critic_contribution, actor_contributions)
                self._apply_learning_rates()
                if self.controller_trace is not None:  # a LearningRateLogger reads every controller step
                    agents = self.policy.agent_layout["agents"]
                    self.controller_trace.append((self._n_updates, controller_values(self.lr_controller, agents)))

            # Parameter steps: phi <- phi - l_c d(delta)/d(phi), theta_i <- theta_i + l_a_i g_i (Algorithm 1, 12-13),
            # through the optimizers (plain SGD is exactly these formulas).
            for param, grad in zip(critic_params, critic_grads):
                param.grad = grad
            self.policy.critic_optimizer.step()
            if update_actors:
                for params, grads in zip(actor_params, descent_grads):
                    for param, grad in zip(params, grads):
                        param.grad = grad
                self.policy.actors_optimizer.step()
                actor_objectives.append(objective.item())

            # Target step (Algorithm 1, 14): Polyak averaging every target_update_interval gradient steps.
            if update_actors and self._n_updates % self.target_update_interval == 0:
                polyak_update(critic_params, self.policy.critic_target.parameters(), self.tau)
                polyak_update(self.actors.parameters(), self.policy.actors_target.parameters(), self.tau)

            critic_losses.append(critic_loss.item())

        if not self._divergence_warned and not all(math.isfinite(loss) for loss in critic_losses):
            self._divergence_warned = True
            warnings.warn(
                f"The critic's TD loss is no longer finite (update {self._n_updates}, {self.num_timesteps} env steps): "
                "training has diverged (rewards too large for float32, too high a rate budget, or NaN or inf in "
                "the env's observations or rewards, which JointActionWrapper refuses and SB3's VecCheckNan finds in "
                "other envs), and once a NaN reaches the networks their parameters, actions and returns stay NaN "
                "(the learning rates stay finite). Lower the rate budget learning_rate (l), or scale the rewards.",
                RuntimeWarning,
                stacklevel=2,
            )
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/critic_loss", float(np.mean(critic_losses)))
        if actor_objectives:
            self.logger.record("train/actor_loss", -float(np.mean(actor_objectives)))
        # The rates now, at SB3's dumps, as SB3 logs train/learning_rate (LearningRateLogger: at every update).
        rates = controller_values(self.lr_controller, self.policy.agent_layout["agents"])
        self.logger.record("train/learning_rate/critic", rates["lr/critic"])
        self.logger.record("train/learning_rate/actor_norm", rates["lr/actor_norm"])
        for agent in self.policy.agent_layout["agents"]:
            key = f"train/learning_rate/actor/{agent}"
            self.logger.record(key, rates[f"lr/actor/{agent}"], exclude=excluded_formats(key))

    def _td_target(
        self, next_obs: th.Tensor, rewards: th.Tensor, dones: th.Tensor, discounts: th.Tensor | float
    ) -> th.Tensor:
        """
        y = r + gamma (1 - done) min_k Q^-_k(o', a'), a' = pi^-(o') plus, with ``target_policy_noise``, clipped
        Gaussian noise (TD3's target policy smoothing), kept in [-1, 1]. One critic: y = r + gamma (1 - done)
        Q^-(o', pi^-(o')), the paper's.
        """
        with th.no_grad():
            next_actions = self.policy.target_action(next_obs)
            if self.target_policy_noise > 0:
                noise = th.randn_like(next_actions) * self.target_policy_noise
                next_actions = (next_actions + noise.clamp(-self.target_noise_clip, self.target_noise_clip)).clamp(
                    -1.0, 1.0
                )
            next_q = q_values(self.policy.critic_target, next_obs, next_actions)
            if len(next_q) > 1:
                next_q = (th.min(th.cat(next_q, dim=1), dim=1, keepdim=True).values,)
            return rewards + (1.0 - dones) * discounts * next_q[0]

    def _actor_gradients_and_contributions(self, obs: th.Tensor, critic_grads: Sequence[th.Tensor]) -> ActorStep:
        """
        The actors' side of one update at the pre-update parameters: J, the actors' descent gradients -g_i, and the
        contributions the controller needs (``None`` for the others). One backward pass of J, split at the joint
        action: dJ/da (and dJ/dphi, for the critic contribution) through the critic, then -g_i through the actors.

        :param obs: the minibatch of joint observations
        :param critic_grads: d(delta)/d(phi), the TD loss gradient
        """
        controller = self.lr_controller
        objective = self._actor_objective(obs)
        descent_grads = self._descent_gradients(objective)
        critic_contribution = None
        if controller.needs_critic_contribution:
            critic_contribution = self._critic_contribution(critic_grads, objective.dj_dphi)
        actor_contributions = None
        if controller.needs_actor_contributions:
            actor_contributions = self._actor_contributions(obs, objective, descent_grads)
        return ActorStep(objective.value.detach(), descent_grads, critic_contribution, actor_contributions)

    @property
    def _hessian_term(self) -> bool:
        """Whether the actor contributions need the critic's action Hessian (order 2 with a smooth critic)."""
        controller = self.lr_controller
        return controller.needs_actor_contributions and controller.order == 2 and not self._hessian_is_zero

    def _actor_objective(self, obs: th.Tensor) -> ActorObjective:
        """J = mean Q(o, pi(o)) and its gradients in the joint action and (if the controller needs it) the critic."""
        controller = self.lr_controller
        # The action tangents of lookahead and order 2 push through the layer inputs of this forward pass.
        keep_inputs = controller.needs_actor_contributions and (controller.order == "lookahead" or self._hessian_term)
        if keep_inputs:
            actions_pi, actor_caches = self.policy.forward_with_inputs(obs)
        else:
            actions_pi, actor_caches = self.policy(obs), None
        actions = actions_pi.detach().requires_grad_(True)
        value = self.critic(obs, actions).mean()
        critic_params = list(self.critic.parameters()) if controller.needs_critic_contribution else []
        # With order 2, dJ/da keeps its graph for the Hessian-vector product. J reads only the first of several
        # critics (CriticEnsemble): dJ/dphi is zero for the others' parameters.
        grads = th.autograd.grad(
            value, [actions, *critic_params], create_graph=self._hessian_term, allow_unused=True, materialize_grads=True
        )
        return ActorObjective(value, actions_pi, actions, grads[0], [g.detach() for g in grads[1:]], actor_caches)

    def _descent_gradients(self, objective: ActorObjective) -> list[list[th.Tensor]]:
        """-g_i = -dJ/dtheta_i for every actor (what the actors' optimizer descends), from dJ/da through the actors."""
        actor_params = [list(actor.parameters()) for actor in self.actors]
        flat = th.autograd.grad(
            objective.actions_pi, [p for params in actor_params for p in params], -objective.dj_da.detach()
        )
        descent_grads, start = [], 0
        for params in actor_params:
            descent_grads.append(list(flat[start : start + len(params)]))
            start += len(params)
        return descent_grads

    @property
    def _use_optimizer_directions(self) -> bool:
        # Plain SGD's direction is the gradient itself: no need to ask the optimizer (the paper's setting).
        return self.lr_controller.direction == "optimizer" and not self._plain_sgd

    def _critic_contribution(self, critic_grads: Sequence[th.Tensor], dj_dphi: list[th.Tensor]) -> float:
        """c = |<p_c, dJ/dphi>| (eq. 2), p_c the critic's update direction for d(delta)/d(phi) (SGD: the gradient)."""
        critic_dir = list(critic_grads)
        if self._use_optimizer_directions:
            critic_dir = update_direction(self.policy.critic_optimizer, 0, critic_dir)
        return abs(float(_group_dots([critic_dir], [dj_dphi])[0]))

    def _actor_contributions(
        self, obs: th.Tensor, objective: ActorObjective, descent_grads: list[list[th.Tensor]]
    ) -> np.ndarray:
        """
        The actors' contributions d by the controller's ``order``, with p_i actor i's ascent direction (SGD: g_i),
        u_i = (da_i/dtheta_i) p_i per sample and v = sum_j l_a_j u_j: ``1``: d_i = <g_i, p_i> (eq. 1); ``2``:
        d_i = <g_i, p_i> + mean u_i^T (H v)_i, H the critic's Hessian in the actions (eq. 3, one Hessian-vector
        product; a piecewise-linear critic's H is zero and the term is skipped); ``"lookahead"``:
        d_i = mean <dQ/da_i at (o, pi(o) + v), u_i>.
        """
        # The actors descend -J: their optimizers step by -l_a_i q_i with q_i their direction for -g_i, so the
        # ascent direction is p_i = -q_i, and <g_i, p_i> = <-g_i, q_i>.
        descent_dirs = descent_grads
        if self._use_optimizer_directions:
            descent_dirs = update_directions(self.policy.actors_optimizer, descent_grads)
        order = self.lr_controller.order
        if order == 1 or (order == 2 and self._hessian_is_zero):
            return _group_dots(descent_grads, descent_dirs)

        # u_i = (da_i/dtheta_i) p_i = -(da_i/dtheta_i) q_i: a JVP of each actor along its own step, pushed through
        # the layer inputs of the forward pass of J.
        action_tangents = [
            -actor.jvp(inputs, action, direction)
            for actor, (action, inputs), direction in zip(self.actors, objective.actor_caches, descent_dirs)
        ]
        lrs = th.as_tensor(self.lr_controller.actor_lrs, dtype=obs.dtype, device=obs.device)
        joint_tangent = th.cat([lrs[i] * u_i for i, u_i in enumerate(action_tangents)], dim=1)
        if order == 2:
            # (H v) / B from one more backward through the graph of dJ/da.
            along = th.autograd.grad(objective.dj_da, objective.actions, grad_outputs=joint_tangent)[0]
            return _group_dots(descent_grads, descent_dirs) + self._per_agent_dots(action_tangents, along)
        shifted = (objective.actions.detach() + joint_tangent).requires_grad_(True)
        along = th.autograd.grad(self.critic(obs, shifted).mean(), shifted)[0]
        return self._per_agent_dots(action_tangents, along)

    def _per_agent_dots(self, u: list[th.Tensor], joint: th.Tensor) -> np.ndarray:
        """sum over the batch of <u_i, joint[:, slice of agent i]> (joint already carries the 1/B of the mean)."""
        slices = self.policy.agent_layout["action_slices"]
        dots = th.stack([(u_i * joint[:, a:b]).sum() for u_i, (a, b) in zip(u, slices)])
        return dots.cpu().numpy().astype(np.float64)
