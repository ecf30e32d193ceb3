"""
Learning-rate controllers: the critic's rate ``l_c`` and the actors' rates ``l_a``, one update per gradient step.

AdaMa is Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning", AAMAS 2023, Section 3
and Algorithm 1. A controller is plain arithmetic on a few numbers (python floats and one numpy array), so it
pickles with the model, is tested without an environment and never touches torch. The algorithm measures the
contributions the controller declares it needs (``needs_critic_contribution``, ``needs_actor_contributions``,
``order``, ``direction``), calls :meth:`LRController.step` once per gradient step before the parameter
updates, then reads :attr:`LRController.critic_lr` and :attr:`LRController.actor_lrs`.
"""

import math
from typing import Any, ClassVar

import numpy as np

__all__ = ["LR_CONTROLLER_ALIASES", "AdaMa", "FixedLR", "LRController", "make_lr_controller"]

ORDERS = (1, 2, "lookahead")
DIRECTIONS = ("optimizer", "gradient")


def _is_real_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _positive_float(name: str, value: Any) -> float:
    if not _is_real_number(value) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}.")
    return float(value)


def _unit(vector: np.ndarray) -> np.ndarray | None:
    """``vector / ||vector||``, scaled first by the largest entry so the norm cannot overflow or underflow."""
    if not np.all(np.isfinite(vector)):
        return None
    scale = np.max(np.abs(vector))
    if scale == 0:
        return None
    scaled = vector / scale
    return scaled / np.linalg.norm(scaled)


class LRController:
    """
    Base class of the learning-rate controllers: holds ``critic_lr`` and ``actor_lrs`` and updates them from the
    contributions of the critic's and actors' updates to the change of Q-value.

    Subclasses set the class attributes saying which contributions they need and implement
    ``_initial_rates`` (called by the first :meth:`setup`) and ``_update`` (called by :meth:`step`).

    :cvar needs_critic_contribution: whether :meth:`step` needs ``critic_contribution`` (else it gets ``None``)
    :cvar needs_actor_contributions: whether :meth:`step` needs ``actor_contributions`` (else it gets ``None``)
    :cvar order: which actor contribution it wants: ``1`` (eq. 1), ``2`` (eq. 3) or ``"lookahead"``
    :cvar direction: ``"optimizer"`` to measure contributions along the optimizer's update direction,
        ``"gradient"`` along the raw gradient (the paper's formulas, exact for plain SGD either way)
    """

    _state_version: ClassVar[int] = 1
    needs_critic_contribution: bool = False
    needs_actor_contributions: bool = False
    order: int | str = 1
    direction: str = "optimizer"

    def __init__(self) -> None:
        self.n_agents: int | None = None
        self.n_updates = 0
        self.critic_lr: float = 0.0
        # None until setup() knows the number of agents.
        self.actor_lrs: np.ndarray | None = None
        self.critic_contribution: float | None = None
        self.actor_contributions: np.ndarray | None = None

    @property
    def actor_lr_norm(self) -> float:
        """The magnitude ``||l_a||`` of the vector of actor learning rates."""
        if self.actor_lrs is None:
            raise RuntimeError(f"{type(self).__name__}.setup(n_agents) must be called before reading actor_lr_norm.")
        return float(np.linalg.norm(self.actor_lrs))

    def setup(self, n_agents: int) -> None:
        """
        Set the number of agents and the initial rates. A second call with the same number keeps the state
        (loading a model rebuilds it and calls ``setup`` again); a different number raises ``ValueError``.

        :param n_agents: number of actors, in the order of ``actor_lrs``
        """
        if not isinstance(n_agents, (int, np.integer)) or isinstance(n_agents, bool) or n_agents < 1:
            raise ValueError(f"n_agents must be an integer >= 1, got {n_agents!r}.")
        n_agents = int(n_agents)
        if self.n_agents is None:
            self.n_agents = n_agents
            self._initial_rates()
        elif n_agents != self.n_agents:
            raise ValueError(
                f"This {type(self).__name__} was set up for {self.n_agents} agents and cannot be reused for "
                f"{n_agents}: create a new controller for the new number of agents."
            )

    def step(self, critic_contribution: float | None, actor_contributions: np.ndarray | None) -> None:
        """
        Update the rates once, before this gradient step's parameter updates.

        :param critic_contribution: the critic's contribution ``|<dδ/dφ, dJ/dφ>|`` to the change of Q-value
            (eq. 2), or ``None`` when ``needs_critic_contribution`` is False
        :param actor_contributions: the actors' contributions ``d``, shape ``(n_agents,)`` in agent order
            (eq. 1 or 3, as ``order`` says), or ``None`` when ``needs_actor_contributions`` is False
        """
        if self.n_agents is None:
            raise RuntimeError(f"{type(self).__name__}.setup(n_agents) must be called before step().")
        if critic_contribution is None:
            if self.needs_critic_contribution:
                raise ValueError(f"{self!r} needs the critic contribution, got None.")
        else:
            critic_contribution = float(critic_contribution)
        if actor_contributions is None:
            if self.needs_actor_contributions:
                raise ValueError(f"{self!r} needs the actor contributions, got None.")
        else:
            actor_contributions = np.array(actor_contributions, dtype=np.float64).reshape(-1)
            if actor_contributions.shape != (self.n_agents,):
                raise ValueError(
                    f"actor_contributions must hold one value per agent, shape ({self.n_agents},), "
                    f"got shape {actor_contributions.shape}."
                )
        self.critic_contribution = critic_contribution
        self.actor_contributions = actor_contributions
        self._update(critic_contribution, actor_contributions)
        self.n_updates += 1

    def _initial_rates(self) -> None:
        raise NotImplementedError

    def _update(self, critic_contribution: float | None, actor_contributions: np.ndarray | None) -> None:
        raise NotImplementedError

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_state_version": self._state_version}

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        version = state.pop("_state_version", None)
        if version != self._state_version:
            raise ValueError(
                f"Cannot restore a {type(self).__name__} saved with state version {version!r}: this version of "
                f"sb3-adama reads version {self._state_version}. Load it with the sb3-adama version that saved it."
            )
        self.__dict__.update(state)


