"""
Multi-Agent MuJoCo (MaMuJoCo, Peng et al. 2021, through Gymnasium-Robotics' ``mamujoco_v1``) as joint-action envs.

The paper's Section 4.5 runs AdaMa on 2-agent HalfCheetah (``"HalfCheetah", "2x3"``) and 4-agent Ant
(``"Ant", "4x2"``): each agent controls some joints and observes their neighbourhood, the team shares the robot's
reward, and the critic sees the robot's full state. :func:`make_mamujoco_env` builds any MaMuJoCo scenario and agent
configuration that way, ``JointActionWrapper(parallel_env, append_state=True)``: the joint observation is
``[o_1, ..., o_N, s]`` with ``s = state()`` the single-agent MuJoCo observation, each actor reads its ``o_i`` and the
critic reads ``s``. Agents may differ in observation and action sizes (``"Hopper", "3x1"``: 8, 9 and 8).

Rewards, terminations and truncations are MaMuJoCo's, which are the single-agent env's: the same reward for
every agent (so the team reward, their mean, is the robot's reward), a termination when the robot is unhealthy
(Ant falls; not bootstrapped) and a truncation at the horizon (bootstrapped: SB3's ``DummyVecEnv`` marks it as
``TimeLimit.truncated`` and its replay buffer then keeps the bootstrap).

MuJoCo is an optional extra: this module imports neither ``mujoco`` nor ``gymnasium_robotics`` until an env is made,
so ``import sb3_adama`` works without them, and the registered ids fail with an ``ImportError`` that names
``pip install -e ".[mujoco]"``.
"""

from __future__ import annotations

import copy
import functools
from typing import Any

import gymnasium as gym
import torch as th

from sb3_adama.common.utils import is_integer, optional_import
from sb3_adama.envs.wrappers import JointActionWrapper

INSTALL_HINT = 'pip install -e ".[mujoco]"'
HORIZON = 1000
# MultiAgentMujocoEnv.metadata["render_modes"], repeated so that registration imports nothing of MaMuJoCo.
RENDER_MODES = ["human", "rgb_array", "depth_array"]
# Scenarios whose single-agent env MaMuJoCo builds with gymnasium.make, which takes max_episode_steps.
_MAKE_SCENARIOS = (
    "Ant",
    "HalfCheetah",
    "Hopper",
    "HumanoidStandup",
    "Humanoid",
    "Reacher",
    "Swimmer",
    "Pusher",
    "Walker2d",
    "InvertedPendulum",
    "InvertedDoublePendulum",
    "ManySegmentSwimmer",
    "ManySegmentAnt",
)
# Built by MaMuJoCo with its own TimeLimit at 1000 steps, ignoring the arguments it is given.
_FIXED_HORIZON_SCENARIOS = ("CoupledHalfCheetah",)
SCENARIOS = _MAKE_SCENARIOS + _FIXED_HORIZON_SCENARIOS

# name -> (scenario, agent_conf) of the paper's two tasks (Section 4.5).
PAPER_TASKS: dict[str, tuple[str, str]] = {
    "sb3_adama/HalfCheetah-2x3-v0": ("HalfCheetah", "2x3"),
    "sb3_adama/Ant-4x2-v0": ("Ant", "4x2"),
}
GENERIC_ID = "sb3_adama/MaMuJoCo-v0"


def _import_mamujoco() -> Any:
    return optional_import("gymnasium_robotics", "mujoco", "the MaMuJoCo envs (with mujoco)").mamujoco_v1


