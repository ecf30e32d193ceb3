"""
Learning-rate controllers: the critic's rate ``l_c`` and the actors' rates ``l_a``, one update per gradient step.

AdaMa is Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning", AAMAS 2023, Section 3
and Algorithm 1. A controller is plain arithmetic on a few numbers (python floats and one numpy array), so it
pickles with the model, is tested without an environment and never touches torch. The algorithm measures the
contributions the controller declares it needs (``needs_critic_contribution``, ``needs_actor_contributions``,
``order``, ``direction``), calls :meth:`LRController.step` once per gradient step before the parameter
updates, then reads :attr:`LRController.critic_lr` and :attr:`LRController.actor_lrs`.
"""

import inspect
import math
from typing import Any, ClassVar

import numpy as np

from sb3_adama.common.utils import is_integer

__all__ = ["LR_CONTROLLER_ALIASES", "AdaMa", "FixedLR", "LRController", "make_lr_controller", "settings_by_alias"]

ORDERS = (1, 2, "lookahead")
DIRECTIONS = ("optimizer", "gradient")
# How the budget l is split between the critic and the actors (see AdaMa's ``balance``).
BALANCES = ("eq2", "tracking", "relative", "rank", "share")
# AdaMa's floor on each actor's share of ||l_a|| unless told otherwise (beyond the paper, whose eq. (1) is 0): every
# actor keeps at least half its even share, 0.5 / sqrt(N) (docs/RESULTS.md, "A floor on each actor's share").
DEFAULT_ACTOR_FLOOR = 0.5
# The balances without m that compare the critic's contribution with the actors' own (they need d).
_BALANCES_WITH_ACTORS = ("relative", "share")


def _is_real_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _positive_float(name: str, value: Any) -> float:
    if not _is_real_number(value) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}.")
    return float(value)


def check_order_and_direction(order: Any, direction: Any, owner: str = "") -> None:
    """A ``ValueError`` unless ``order`` is one of :data:`ORDERS` (of its type: ``True`` is not 1) and ``direction``
    one of :data:`DIRECTIONS`; ``owner`` (``"MyController."``) prefixes the names in the message."""
    if not any(order == allowed and type(order) is type(allowed) for allowed in ORDERS):
        raise ValueError(f"{owner}order must be one of {ORDERS}, got {order!r}.")
    if direction not in DIRECTIONS:
        raise ValueError(f"{owner}direction must be one of {DIRECTIONS}, got {direction!r}.")


def _unit(vector: np.ndarray) -> np.ndarray | None:
    """``vector / ||vector||``, scaled first by the largest entry so the norm cannot overflow or underflow."""
    if not np.all(np.isfinite(vector)):
        return None
    scale = np.max(np.abs(vector))
    if scale == 0:
        return None
    scaled = vector / scale
    return scaled / np.linalg.norm(scaled)


