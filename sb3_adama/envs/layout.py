"""How a joint observation and a joint action are laid out across agents.

Every joint interface of the package (``JointActionWrapper``, the batched MPE vector envs) exposes
an ``agent_layout`` attribute built by :func:`make_agent_layout`. MADDPG reads it to build one actor per
agent and a joint critic, and stores it in the policy's constructor parameters so that a saved model
can be loaded without an environment.
"""

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

AgentLayout = dict[str, Any]


def make_agent_layout(
    agents: Sequence[str],
    obs_dims: Sequence[int],
    action_dims: Sequence[int],
    state_dim: int | None = None,
    action_shapes: Sequence[Sequence[int]] | None = None,
    action_dtypes: Sequence[Any] | None = None,
    action_bounds: Sequence[tuple[Any, Any]] | None = None,
) -> AgentLayout:
    """
    Describe a joint observation ``[o_1, ..., o_N, (state)]`` and a joint action ``[a_1, ..., a_N]``.

    :param agents: the agents' names, in the order of the joint vectors
    :param obs_dims: each agent's (flat) observation size
    :param action_dims: each agent's (flat) action size
    :param state_dim: size of a global state appended after the agents' observations, or ``None``.
        When given, the critic sees that state; otherwise it sees the concatenated observations.
    :param action_shapes: each agent's action shape in its own env, when they are not all flat: an agent of a
        ``Box((2, 2))`` action gets its action back in that shape from ``MADDPG.predict`` of an observation dict
    :param action_dtypes: each agent's action dtype in its own env, for the same purpose (float32 when not given)
    :param action_bounds: each agent's action box bounds ``(low, high)`` in its own dtype: kept (as flat lists)
        only when some agent's dtype is not float32, whose bounds the float32 joint action box rounds, so that
        ``MADDPG.predict`` of an observation dict can clip such an agent's action to its own box
    :return: a plain dict (JSON-stable, as SB3 saves it) with ``agents`` (list of str), ``obs_slices`` and
        ``action_slices`` (lists of ``[start, stop]`` pairs, one per agent) and ``critic_obs_slice`` (one
        ``[start, stop]`` pair), ``action_shapes`` (lists) only when some agent's action is not flat, and
        ``action_dtypes`` (names, such as ``"float64"``) and ``action_bounds`` (``[low, high]`` flat lists per
        agent) only when some agent's is not float32
    """
    if not (len(agents) == len(obs_dims) == len(action_dims)) or len(agents) == 0:
        raise ValueError(
            f"Need one observation size and one action size per agent, got {len(agents)} agents, "
            f"{len(obs_dims)} observation sizes and {len(action_dims)} action sizes."
        )
    obs_slices, action_slices = [], []
    start = 0
    for dim in obs_dims:
        obs_slices.append([start, start + int(dim)])
        start += int(dim)
    n_obs = start
    start = 0
    for dim in action_dims:
        action_slices.append([start, start + int(dim)])
        start += int(dim)
    critic_obs_slice = [0, n_obs] if state_dim is None else [n_obs, n_obs + int(state_dim)]
    layout = {
        "agents": [str(agent) for agent in agents],
        "obs_slices": obs_slices,
        "action_slices": action_slices,
        "critic_obs_slice": critic_obs_slice,
    }
    if action_shapes is not None:
        shapes = [[int(n) for n in shape] for shape in action_shapes]
        check_action_shapes(shapes, action_slices)
        if any(len(shape) != 1 for shape in shapes):
            layout["action_shapes"] = shapes
    if action_dtypes is not None:
        names = [np.dtype(dtype).name for dtype in action_dtypes]
        if len(names) != len(action_slices):
            raise ValueError(f"Need one action dtype per agent, got {len(names)} for {len(action_slices)} agents.")
        if any(name != "float32" for name in names):
            layout["action_dtypes"] = names
            if action_bounds is not None:
                if len(action_bounds) != len(action_slices):
                    raise ValueError(
                        f"Need one (low, high) per agent, got {len(action_bounds)} for {len(action_slices)} agents."
                    )
                layout["action_bounds"] = [
                    [np.ravel(low).astype(np.float64).tolist(), np.ravel(high).astype(np.float64).tolist()]
                    for low, high in action_bounds
                ]
    return layout


def check_action_shapes(shapes: Sequence[Sequence[int]], action_slices: Sequence[Sequence[int]]) -> None:
    """Each agent's action shape must hold as many entries as its slice of the joint action."""
    if len(shapes) != len(action_slices) or any(
        math.prod(shape) != stop - start for shape, (start, stop) in zip(shapes, action_slices)
    ):
        raise ValueError(f"action_shapes {list(shapes)} do not fit the action slices {list(action_slices)}.")


def single_agent_layout(obs_dim: int, action_dim: int) -> AgentLayout:
    """The layout of a plain (single-agent) Gymnasium env: MADDPG then reduces to DDPG."""
    return make_agent_layout(["agent_0"], [obs_dim], [action_dim])


def uncovered(slices: Sequence[Sequence[int]], size: int) -> list[list[int]]:
    """The ``[start, stop)`` runs of ``range(size)`` that none of ``slices`` covers (slices may overlap)."""
    gaps, reached = [], 0
    for start, stop in sorted(slices):
        if start > reached:
            gaps.append([reached, start])
        reached = max(reached, stop)
    if reached < size:
        gaps.append([reached, size])
    return gaps


def unread_entries(layout: AgentLayout, obs_size: int) -> list[list[int]]:
    """The runs of a joint observation of ``obs_size`` entries that neither an actor nor the critic reads."""
    return uncovered([*layout["obs_slices"], layout["critic_obs_slice"]], obs_size)


_LAYOUT_PARTS = (
    ("agents", "agents"),
    ("obs_slices", "observation slices"),
    ("action_slices", "action slices"),
    ("critic_obs_slice", "critic's observation slice"),
    ("action_shapes", "action shapes"),
)


def layout_difference(expected: AgentLayout, found: AgentLayout) -> str | None:
    """What differs between two layouts, in words (the first part that does), or ``None`` when they agree."""

    def plain(value: Any) -> Any:  # tuples and lists alike, as a saved layout comes back with lists
        return [plain(item) for item in value] if isinstance(value, (list, tuple)) else value

    for key, name in _LAYOUT_PARTS:
        if plain(expected.get(key)) != plain(found.get(key)):
            return f"{name} {expected.get(key)} (the model's) against {found.get(key)} (the env's)"
    return None