class FixedLR(LRController):
    """
    The paper's "Fixed lr" baseline (Jiang & Lu, AAMAS 2023, Section 4): constant rates, every actor at
    ``||l_a|| / sqrt(N)``. It needs no contribution, so it costs nothing per step.

    :param critic_lr: the critic's learning rate ``l_c``
    :param actor_lr_norm: the magnitude ``||l_a||`` of the actors' learning-rate vector
    """

    def __init__(self, critic_lr: float, actor_lr_norm: float) -> None:
        super().__init__()
        self.critic_lr = _positive_float("critic_lr", critic_lr)
        self.fixed_actor_lr_norm = _positive_float("actor_lr_norm", actor_lr_norm)

    def _initial_rates(self) -> None:
        self.actor_lrs = np.full(self.n_agents, self.fixed_actor_lr_norm / math.sqrt(self.n_agents))

    def _update(self, critic_contribution: float | None, actor_contributions: np.ndarray | None) -> None:
        pass

    def __repr__(self) -> str:
        return f"FixedLR(critic_lr={self.critic_lr!r}, actor_lr_norm={self.fixed_actor_lr_norm!r})"


class AdaMa(LRController):
    """
    AdaMa: adaptive learning rates for multi-agent actor-critic
    (Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning", AAMAS 2023).

    Per gradient step, eq. (2) first moves the critic's rate toward ``l * clip(c / m, ε, 1 - ε)`` and gives the
    actors the rest of the budget, ``η = l - l_c``; then eq. (1) (first order) or (3) (second order) turns the
    actors' rate vector toward the actors' contributions ``d`` and rescales it to ``||l_a|| = η``.
    Initially ``l_c = ||l_a|| = l / 2`` and every actor has ``||l_a|| / sqrt(N)`` (Section 4.6).

    Safeguards, so that no rate is ever negative, NaN or infinite whatever the gradients do:

    - the critic contribution is used in absolute value (eq. 2 uses ``|<dδ/dφ, dJ/dφ>|``); a non-finite one
      leaves ``l_c`` unchanged (``η`` is still ``l - l_c``), and is not recorded by ``m="auto"``;
    - a ``d`` with a non-finite entry, or ``||d|| = 0``, leaves the direction of ``l_a`` unchanged: only the
      rescaling to ``η`` applies;
    - negative entries of ``l_a`` (possible with order 2, and with optimizer-aware contributions, whose
      entries can be negative) are clipped to 0 before rescaling;
    - an all-zero ``l_a`` falls back to the uniform direction, every actor at ``η / sqrt(N)``.

    Since ``l_c`` is a convex combination of ``l / 2`` and values in ``[l ε, l (1 - ε)]``, ``η`` stays in
    ``[l ε, l (1 - ε)]``, strictly positive.

    :param l: the total learning-rate budget ``l = l_c + ||l_a||`` of eq. (2)
    :param m: the critic contribution at which ``l_c = l / 2`` (eq. 2), a number > 0, or ``"auto"``: keep the
        initial rates for the first ``auto_m_updates`` steps while recording the critic contribution, then set
        ``m`` to the mean of the finite recorded values and start adapting (it automates Section 4.4.1's advice).
        If that mean is not positive (every contribution was zero or non-finite), keep the initial rates and go on
        recording until the running mean of all finite values so far is positive. The chosen value is the
        attribute ``m`` (``None`` until chosen), saved with the controller. Unused when ``adapt_magnitude=False``.
    :param alpha: soft-update coefficient of eqs. (1)-(3), in [0, 1)
    :param epsilon: clip bound of eq. (2), in (0, 0.5): ``l_c`` stays within ``[l ε, l (1 - ε)]``
    :param order: which actor contribution ``d`` to follow: ``1`` (eq. 1, ``||dJ/dθ_i||²``), ``2`` (eq. 3,
        with the pairwise second-order term) or ``"lookahead"`` (the derivative of the Q gain through the critic,
        with the actors' step linearised)
    :param adapt_direction: adapt the direction of ``l_a`` (eq. 1 or 3); False gives the paper's ablation
        "Adaptive l_c and ||l_a||", every actor at ``η / sqrt(N)``
    :param adapt_magnitude: adapt ``l_c`` and ``||l_a||`` (eq. 2); False gives the paper's ablation
        "Adaptive l_a direction", with ``l_c = critic_lr`` and ``||l_a|| = actor_lr_norm`` fixed
    :param critic_lr: the fixed critic rate, required with ``adapt_magnitude=False`` and only then
    :param actor_lr_norm: the fixed ``||l_a||``, required with ``adapt_magnitude=False`` and only then
    :param direction: ``"optimizer"`` to measure contributions along the optimizer's update direction (for
        plain SGD it is the paper's formulas), ``"gradient"`` to use the gradient whatever the optimizer
    :param auto_m_updates: number ``K`` of steps over which ``m="auto"`` averages the critic contribution
    """

    def __init__(
        self,
        l: float = 1e-2,  # noqa: E741 (the paper's name)
        m: float | str = "auto",
        alpha: float = 0.99,
        epsilon: float = 0.1,
        order: int | str = 1,
        adapt_direction: bool = True,
        adapt_magnitude: bool = True,
        critic_lr: float | None = None,
        actor_lr_norm: float | None = None,
        direction: str = "optimizer",
        auto_m_updates: int = 100,
    ) -> None:
        super().__init__()
        self.l = _positive_float("l", l)
        if not isinstance(m, str):
            self.m: float | None = _positive_float("m", m)
            self.auto_m = False
        elif m == "auto":
            self.m = None
            self.auto_m = True
        else:
            raise ValueError(f'm must be a finite number > 0 or "auto", got {m!r}.')
        if not _is_real_number(alpha) or not 0 <= alpha < 1:
            raise ValueError(f"alpha must be in [0, 1), got {alpha!r}.")
        if not _is_real_number(epsilon) or not 0 < epsilon < 0.5:
            raise ValueError(f"epsilon must be in (0, 0.5), got {epsilon!r}.")
        if not any(order == allowed and type(order) is type(allowed) for allowed in ORDERS):
            raise ValueError(f"order must be one of {ORDERS}, got {order!r}.")
        if direction not in DIRECTIONS:
            raise ValueError(f"direction must be one of {DIRECTIONS}, got {direction!r}.")
        if not isinstance(auto_m_updates, (int, np.integer)) or isinstance(auto_m_updates, bool) or auto_m_updates < 1:
            raise ValueError(f"auto_m_updates must be an integer >= 1, got {auto_m_updates!r}.")
        if not adapt_direction and not adapt_magnitude:
            raise ValueError(
                "AdaMa with adapt_direction=False and adapt_magnitude=False adapts nothing: use "
                "FixedLR(critic_lr, actor_lr_norm) (alias 'fixed') for fixed learning rates."
            )
        if adapt_magnitude:
            if critic_lr is not None or actor_lr_norm is not None:
                raise ValueError(
                    "critic_lr and actor_lr_norm are the fixed rates of adapt_magnitude=False; with "
                    "adapt_magnitude=True the rates start at l / 2 and adapt: leave them None."
                )
            self.fixed_critic_lr: float | None = None
            self.fixed_actor_lr_norm: float | None = None
        else:
            if critic_lr is None or actor_lr_norm is None:
                raise ValueError(
                    "AdaMa(adapt_magnitude=False) keeps l_c and ||l_a|| fixed: give both critic_lr and actor_lr_norm."
                )
            self.fixed_critic_lr = _positive_float("critic_lr", critic_lr)
            self.fixed_actor_lr_norm = _positive_float("actor_lr_norm", actor_lr_norm)
        self.alpha = float(alpha)
        self.epsilon = float(epsilon)
        self.order = order
        self.direction = direction
        self.adapt_direction = bool(adapt_direction)
        self.adapt_magnitude = bool(adapt_magnitude)
        self.auto_m_updates = int(auto_m_updates)
        self.critic_lr = self.l / 2 if adapt_magnitude else self.fixed_critic_lr
        # m="auto" only matters where m does, in eq. (2).
        self.needs_critic_contribution = self.adapt_magnitude
        self.needs_actor_contributions = self.adapt_direction
        # Running mean of the finite critic contributions seen while m="auto" is choosing m.
        self._auto_m_mean = 0.0
        self._auto_m_count = 0

    @property
    def choosing_m(self) -> bool:
        """True while ``m="auto"`` keeps the initial rates and records the critic contribution."""
        return self.adapt_magnitude and self.m is None

    def _initial_rates(self) -> None:
        if self.adapt_magnitude:
            # Section 4.6: l_c = ||l_a||, so both are l / 2 by eq. (2).
            self.critic_lr = self.l / 2
            actor_lr_norm = self.l / 2
        else:
            self.critic_lr = self.fixed_critic_lr
            actor_lr_norm = self.fixed_actor_lr_norm
        self.actor_lrs = np.full(self.n_agents, actor_lr_norm / math.sqrt(self.n_agents))

    def _update(self, critic_contribution: float | None, actor_contributions: np.ndarray | None) -> None:
        if self.choosing_m:
            self._record_for_m(critic_contribution)
            return

        if self.adapt_magnitude:
            if math.isfinite(critic_contribution):
                # eq. (2): l_c <- α l_c + (1 - α) l clip(|c| / m, ε, 1 - ε)
                target = min(max(abs(critic_contribution) / self.m, self.epsilon), 1 - self.epsilon)
                self.critic_lr = self.alpha * self.critic_lr + (1 - self.alpha) * self.l * target
            # eq. (2): η = l - l_c
            eta = self.l - self.critic_lr
        else:
            eta = self.fixed_actor_lr_norm

        if not self.adapt_direction:
            self.actor_lrs = np.full(self.n_agents, eta / math.sqrt(self.n_agents))
            return

        actor_lrs = self.actor_lrs
        d_direction = _unit(actor_contributions)
        if d_direction is not None:
            # eq. (1) / (3), first line: l_a <- α l_a + (1 - α) η d / ||d||
            actor_lrs = self.alpha * actor_lrs + (1 - self.alpha) * eta * d_direction
        # A negative rate would step an actor against its own objective.
        lr_direction = _unit(np.maximum(actor_lrs, 0.0))
        if lr_direction is None:
            lr_direction = np.full(self.n_agents, 1 / math.sqrt(self.n_agents))
        # eq. (1) / (3), second line: l_a <- l_a η / ||l_a||
        self.actor_lrs = eta * lr_direction

    def _record_for_m(self, critic_contribution: float) -> None:
        if math.isfinite(critic_contribution):
            self._auto_m_count += 1
            # Incremental mean: cannot overflow, unlike a running sum of huge values.
            self._auto_m_mean += (abs(critic_contribution) - self._auto_m_mean) / self._auto_m_count
        if self.n_updates + 1 >= self.auto_m_updates and self._auto_m_mean > 0:
            self.m = self._auto_m_mean

    def __repr__(self) -> str:
        m = "auto" if self.auto_m else self.m
        text = f"AdaMa(l={self.l!r}, m={m!r}, alpha={self.alpha!r}, epsilon={self.epsilon!r}, order={self.order!r}"
        if not self.adapt_direction:
            text += ", adapt_direction=False"
        if not self.adapt_magnitude:
            text += (
                f", adapt_magnitude=False, critic_lr={self.fixed_critic_lr!r}, "
                f"actor_lr_norm={self.fixed_actor_lr_norm!r}"
            )
        return text + f", direction={self.direction!r})"