def _running_mean(mean: float, weight: float, x: float, beta: float) -> tuple[float, float]:
    """
    One step of a bias-corrected exponential moving average (the mean of Adam's moments, debiased): returns the new
    ``(mean, weight)``, the weight ``1 - beta^n`` after n values. Incremental, so it never overflows for finite x
    (the new mean lies between the old one and x).
    """
    weight = beta * weight + (1 - beta)
    return mean + (1 - beta) / weight * (x - mean), weight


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
        if not is_integer(n_agents) or n_agents < 1:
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
        self._migrate()

    def _migrate(self) -> None:
        """Fill in the attributes that later releases added with the same state version (their defaults)."""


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

    ``balance`` chooses the critic's target share ``s`` in ``l_c <- α l_c + (1 - α) l clip(s, ε, 1 - ε)``
    (beyond the paper except ``"eq2"``). The paper's ``s = |c| / m`` needs ``m`` on the scale of ``c``, which moves by
    orders of magnitude during a run; the others have no ``m`` and are invariant to the scale of the contributions:

    - ``"eq2"``: ``s = |c| / m``, the paper's eq. (2) (``m`` a number or ``"auto"``);
    - ``"tracking"``: eq. (2) with ``m = 2 c̄``, ``c̄`` a running mean of ``|c|`` (time constant
      ``1 / (1 - scale_beta)`` updates, bias-corrected): ``s = 1/2`` when the critic contributes as it has lately;
    - ``"relative"``: ``s = ρ_c / (ρ_c + ρ_a)`` with ``ρ_c = |c| / c̄`` and ``ρ_a = ||d⁺|| / ā`` (``d⁺ = max(d, 0)``,
      ``ā`` its running mean): whichever side contributes more than it has lately gets the larger share;
    - ``"rank"``: ``s`` is the fraction of the last ``rank_window`` critic contributions below ``|c|``;
    - ``"share"``: ``s = |c| / (|c| + ||d⁺||)``, the raw contributions compared (not scale-free: under SGD ``|c|``
      is orders of magnitude above ``||d||``; kept as the measured counter-example).

    Until a running mean (or, for ``"rank"``, ``min(10, rank_window)`` contributions) exists, and whenever a
    contribution or a mean is zero or not finite, ``l_c`` is left unchanged.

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
    :param balance: how ``l`` is split between the critic and the actors: ``"eq2"`` (the paper) or one of the rules
        without ``m`` above (``m`` must then be left ``None``)
    :param scale_beta: the running means' decay of ``"tracking"`` and ``"relative"``, in (0, 1)
    :param rank_window: how many recent critic contributions ``"rank"`` ranks against, >= 2
    :param actor_floor: a floor on each actor's share of ``||l_a||`` (beyond the paper), in [0, 1]: the rates used are
        ``η unit((1 - f) u + f / sqrt(N))``, with ``u`` eq. (1)'s (or (3)'s) direction, so that every actor's share
        ``l_a_i / ||l_a||`` is at least ``f / sqrt(N)`` (``f = 1``: the even split). ``u`` itself follows eq. (1)
        unfloored from step to step (the floor does not compound). 0 is the paper's eq. (1), under which an actor
        whose contribution stays far below the others' gets a share near 0 and stops learning (measured in DOP's
        HalfCheetah and MADDPG's predator-prey runs: ``docs/RESULTS.md``). None, the default, is
        ``DEFAULT_ACTOR_FLOOR`` (0.5) where the direction adapts, and 0 with ``adapt_direction=False``.
    """

    def __init__(
        self,
        l: float = 1e-2,  # noqa: E741 (the paper's name)
        m: float | str | None = None,
        alpha: float = 0.99,
        epsilon: float = 0.1,
        order: int | str = 1,
        adapt_direction: bool = True,
        adapt_magnitude: bool = True,
        critic_lr: float | None = None,
        actor_lr_norm: float | None = None,
        direction: str = "optimizer",
        auto_m_updates: int = 100,
        balance: str = "eq2",
        scale_beta: float = 0.99,
        rank_window: int = 100,
        actor_floor: float | None = None,
    ) -> None:
        super().__init__()
        self.l = _positive_float("l", l)
        if actor_floor is None:
            directs = isinstance(adapt_direction, (bool, np.bool_)) and bool(adapt_direction)
            actor_floor = DEFAULT_ACTOR_FLOOR if directs else 0.0
        if not _is_real_number(actor_floor) or not 0 <= actor_floor <= 1:
            raise ValueError(
                f"actor_floor must be in [0, 1] (each actor's share of ||l_a|| at least actor_floor / sqrt(N); 0: the "
                f"paper's eq. (1)), got {actor_floor!r}."
            )
        self.actor_floor = float(actor_floor)
        # With a floor: eq. (1)'s own rates, unfloored, which the next step averages from (None: the rates used).
        self._direction_rates: np.ndarray | None = None
        if balance not in BALANCES:
            raise ValueError(f"balance must be one of {BALANCES}, got {balance!r}.")
        if balance != "eq2" and m is not None:
            raise ValueError(
                f"m is the scale of eq. (2); balance={balance!r} has none: leave m out (or use balance='eq2')."
            )
        if not _is_real_number(scale_beta) or not 0 < scale_beta < 1:
            raise ValueError(f"scale_beta must be in (0, 1), got {scale_beta!r}.")
        if not is_integer(rank_window) or rank_window < 2:
            raise ValueError(f"rank_window must be an integer >= 2, got {rank_window!r}.")
        self.balance = balance
        self.scale_beta = float(scale_beta)
        self.rank_window = int(rank_window)
        if m is None:
            m = "auto" if balance == "eq2" else None
        if m is None:
            self.m: float | None = None
            self.auto_m = False
        elif not isinstance(m, str):
            self.m = _positive_float("m", m)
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
        check_order_and_direction(order, direction)
        if not is_integer(auto_m_updates) or auto_m_updates < 1:
            raise ValueError(f"auto_m_updates must be an integer >= 1, got {auto_m_updates!r}.")
        for name, value in (("adapt_direction", adapt_direction), ("adapt_magnitude", adapt_magnitude)):
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {value!r}.")
        adapt_direction, adapt_magnitude = bool(adapt_direction), bool(adapt_magnitude)
        if not adapt_direction and not adapt_magnitude:
            raise ValueError(
                "AdaMa with adapt_direction=False and adapt_magnitude=False adapts nothing: use "
                "FixedLR(critic_lr, actor_lr_norm) (alias 'fixed') for fixed learning rates."
            )
        if self.actor_floor > 0 and not adapt_direction:
            raise ValueError(
                "actor_floor is a floor on eq. (1)'s direction; with adapt_direction=False every actor has the even "
                "share already: leave actor_floor at 0."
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
        self.adapt_direction = adapt_direction
        self.adapt_magnitude = adapt_magnitude
        self.auto_m_updates = int(auto_m_updates)
        self.critic_lr = self.l / 2 if adapt_magnitude else self.fixed_critic_lr
        # m="auto" only matters where m does, in eq. (2).
        self.needs_critic_contribution = self.adapt_magnitude
        self.needs_actor_contributions = self.adapt_direction or (
            self.adapt_magnitude and balance in _BALANCES_WITH_ACTORS
        )
        # Running mean of the finite critic contributions seen while m="auto" is choosing m.
        self._auto_m_mean = 0.0
        self._auto_m_count = 0
        # The balances without m: running means of |c| and ||d+|| with their weights (0: no value yet), recent |c|.
        self._critic_mean, self._critic_weight = 0.0, 0.0
        self._actor_mean, self._actor_weight = 0.0, 0.0
        self._recent_critic = np.zeros(0)
        # The critic's target share of l at the last step (before clipping), None when l_c was left unchanged.
        self.critic_share: float | None = None

    @property
    def choosing_m(self) -> bool:
        """True while ``m="auto"`` keeps the initial rates and records the critic contribution."""
        return self.adapt_magnitude and self.balance == "eq2" and self.m is None

    def _initial_rates(self) -> None:
        if self.adapt_magnitude:
            # Section 4.6: l_c = ||l_a||, so both are l / 2 by eq. (2).
            self.critic_lr = self.l / 2
            actor_lr_norm = self.l / 2
        else:
            self.critic_lr = self.fixed_critic_lr
            actor_lr_norm = self.fixed_actor_lr_norm
        self.actor_lrs = np.full(self.n_agents, actor_lr_norm / math.sqrt(self.n_agents))
        self._direction_rates = None

    def _update(self, critic_contribution: float | None, actor_contributions: np.ndarray | None) -> None:
        if self.choosing_m:
            self._record_for_m(critic_contribution)
            return

        if self.adapt_magnitude:
            share = self._critic_share(critic_contribution, actor_contributions)
            self.critic_share = share
            if share is not None:
                # eq. (2): l_c <- α l_c + (1 - α) l clip(s, ε, 1 - ε), s = |c| / m in the paper
                target = min(max(share, self.epsilon), 1 - self.epsilon)
                self.critic_lr = self.alpha * self.critic_lr + (1 - self.alpha) * self.l * target
            # eq. (2): η = l - l_c
            eta = self.l - self.critic_lr
        else:
            eta = self.fixed_actor_lr_norm

        if not self.adapt_direction:
            self.actor_lrs = np.full(self.n_agents, eta / math.sqrt(self.n_agents))
            return

        floored = self.actor_floor > 0 and self._direction_rates is not None
        actor_lrs = self._direction_rates if floored else self.actor_lrs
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
        if self.actor_floor > 0:
            # The rates used: the direction mixed with the even split, every share at least f / sqrt(N) (a convex
            # combination of unit vectors has a norm of at most 1); eq. (1) goes on from its own rates.
            self._direction_rates = self.actor_lrs
            even = np.full(self.n_agents, 1 / math.sqrt(self.n_agents))
            self.actor_lrs = eta * _unit((1 - self.actor_floor) * lr_direction + self.actor_floor * even)

    def _migrate(self) -> None:
        # Saved before the balances without m existed: the paper's eq. (2).
        defaults = {
            "balance": "eq2", "scale_beta": 0.99, "rank_window": 100, "critic_share": None, "_critic_mean": 0.0,
            "_critic_weight": 0.0, "_actor_mean": 0.0, "_actor_weight": 0.0, "_recent_critic": np.zeros(0),
            "actor_floor": 0.0, "_direction_rates": None,
        }  # fmt: skip
        for key, value in defaults.items():
            self.__dict__.setdefault(key, value)

    def _critic_share(self, critic_contribution: float, actor_contributions: np.ndarray | None) -> float | None:
        """The critic's target share ``s`` of the budget (see ``balance``), or None to leave ``l_c`` unchanged."""
        if not math.isfinite(critic_contribution):
            return None
        c = abs(critic_contribution)
        if self.balance == "eq2":
            return c / self.m
        if self.balance == "rank":
            recent = self._recent_critic
            share = None
            if len(recent) >= min(10, self.rank_window):
                share = float(np.sum(recent < c) + 0.5 * np.sum(recent == c)) / len(recent)
            self._recent_critic = np.append(recent, c)[-self.rank_window :]
            return share
        actors = None
        if actor_contributions is not None and np.all(np.isfinite(actor_contributions)):
            positive = np.maximum(actor_contributions, 0.0)
            scale = np.max(positive)
            actors = float(scale * np.linalg.norm(positive / scale)) if scale > 0 else 0.0
        if self.balance == "share":
            if actors is None or not math.isfinite(actors) or c + actors == 0:
                return None
            return c / (c + actors) if math.isfinite(c + actors) else (1.0 if c >= actors else 0.0)
        # tracking and relative: each contribution against its own running mean (updated after use, so that a
        # contribution is compared with the past, not with itself).
        critic_mean = self._critic_mean if self._critic_weight > 0 else 0.0
        share = None
        if self.balance == "tracking":
            if critic_mean > 0:
                share = c / critic_mean / 2
        else:
            actor_mean = self._actor_mean if self._actor_weight > 0 else 0.0
            if actors is not None and math.isfinite(actors) and critic_mean > 0 and actor_mean > 0:
                rho_c, rho_a = c / critic_mean, actors / actor_mean
                if rho_c + rho_a > 0:
                    share = 1.0 / (1.0 + rho_a / rho_c) if rho_c > 0 else 0.0
            if actors is not None and math.isfinite(actors):
                self._actor_mean, self._actor_weight = _running_mean(
                    self._actor_mean, self._actor_weight, actors, self.scale_beta
                )
        self._critic_mean, self._critic_weight = _running_mean(
            self._critic_mean, self._critic_weight, c, self.scale_beta
        )
        return share if share is None or math.isfinite(share) else None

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
        if self.balance != "eq2":
            text = f"AdaMa(l={self.l!r}, balance={self.balance!r}, alpha={self.alpha!r}, epsilon={self.epsilon!r}, "
            text += f"order={self.order!r}"
        if not self.adapt_direction:
            text += ", adapt_direction=False"
        if self.adapt_direction:  # 0 (the paper's eq. (1)) included: the default is DEFAULT_ACTOR_FLOOR
            text += f", actor_floor={self.actor_floor!r}"
        if not self.adapt_magnitude:
            text += (
                f", adapt_magnitude=False, critic_lr={self.fixed_critic_lr!r}, "
                f"actor_lr_norm={self.fixed_actor_lr_norm!r}"
            )
        return text + f", direction={self.direction!r})"