def make_mamujoco_env(
    scenario: str,
    agent_conf: str | None,
    agent_obsk: int | None = 1,
    max_episode_steps: int = HORIZON,
    render_mode: str | None = None,
    **kwargs: Any,
) -> gym.Env:
    """
    A MaMuJoCo scenario as one joint-action Gymnasium env whose critic part is the global state.

    :param scenario: the MuJoCo robot, one of :data:`SCENARIOS` (``"HalfCheetah"``, ``"Ant"``, ``"Hopper"``, ...)
    :param agent_conf: how its joints are split among agents, ``"<agents>x<joints per agent>"`` (``"2x3"``, ``"4x2"``,
        ``"3x1"``) or a scenario-specific string (``"9|8"`` for Humanoid); see Gymnasium-Robotics' MaMuJoCo pages.
        ``None`` makes one agent that observes everything.
    :param agent_obsk: how many joints away an agent observes (MaMuJoCo's default 1, the paper's setting)
    :param max_episode_steps: the horizon T (1000 in the paper's Table 2); a truncation, bootstrapped. For
        ``CoupledHalfCheetah``, whose horizon MaMuJoCo fixes at 1000, only shorter horizons are possible.
    :param render_mode: ``"human"``, ``"rgb_array"``, ``"depth_array"`` or ``None``
    :param kwargs: MaMuJoCo's other arguments (``agent_factorization``, ``local_categories``, ``global_categories``,
        ``gym_env``) and the single-agent MuJoCo env's arguments (``healthy_z_range``, ``ctrl_cost_weight``, ...);
        arguments that change the single-agent observation are not supported by MaMuJoCo
    :return: ``JointActionWrapper(mamujoco_v1.parallel_env(...), append_state=True)`` (in a ``TimeLimit`` only where
        MaMuJoCo cannot take the horizon itself)
    """
    if not isinstance(scenario, str) or scenario not in SCENARIOS:
        raise ValueError(f"Unknown MaMuJoCo scenario {scenario!r}: use one of {list(SCENARIOS)}.")
    integer = is_integer(max_episode_steps)
    if not integer or max_episode_steps < 1:
        raise ValueError(f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}.")
    custom_env = kwargs.get("gym_env") is not None
    if scenario in _FIXED_HORIZON_SCENARIOS and not custom_env and max_episode_steps > HORIZON:
        raise ValueError(
            f"MaMuJoCo truncates {scenario} at {HORIZON} steps whatever it is given: use "
            f"max_episode_steps <= {HORIZON}."
        )
    mamujoco_v1 = _import_mamujoco()
    # MaMuJoCo hands unknown arguments to gymnasium.make, whose TimeLimit then truncates at our horizon.
    inner_horizon = scenario in _MAKE_SCENARIOS and not custom_env
    env_kwargs = {**kwargs, "max_episode_steps": int(max_episode_steps)} if inner_horizon else kwargs
    try:
        parallel_env = mamujoco_v1.parallel_env(
            scenario, agent_conf, agent_obsk=agent_obsk, render_mode=render_mode, **env_kwargs
        )
    except Exception as error:
        if scenario == "CoupledHalfCheetah" and isinstance(error, IndexError):
            import mujoco

            raise ValueError(
                f"MaMuJoCo's CoupledHalfCheetah cannot be built with mujoco {mujoco.__version__}: it reads the "
                "tendon Jacobian `data.ten_J` as a dense matrix (in its observation and at every reset), which this "
                "mujoco stores sparse. Use another scenario, or a mujoco release that stores `ten_J` dense."
            ) from error
        if str(error).startswith("UNKNOWN label environment"):
            raise ValueError(
                f"MaMuJoCo splits {scenario} among no agents (it lists no agent configuration for it, not even "
                f"{agent_conf!r}): make_mamujoco_env({scenario!r}, None) builds it with one agent that moves the "
                "whole robot, or pick a robot with several joints to split ('Hopper' '3x1', 'Walker2d' '2x3', ...)."
            ) from error
        if str(error).startswith("UNKNOWN partitioning config"):
            raise ValueError(
                f"MaMuJoCo has no agent configuration {agent_conf!r} for {scenario}: use one it lists (for example "
                f"'2x3' for HalfCheetah, '4x2' for Ant, '3x1' for Hopper), or give agent_factorization=."
            ) from error
        raise
    env: gym.Env = JointActionWrapper(parallel_env, append_state=True)
    if not inner_horizon:
        env = gym.wrappers.TimeLimit(env, max_episode_steps=int(max_episode_steps))
    return env


def make_halfcheetah_2x3(**kwargs: Any) -> gym.Env:
    """
    2-agent HalfCheetah of the paper's Section 4.5: ``make_mamujoco_env("HalfCheetah", "2x3", **kwargs)``.

    :param kwargs: the arguments of :func:`make_mamujoco_env` other than ``scenario`` and ``agent_conf``
    """
    return _make_paper_task("sb3_adama/HalfCheetah-2x3-v0", kwargs)


def make_ant_4x2(**kwargs: Any) -> gym.Env:
    """
    4-agent Ant of the paper's Section 4.5: ``make_mamujoco_env("Ant", "4x2", **kwargs)``.

    :param kwargs: the arguments of :func:`make_mamujoco_env` other than ``scenario`` and ``agent_conf``
    """
    return _make_paper_task("sb3_adama/Ant-4x2-v0", kwargs)


def _make_paper_task(env_id: str, kwargs: dict[str, Any]) -> gym.Env:
    fixed = {"scenario", "agent_conf"} & set(kwargs)
    if fixed:
        raise ValueError(
            f"{env_id} fixes {sorted(fixed)}; for another robot or split use gym.make({GENERIC_ID!r}, "
            "scenario=..., agent_conf=...)."
        )
    scenario, agent_conf = PAPER_TASKS[env_id]
    return make_mamujoco_env(scenario, agent_conf, **kwargs)