LR_CONTROLLER_ALIASES = ("adama", "fixed", "adaptive_direction", "adaptive_magnitude")


def make_lr_controller(
    lr_controller: str | LRController,
    lr_controller_kwargs: dict[str, Any] | None,
    default_l: float,
) -> LRController:
    """
    Build the controller named in a config, or pass an instance through.

    Aliases: ``"adama"`` (:class:`AdaMa`), ``"fixed"`` (:class:`FixedLR`), ``"adaptive_direction"`` (AdaMa with
    ``adapt_magnitude=False``, the paper's "Adaptive l_a direction") and ``"adaptive_magnitude"`` (AdaMa with
    ``adapt_direction=False``, the paper's "Adaptive l_c and ||l_a||").

    :param lr_controller: an alias or a controller instance (returned as is)
    :param lr_controller_kwargs: keyword arguments of the aliased class; must be None or empty with an instance.
        Or a mapping from aliases to such keyword arguments, of which the chosen alias's apply: one config then holds
        the settings of several controllers (``{"adama": {"m": 10}, "fixed": {"critic_lr": 8e-3, ...}}``), and
        changing ``lr_controller`` alone switches between them.
    :param default_l: the total budget ``l`` when the kwargs do not give it. For ``"fixed"`` and
        ``"adaptive_direction"``, a rate the kwargs do not give (``critic_lr``, ``actor_lr_norm``) is ``l / 2``,
        the rate AdaMa starts from (``"fixed"`` also accepts ``l`` in the kwargs for that purpose).
    :return: the controller, not yet set up
    """
    kwargs = dict(lr_controller_kwargs or {})
    if isinstance(lr_controller, LRController):
        if kwargs:
            raise ValueError(
                f"lr_controller_kwargs {sorted(kwargs)} cannot be applied to an existing {type(lr_controller).__name__}"
                " instance: pass its arguments to its constructor, or give lr_controller as a string alias."
            )
        return lr_controller
    if not isinstance(lr_controller, str):
        raise TypeError(
            f"lr_controller must be an LRController instance or one of {LR_CONTROLLER_ALIASES}, got {lr_controller!r}."
        )
    name = lr_controller.lower()
    if name not in LR_CONTROLLER_ALIASES:
        raise ValueError(f"Unknown lr_controller {lr_controller!r}: choose one of {LR_CONTROLLER_ALIASES}.")
    by_alias = set(kwargs) & set(LR_CONTROLLER_ALIASES)
    if by_alias:
        if by_alias != set(kwargs):
            raise ValueError(
                f"lr_controller_kwargs mixes controllers' settings keyed by alias ({sorted(by_alias)}) with plain "
                f"arguments ({sorted(set(kwargs) - by_alias)}): put every argument under its controller's alias."
            )
        if name not in kwargs:
            raise ValueError(
                f"lr_controller_kwargs holds settings for {sorted(kwargs)} but none for the chosen lr_controller "
                f"{name!r}: add an entry {name!r} (an empty mapping for the defaults)."
            )
        kwargs = dict(kwargs[name] or {})

    if name == "fixed":
        half = kwargs.pop("l", default_l) / 2
        kwargs.setdefault("critic_lr", half)
        kwargs.setdefault("actor_lr_norm", half)
        return FixedLR(**kwargs)

    kwargs.setdefault("l", default_l)
    switches = {"adama": {}, "adaptive_direction": {"adapt_magnitude": False}}.get(name, {"adapt_direction": False})
    for key, value in switches.items():
        if kwargs.get(key, value) != value:
            raise ValueError(f"lr_controller={name!r} means {key}={value}: drop {key} from lr_controller_kwargs.")
        kwargs[key] = value
    if name == "adaptive_direction":
        kwargs.setdefault("critic_lr", kwargs["l"] / 2)
        kwargs.setdefault("actor_lr_norm", kwargs["l"] / 2)
    return AdaMa(**kwargs)
