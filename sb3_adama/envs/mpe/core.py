"""The batched 2-D world shared by the four MPE scenarios of AdaMa.

Every scenario is one subclass of :class:`BatchedWorld`: a simulator over numpy arrays with a leading
batch dimension (one row per copy of the environment). The PettingZoo face
(:class:`sb3_adama.envs.mpe.parallel.MPEParallelEnv`) is that simulator at batch 1, the SB3 face
(:class:`sb3_adama.envs.mpe.vec_env.MPEVecEnv`) is the same simulator at batch ``n_envs``; neither holds
physics of its own.

The world is kinematic, as the paper reads its actions ("two-dimensional actions in [-1, 1] as physical
velocity"): an action ``a`` is clipped to ``[-1, 1]^2``, scaled to ``a * max_speed`` and, when longer than
that, shortened to norm ``max_speed`` (MPE's speed cap); the agent moves with that velocity for ``dt`` seconds.
There are no collision forces: entities overlap freely, and "touching" means that two centres are closer than
the sum of the two sizes (radii).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium import spaces

from sb3_adama.common.utils import is_integer

# (R, G, B) in [0, 255]; agents cycle through the palette so that agent i and its landmark share a colour.
PALETTE = np.array(
    [
        [66, 99, 216],
        [230, 126, 34],
        [39, 174, 96],
        [142, 68, 173],
        [22, 160, 133],
        [192, 57, 43],
        [241, 196, 15],
        [52, 73, 94],
    ],
    dtype=np.uint8,
)
LANDMARK_COLOR = np.array([90, 90, 90], dtype=np.uint8)
BORDER_COLOR = np.array([40, 40, 40], dtype=np.uint8)


def _check_positive(name: str, value: float) -> None:
    if not value > 0:
        raise ValueError(f"{name} must be a positive number, got {value!r}.")


def _check_count(name: str, value: int, minimum: int) -> None:
    if not is_integer(value) or value < minimum:
        raise ValueError(f"{name} must be an integer of at least {minimum}, got {value!r}.")


class StateBlock:
    """
    A named block of a world's flat state (e.g. ``agent_pos``), read as an array view of it. Assigning to the
    attribute copies into the block, so the state stays one array that observations are computed from.
    """

    def __set_name__(self, owner: type, name: str) -> None:
        self.private_name = "_" + name

    def __get__(self, world: BatchedWorld | None, owner: type | None = None) -> np.ndarray:
        if world is None:
            return self  # type: ignore[return-value]
        return getattr(world, self.private_name)

    def __set__(self, world: BatchedWorld, value: np.ndarray) -> None:
        getattr(world, self.private_name)[...] = value


class BatchedWorld:
    """
    A batch of independent copies of a 2-D MPE world (dt = 0.1), the common core of the four scenarios of
    Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning" (AdaMa, AAMAS 2023), Section 4.1.

    The moving entities are the agents, then the scenario's rule-based entities (the prey in predator-prey).
    The state of all copies is one float64 array, ``flat_state`` of shape ``(n_envs, state_dim)``: the moving
    entities' positions, their velocities, then the landmarks' positions (the global state of :meth:`state`).
    Named views of it are public, for tests and analyses to read and overwrite between steps (in place, or by
    assigning an array of the same shape, which copies into the view):

    - ``agent_pos``, ``agent_vel``: ``(n_envs, n_agents, 2)``, positions and the velocities applied during the
      last step (zero after a reset)
    - ``landmark_pos``: ``(n_envs, n_landmarks, 2)``
    - ``t``: ``(n_envs,)`` int64, steps taken in the current episode of each copy (a separate array)

    :meth:`observations`, :meth:`reward` and :meth:`state` are functions of these arrays only, so a state set by
    hand is observed and rewarded exactly as a simulated one.

    Agent ``i`` observes, in this order: its own velocity (2), its own position (2), each landmark's position
    relative to it in landmark order (2 each), each other agent's position relative to it in agent order
    (2 each), then the scenario's items (:attr:`extra_obs_dim` numbers). Every observation is a difference of
    at most two state entries, so it is computed for all agents and copies as one product with a fixed 0/+-1
    matrix, which is exact (and hence the same at any batch size).

    Each copy draws its initial positions from its own ``np.random.Generator``, seeded through :meth:`reset`,
    so copy ``i`` of a batch seeded with ``seed + i`` replays a batch-1 world seeded with ``seed + i``.

    :param n_envs: number of copies simulated together
    :param n_agents: number of learning agents
    :param n_landmarks: number of landmarks
    :param max_speed: an agent's speed for an action of norm 1 and more (world units per second)
    :param agent_size: radius of an agent, used for touching and drawing
    :param landmark_size: radius of a landmark, used for drawing
    :param horizon: episode length; every episode is truncated, never terminated, after this many steps
    :param spawn_range: entities start uniformly in ``[-spawn_range, spawn_range]^2``
    :param arena_size: if given, positions are kept in ``[-arena_size, arena_size]^2``; the velocity component
        that pushes into a wall is zeroed. ``None`` leaves the plane unbounded, as in MPE.
    :param render_size: side in pixels of the square RGB image returned by :meth:`render`
    :param dt: integration step in seconds
    """

    #: numbers each agent observes after the other agents
    extra_obs_dim: int = 0
    #: rule-based moving entities after the agents (the prey in predator-prey); their start positions are
    #: drawn after the landmarks'

    n_rule_entities: int = 0
    agent_prefix: str = "agent"

    agent_pos = StateBlock()
    agent_vel = StateBlock()
    landmark_pos = StateBlock()

    def __init__(
        self,
        n_envs: int,
        n_agents: int,
        n_landmarks: int,
        max_speed: float,
        agent_size: float,
        landmark_size: float,
        horizon: int,
        spawn_range: float = 1.0,
        arena_size: float | None = None,
        render_size: int = 256,
        dt: float = 0.1,
    ) -> None:
        _check_count("n_envs", n_envs, 1)
        _check_count("n_agents", n_agents, 1)
        _check_count("n_landmarks", n_landmarks, 0)
        _check_count("horizon", horizon, 1)
        _check_count("render_size", render_size, 16)
        for name, value in [
            ("max_speed", max_speed),
            ("agent_size", agent_size),
            ("landmark_size", landmark_size),
            ("spawn_range", spawn_range),
            ("dt", dt),
        ]:
            _check_positive(name, value)
        if arena_size is not None:
            _check_positive("arena_size", arena_size)
            if spawn_range > arena_size:
                raise ValueError(
                    f"spawn_range ({spawn_range}) must not exceed arena_size ({arena_size}): "
                    "entities would start outside the arena."
                )
        self.n_envs = int(n_envs)
        self.n_agents = n = int(n_agents)
        self.n_landmarks = n_landmarks = int(n_landmarks)
        self.max_speed = float(max_speed)
        self.agent_size = float(agent_size)
        self.landmark_size = float(landmark_size)
        self.horizon = int(horizon)
        self.spawn_range = float(spawn_range)
        self.arena_size = None if arena_size is None else float(arena_size)
        self.render_size = int(render_size)
        self.dt = float(dt)

        self.agents = [f"{self.agent_prefix}_{i}" for i in range(n)]
        self.obs_dim = 4 + 2 * n_landmarks + 2 * (n - 1) + self.extra_obs_dim
        self.action_dim = 2
        self.n_movers = movers = n + self.n_rule_entities
        self.state_dim = 4 * movers + 2 * n_landmarks
        # Where blocks start in a row of flat_state.
        self._pos_offset, self._vel_offset, self._landmark_offset = 0, 2 * movers, 4 * movers

        self.flat_state = np.zeros((self.n_envs, self.state_dim))
        self._bind_views()
        self.t = np.zeros(self.n_envs, dtype=np.int64)
        self.rngs: list[np.random.Generator | None] = [None] * self.n_envs
        self._rows = np.arange(self.n_envs)

        self.observation_matrix = self._build_observation_matrix()
        self._joint_matrices: dict[bool, np.ndarray] = {
            False: self.observation_matrix,
            True: np.concatenate([self.observation_matrix, np.eye(self.state_dim)], axis=1),
        }

        # Built once: spaces are compared by identity in PettingZoo's API test and cost ~50 us to build.
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        self.state_space = spaces.Box(-np.inf, np.inf, (self.state_dim,), np.float32)

    def _bind_views(self) -> None:
        """Make the named blocks views of ``flat_state`` (the scenario adds its own after calling this)."""
        n, movers, batch = self.n_agents, self.n_movers, self.n_envs
        self._mover_pos = self.flat_state[:, self._pos_offset : self._vel_offset].reshape(batch, movers, 2)
        self._mover_vel = self.flat_state[:, self._vel_offset : self._landmark_offset].reshape(batch, movers, 2)
        self._agent_pos, self._agent_vel = self._mover_pos[:, :n], self._mover_vel[:, :n]
        self._landmark_pos = self.flat_state[:, self._landmark_offset :].reshape(batch, self.n_landmarks, 2)
        # Scratch for a step's velocities, and its agents' and rule-based entities' parts.
        self._step_vel = np.zeros((batch, movers, 2))
        self._agent_step_vel, self._rule_step_vel = self._step_vel[:, :n], self._step_vel[:, n:]

    def __setstate__(self, state: dict) -> None:
        # Pickling (and deepcopy) turns views into separate arrays: make them views of the new arrays again.
        self.__dict__.update(state)
        self._bind_views()

    def _build_observation_matrix(self) -> np.ndarray:
        """``(state_dim, n_agents * obs_dim)``: a row of flat_state times it is the agents' observations, joined."""
        n = self.n_agents
        matrix = np.zeros((self.state_dim, n, self.obs_dim))
        for i in range(n):
            own = self.pos_index(i)
            for c in range(2):
                matrix[self.vel_index(i) + c, i, c] = 1.0
                matrix[own + c, i, 2 + c] = 1.0
            column = 4
            targets = [self._landmark_offset + 2 * k for k in range(self.n_landmarks)]
            targets += [self.pos_index(j) for j in range(n) if j != i]
            for target in targets:
                for c in range(2):
                    matrix[target + c, i, column + c] = 1.0
                    matrix[own + c, i, column + c] = -1.0
                column += 2
            self._extra_observation_columns(matrix[:, i, column:], own)
        return matrix.reshape(self.state_dim, n * self.obs_dim)

    def pos_index(self, mover: int) -> int:
        """:return: where moving entity ``mover``'s x position is in a row of ``flat_state`` (y follows)"""
        return self._pos_offset + 2 * mover

    def vel_index(self, mover: int) -> int:
        """:return: where moving entity ``mover``'s x velocity is in a row of ``flat_state`` (y follows)"""
        return self._vel_offset + 2 * mover

    def _extra_observation_columns(self, columns: np.ndarray, own: int) -> None:
        """
        Fill the scenario's observation columns of one agent (``(state_dim, extra_obs_dim)``, zero on entry) with
        0/+-1 entries; ``own`` is the index of that agent's x position in a row of flat_state.
        """

    # ------------------------------------------------------------------ episode control

    def reset(
        self, indices: Sequence[int] | np.ndarray | None = None, seeds: Sequence[int | None] | None = None
    ) -> None:
        """
        Start a new episode in some copies.

        :param indices: the copies to reset, all of them when ``None``
        :param seeds: one seed (or ``None``) per reset copy. A seed re-creates that copy's generator; ``None``
            continues its stream (or seeds it from OS entropy the first time).
        """
        rows = self._rows if indices is None else np.asarray(indices, dtype=np.intp).reshape(-1)
        if seeds is not None and len(seeds) != len(rows):
            raise ValueError(f"Got {len(seeds)} seeds for {len(rows)} copies to reset; pass one seed per copy.")
        n, n_landmarks = self.n_agents, self.n_landmarks
        n_entities = n + n_landmarks + self.n_rule_entities
        unit = np.empty((len(rows), n_entities, 2))
        for k, i in enumerate(rows):
            seed = None if seeds is None else seeds[k]
            if seed is not None or self.rngs[i] is None:
                self.rngs[i] = np.random.default_rng(seed)
            # One draw per copy from its own generator: copy i replays a batch-1 world seeded alike.
            self.rngs[i].random(out=unit[k])
        xy = unit * (2.0 * self.spawn_range) - self.spawn_range
        where = slice(None) if indices is None else rows
        # Agents, landmarks, then rule-based entities: the order of the draws.
        self._agent_pos[where] = xy[:, :n]
        self._landmark_pos[where] = xy[:, n : n + n_landmarks]
        self._mover_pos[where, n:] = xy[:, n + n_landmarks :]
        self._mover_vel[where] = 0.0
        self.t[where] = 0

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        Advance every copy by ``dt``.

        :param actions: ``(n_envs, n_agents, 2)`` actions in ``[-1, 1]`` (clipped if outside; an action longer than
            1 moves at ``max_speed`` in its direction)
        :return: the team reward of each copy on the post-step state, ``(n_envs,)`` float64, and whether each
            copy reached the horizon, ``(n_envs,)`` bool
        """
        # float64 first, so that float32 and float64 actions (the two faces) give bit-identical trajectories.
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != self._agent_pos.shape:
            raise ValueError(
                f"Expected actions of shape {self._agent_pos.shape} (copies, agents, 2), got {actions.shape}."
            )
        clipped = np.maximum(actions, -1.0)
        np.minimum(clipped, 1.0, out=clipped)
        # Capping the norm, as MPE's max_speed does: a diagonal action must not make an agent faster than
        # max_speed (predator-prey relies on every predator being slower than the prey).
        speed = self.max_speed / np.maximum(np.hypot(clipped[..., 0], clipped[..., 1]), 1.0)
        vel = self._step_vel
        np.multiply(clipped, speed[..., None], out=self._agent_step_vel)
        if self.n_rule_entities:
            # They act on the same (pre-step) state as the agents.
            self._rule_velocities(self._rule_step_vel)
        # Every moving entity in one update (and one bounds check).
        self._mover_pos += vel * self.dt
        if self.arena_size is not None:
            self._keep_inside(self._mover_pos, vel)
        self._mover_vel[...] = vel
        self.t += 1
        return self.reward(), self.t >= self.horizon

    # ------------------------------------------------------------------ what the agents see and get

    def joint_observations(self, indices: np.ndarray | None = None, append_state: bool = False) -> np.ndarray:
        """
        :param indices: the copies to observe, all of them when ``None``
        :param append_state: append the global state after the agents' observations
        :return: ``(len(indices), n_agents * obs_dim [+ state_dim])`` float32, the agents' observations
            concatenated in agent order, a fresh array
        """
        flat = self.flat_state if indices is None else self.flat_state[indices]
        return (flat @ self._joint_matrices[append_state]).astype(np.float32)

    def observations(self, indices: np.ndarray | None = None) -> np.ndarray:
        """
        :param indices: the copies to observe, all of them when ``None``
        :return: ``(len(indices), n_agents, obs_dim)`` float32, a fresh array
        """
        joint = self.joint_observations(indices)
        return joint.reshape(len(joint), self.n_agents, self.obs_dim)

    def reward(self) -> np.ndarray:
        """:return: the team reward of each copy on the current state, ``(n_envs,)`` float64"""
        raise NotImplementedError

    def state(self, indices: np.ndarray | None = None) -> np.ndarray:
        """
        The global state: the moving entities' positions (agents then rule-based entities), their velocities,
        then the landmarks' positions, each flattened in entity order (``flat_state`` as float32).

        :param indices: the copies, all of them when ``None``
        :return: ``(len(indices), state_dim)`` float32
        """
        return (self.flat_state if indices is None else self.flat_state[indices]).astype(np.float32)

    # ------------------------------------------------------------------ scenario hooks

    def _rule_velocities(self, out: np.ndarray) -> None:
        """Write the rule-based entities' velocities, decided on the pre-step state, into ``out`` (n_envs, k, 2)."""
        raise NotImplementedError

    def _keep_inside(self, pos: np.ndarray, vel: np.ndarray) -> None:
        # Unconditional (no `if outside.any()`): a branch on a reduction costs more than the clip at small batches.
        limit = self.arena_size
        outside = np.abs(pos) > limit
        np.minimum(pos, limit, out=pos)
        np.maximum(pos, -limit, out=pos)
        np.copyto(vel, 0.0, where=outside)

    # ------------------------------------------------------------------ rendering

    def _render_items(self, index: int) -> list[tuple[np.ndarray, float, np.ndarray]]:
        """What to draw for copy ``index``, back to front: ``(xy, radius, rgb)`` triples."""
        items = [(xy, self.landmark_size, LANDMARK_COLOR) for xy in self._landmark_pos[index]]
        items += [
            (xy, self.agent_size, PALETTE[i % len(PALETTE)]) for i, xy in enumerate(self._agent_pos[index])
        ]
        return items

    @property
    def view_radius(self) -> float:
        """Half the side of the square of the world that :meth:`render` shows, centred on the origin."""
        return 1.25 * max(self.spawn_range, self.arena_size or 0.0)

    def render(self, index: int = 0) -> np.ndarray:
        """
        Draw copy ``index`` with numpy only (no display, no plotting library): landmarks, agents and the
        scenario's items as filled discs on white, the arena's walls (if bounded) as a dark square.

        :param index: the copy to draw
        :return: ``(render_size, render_size, 3)`` uint8 RGB image, y pointing up
        """
        size = self.render_size
        view = self.view_radius
        scale = size / (2.0 * view)
        image = np.full((size, size, 3), 255, dtype=np.uint8)
        centers = np.arange(size) + 0.5
        if self.arena_size is not None:
            lo = int(round((view - self.arena_size) * scale))
            hi = int(round((view + self.arena_size) * scale)) - 1
            image[lo : hi + 1, [lo, hi]] = BORDER_COLOR
            image[[lo, hi], lo : hi + 1] = BORDER_COLOR
        for xy, radius, color in self._render_items(index):
            cx, cy = (xy[0] + view) * scale, (view - xy[1]) * scale
            r = max(radius * scale, 1.5)
            x0, x1 = max(int(cx - r), 0), min(int(cx + r) + 1, size)
            y0, y1 = max(int(cy - r), 0), min(int(cy + r) + 1, size)
            if x0 >= x1 or y0 >= y1:
                continue  # outside the view
            disc = (centers[None, x0:x1] - cx) ** 2 + (centers[y0:y1, None] - cy) ** 2 <= r * r
            image[y0:y1, x0:x1][disc] = color
        return image