def make_generic(scenario: str | None = None, agent_conf: str | None = None, **kwargs: Any) -> gym.Env:
    """
    Entry point of ``sb3_adama/MaMuJoCo-v0``: any scenario and agent configuration, by keyword.

    :param scenario: see :func:`make_mamujoco_env` (required)
    :param agent_conf: see :func:`make_mamujoco_env` (required; MaMuJoCo's ``None``, one agent, is not offered here)
    :param kwargs: the other arguments of :func:`make_mamujoco_env`
    """
    if scenario is None or agent_conf is None:
        raise ValueError(
            f"{GENERIC_ID} needs the robot and its split, for example "
            f"gym.make({GENERIC_ID!r}, scenario='Hopper', agent_conf='3x1')."
        )
    return make_mamujoco_env(scenario, agent_conf, **kwargs)


# gym.make reads an entry point's metadata to validate the render mode.
for _maker in (make_halfcheetah_2x3, make_ant_4x2, make_generic):
    _maker.metadata = {"render_modes": RENDER_MODES}  # type: ignore[attr-defined]


def register_mamujoco_envs() -> None:
    """
    Register ``sb3_adama/HalfCheetah-2x3-v0``, ``sb3_adama/Ant-4x2-v0`` and ``sb3_adama/MaMuJoCo-v0`` (which takes
    ``scenario=`` and ``agent_conf=``), all made by :func:`make_mamujoco_env`. The entry points are strings, so
    nothing of MuJoCo is imported before an env is made. The envs truncate themselves at MaMuJoCo's horizon of
    1000 steps, so no ``TimeLimit`` is added here; ``gym.make(id, max_episode_steps=T)`` wraps one for a shorter
    horizon (for a longer one, call ``make_mamujoco_env(..., max_episode_steps=T)``). Calling it again does nothing.
    """
    makers = {
        "sb3_adama/HalfCheetah-2x3-v0": "make_halfcheetah_2x3",
        "sb3_adama/Ant-4x2-v0": "make_ant_4x2",
        GENERIC_ID: "make_generic",
    }
    for env_id, maker in makers.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=f"{__name__}:{maker}")


# ---------------------------------------------------------------------------------------------- the paper's settings


TABLE2_ALGOS = ("maddpg", "dop")


def _check_task(covers: str, algo: str, env_id: str) -> None:
    """A clear error unless ``algo`` and ``env_id`` are among those the configs cover (``covers``: who says so)."""
    if algo not in TABLE2_ALGOS:
        raise ValueError(f"{covers} the algorithms {list(TABLE2_ALGOS)}, got {algo!r}.")
    if env_id not in PAPER_TASKS:
        raise ValueError(
            f"{covers} the envs {sorted(PAPER_TASKS)}, got {env_id!r}. They were measured there only; to try them on "
            f"another robot, pass a paper task's settings to the env of your robot (Ant's hold Gaussian action noise "
            f"sized for Ant's 8 joints: rebuild it for yours), for example: "
            f"MADDPG('MlpPolicy', gym.make({GENERIC_ID!r}, scenario='Hopper', agent_conf='3x1'), "
            f"**learning_kwargs('maddpg', 'sb3_adama/HalfCheetah-2x3-v0'))."
        )


@functools.lru_cache(maxsize=None)
def _zoo_entry(algo: str, env_id: str, config: str = "") -> dict[str, Any]:
    """
    A paper task's entry of ``zoo_configs/<algo><config>.yml`` as constructor arguments (``policy`` left out):
    ``config=""`` the paper's Table 2, ``"_mujoco"`` the learning configs. Cached: callers copy what they change.
    """
    from sb3_adama.experiments.config import CONFIG_DIR, load_entry, split_entry

    optional_import("yaml", "mujoco", f"zoo_configs/{algo}{config}.yml")
    kwargs = split_entry(load_entry(CONFIG_DIR / f"{algo}{config}.yml", env_id)).model_kwargs
    del kwargs["policy"]
    return kwargs


def _table2_entry(algo: str, env_id: str) -> dict[str, Any]:
    from sb3_adama.experiments.config import controller_settings

    kwargs = copy.deepcopy(_zoo_entry(algo, env_id))
    adama = dict(controller_settings(kwargs, "adama"))
    kwargs["learning_rate"] = adama.pop("l")  # l, and the initial l_c and l_a_i
    kwargs["lr_controller_kwargs"] = adama  # m, alpha, epsilon
    return kwargs


@functools.lru_cache(maxsize=None)
def _table2() -> dict[str, dict[str, dict[str, Any]]]:
    return {algo: {env_id: _table2_entry(algo, env_id) for env_id in PAPER_TASKS} for algo in TABLE2_ALGOS}