LR_CONTROLLER_ALIASES = ("adama", "fixed", "adaptive_direction", "adaptive_magnitude")


def settings_by_alias(lr_controller_kwargs: dict[str, Any] | None) -> dict[str, dict[str, Any]] | None:
    """
    ``lr_controller_kwargs`` keyed by controller alias (``{"adama": {"m": 10}, "fixed": {...}}``, the configs' form)
    as a dict of each alias's settings, or None when they are one controller's plain arguments.

    :raises ValueError: aliases and plain arguments mixed
    """
    kwargs = dict(lr_controller_kwargs or {})
    by_alias = set(kwargs) & set(LR_CONTROLLER_ALIASES)
    if not by_alias:
        return None
    if by_alias != set(kwargs):
        raise ValueError(
            f"lr_controller_kwargs mixes controllers' settings keyed by alias ({sorted(by_alias)}) with plain "
            f"arguments ({sorted(set(kwargs) - by_alias)}): put every argument under its controller's alias."
        )
    return {alias: dict(settings or {}) for alias, settings in kwargs.items()}


def settings_for(lr_controller_kwargs: dict[str, Any] | None, alias: str, owner: str) -> dict[str, Any]:
    """
    Controller ``alias``'s settings in ``lr_controller_kwargs``: its part when they are keyed by alias, or all of
    them when they are plain arguments, which belong to controller ``owner`` (the configured ``lr_controller``);
    none at all (an entry without ``lr_controller_kwargs``) are every controller's defaults.

    :raises ValueError: the kwargs hold no settings for ``alias``; the message says what to add
    """
    by_alias = settings_by_alias(lr_controller_kwargs)
    if by_alias is not None:
        if alias not in by_alias:
            raise ValueError(
                f"lr_controller_kwargs hold settings for {sorted(by_alias)} but none for {alias!r}: add an entry "
                f"{alias!r} (an empty mapping for the defaults)."
            )
        return by_alias[alias]
    if not lr_controller_kwargs:
        return {}  # no settings at all: every controller's defaults
    if owner != alias:
        raise ValueError(
            f"lr_controller_kwargs are the plain arguments of {owner!r}, but {alias!r}'s are needed: key them by "
            "controller alias, as zoo_configs/maddpg.yml does."
        )
    return dict(lr_controller_kwargs)