def __getattr__(name: str) -> Any:
    """
    ``TABLE2``: the paper's Table 2 and Section 4.6 as constructor arguments, ``TABLE2[algo][env_id]`` with ``algo``
    in ``("maddpg", "dop")``: ``MADDPG("MlpPolicy", env_id, **TABLE2["maddpg"][env_id])`` is AdaMa on SGD. It is
    read from the rl-zoo configs (``zoo_configs/maddpg.yml``, ``zoo_configs/dop.yml``: the one source) when first
    asked for, so that importing this module needs no YAML reader; every access gives a fresh copy. Use
    :func:`table2_kwargs` for the paper's SGD and RMSprop baselines. The paper gives neither ``learning_starts`` nor
    the RMSprop rates: ``learning_starts`` is the configs' (one batch), and RMSprop gets SGD's rates.
    """
    if name == "TABLE2":
        # A fresh copy at every access: SB3 fills in the dicts it is given (policy_kwargs' agent_layout).
        return copy.deepcopy(_table2())
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


OPTIMIZERS = ("adama", "sgd", "rmsprop")


def table2_kwargs(algo: str, env_id: str, optimizer: str = "adama") -> dict[str, Any]:
    """
    Constructor arguments of one run of the paper's Figure 9.

    ``"adama"``: SGD with AdaMa's rates (l = l_c + ||l_a||; the controller starts at l_c = ||l_a|| = l / 2,
    Section 4.6). ``"sgd"`` and ``"rmsprop"``: fixed rates as Table 2 lists them, l_c = l_a_i = l for every
    actor i (so ``||l_a|| = l sqrt(N)``), with that optimizer.

    :param algo: ``"maddpg"`` or ``"dop"``
    :param env_id: ``"sb3_adama/HalfCheetah-2x3-v0"`` or ``"sb3_adama/Ant-4x2-v0"``
    :param optimizer: ``"adama"``, ``"sgd"`` or ``"rmsprop"``
    :return: a fresh dict (safe to modify)
    """
    _check_task("Table 2 covers", algo, env_id)
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {optimizer!r}.")
    kwargs = _table2_entry(algo, env_id)
    if optimizer == "adama":
        return kwargs
    from sb3_adama.experiments.config import controller_settings

    kwargs["lr_controller"] = "fixed"
    # Table 2's rates as they are, l_c = l_a_i = l: the configs' `fixed` settings (||l_a|| = l sqrt(N)), which
    # leave no rate to a budget (a learning_rate beside them would not be used: the constructor says so).
    kwargs["lr_controller_kwargs"] = dict(controller_settings(_zoo_entry(algo, env_id), "fixed"))
    del kwargs["learning_rate"]
    kwargs["policy_kwargs"]["optimizer_class"] = th.optim.SGD if optimizer == "sgd" else th.optim.RMSprop
    return kwargs


LEARNING_CONTROLLERS = ("adama", "fixed")


def learning_kwargs(algo: str, env_id: str, controller: str = "adama") -> dict[str, Any]:
    """
    Constructor arguments of the MaMuJoCo setting meant to learn to run (beyond the paper), read from
    ``zoo_configs/<algo>_mujoco.yml`` (the one source, which ``python -m sb3_adama.zoo train --conf-file`` and the
    study read too): one gradient step per env step, batch 256, 256x256 networks with Adam, tau = 0.005, 5,000
    uniform warm-up steps; in Ant, TD3's refinements and Gaussian exploration noise (as ``action_noise``).
    ``MADDPG("MlpPolicy", env_id, **learning_kwargs("maddpg", env_id))`` is the package's default controller there.
    Its measured returns are in ``docs/RESULTS.md`` ("Multi-agent MuJoCo that learns"). The configs log the learning
    rates with :class:`~sb3_adama.common.callbacks.LearningRateLogger`: pass it to ``learn(callback=...)``.

    :param algo: ``"maddpg"`` or ``"dop"``
    :param env_id: ``"sb3_adama/HalfCheetah-2x3-v0"`` or ``"sb3_adama/Ant-4x2-v0"``
    :param controller: ``"adama"``, the package's default controller (AdaMa steering Adam, l = 2e-3, ``m="auto"``,
        ``actor_floor=0.5``), or ``"fixed"``, Adam at 1e-3 for the critic and for each actor
    :return: a fresh dict (safe to modify); ``n_timesteps`` (the configs' 3e5) is not a constructor argument and is
        left out
    """
    _check_task("The MaMuJoCo learning configs cover", algo, env_id)
    if controller not in LEARNING_CONTROLLERS:
        raise ValueError(f"controller must be one of {LEARNING_CONTROLLERS}, got {controller!r}.")
    from sb3_adama.experiments.config import with_action_noise

    kwargs = copy.deepcopy(_zoo_entry(algo, env_id, "_mujoco"))
    kwargs["lr_controller"] = controller  # the configs key each controller's settings by its alias
    agents, joints = (int(part) for part in PAPER_TASKS[env_id][1].split("x"))
    return with_action_noise(kwargs, agents * joints)