def _budget(given: Any, default_l: Any) -> float:
    """The budget ``l`` of a config: its own ``l``, or else the algorithm's ``learning_rate`` (named so in errors)."""
    if given is None:
        return _positive_float("learning_rate (the budget l, as lr_controller_kwargs give no l)", default_l)
    return _positive_float("l", given)


def make_lr_controller(
    lr_controller: str | LRController,
    lr_controller_kwargs: dict[str, Any] | None,
    default_l: float,
) -> LRController:
    """
    Build the controller named in a config, or pass an instance through.

    Aliases: ``"adama"`` (:class:`AdaMa`), ``"fixed"`` (:class:`FixedLR`), ``"adaptive_direction"`` (AdaMa with
    ``adapt_magnitude=False``, the paper's "Adaptive l_a direction") and ``"adaptive_magnitude"`` (AdaMa with
    ``adapt_direction=False``, the paper's "Adaptive l_c and ||l_a||"). The AdaMa aliases take AdaMa's defaults,
    the floor on each actor's share included (``actor_floor=0.5``): pass ``actor_floor=0`` for the paper's eq. (1).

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
    kwargs = settings_for(kwargs, name, owner=name)

    if name == "fixed":
        budget = kwargs.pop("l", None)
        if budget is not None and {"critic_lr", "actor_lr_norm"} <= set(kwargs):
            raise ValueError(
                f"lr_controller_kwargs give 'fixed' critic_lr, actor_lr_norm and l={budget!r}: l only sets the "
                "rates that are not given (l / 2 each), so it would change nothing. Drop l, or one of the rates."
            )
        if budget is not None or "critic_lr" not in kwargs or "actor_lr_norm" not in kwargs:
            half = _budget(budget, default_l) / 2
            kwargs.setdefault("critic_lr", half)
            kwargs.setdefault("actor_lr_norm", half)
        return _built(FixedLR, name, kwargs)

    kwargs["l"] = _budget(kwargs.get("l"), default_l)
    switches = {"adama": {}, "adaptive_direction": {"adapt_magnitude": False}}.get(name, {"adapt_direction": False})
    for key, value in switches.items():
        if kwargs.get(key, value) != value:
            raise ValueError(f"lr_controller={name!r} means {key}={value}: drop {key} from lr_controller_kwargs.")
        kwargs[key] = value
    if name == "adaptive_direction":
        kwargs.setdefault("critic_lr", kwargs["l"] / 2)
        kwargs.setdefault("actor_lr_norm", kwargs["l"] / 2)
    return _built(AdaMa, name, kwargs)


def _built(cls: type[LRController], name: str, kwargs: dict[str, Any]) -> LRController:
    """``cls(**kwargs)``, an argument it does not take said with the ones it does."""
    parameters = inspect.signature(cls.__init__).parameters
    accepted = [key for key in parameters if key != "self"]
    unknown = sorted(set(kwargs) - set(accepted))
    if unknown and not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        raise ValueError(
            f"lr_controller_kwargs {unknown} are not arguments of lr_controller={name!r} ({cls.__name__}, which "
            f"takes {accepted}{' and l' if cls is FixedLR else ''}): drop them, or key the kwargs by alias."
        )
    return cls(**kwargs)
