"""The learning-rate controllers against hand-worked updates of eqs. (1)-(3), their safeguards, state and config."""

import math
import pickle

import cloudpickle
import numpy as np
import pytest

from sb3_adama.common.lr_controllers import DEFAULT_ACTOR_FLOOR, AdaMa, FixedLR, LRController, make_lr_controller


def _adama(n_agents: int = 2, **kwargs) -> AdaMa:
    # The paper's eq. (1) as written (actor_floor=0) unless a test says otherwise.
    kwargs.setdefault("actor_floor", 0.0 if kwargs.get("adapt_direction", True) else None)
    controller = AdaMa(**{"l": 0.1, "m": 2.0, "alpha": 0.5, "epsilon": 0.1, **kwargs})
    controller.setup(n_agents)
    return controller


def _direction(vector) -> np.ndarray:
    vector = np.asarray(vector, dtype=np.float64)
    return vector / np.linalg.norm(vector)


# --- initial values and declarations ----------------------------------------------------------------------


@pytest.mark.parametrize("n_agents", [1, 2, 4])
def test_initial_rates_are_half_the_budget(n_agents: int) -> None:
    controller = AdaMa(l=0.02)
    controller.setup(n_agents)
    assert controller.critic_lr == pytest.approx(0.01)
    assert controller.actor_lr_norm == pytest.approx(0.01)
    assert controller.actor_lrs.dtype == np.float64 and controller.actor_lrs.shape == (n_agents,)
    np.testing.assert_allclose(controller.actor_lrs, 0.01 / math.sqrt(n_agents))
    assert controller.critic_contribution is None and controller.actor_contributions is None
    assert controller.m is None


def test_fixed_lr_never_changes() -> None:
    controller = FixedLR(critic_lr=1e-3, actor_lr_norm=2e-3)
    assert not controller.needs_critic_contribution and not controller.needs_actor_contributions
    controller.setup(4)
    for _ in range(3):
        controller.step(None, None)
    assert controller.critic_lr == 1e-3
    np.testing.assert_allclose(controller.actor_lrs, [1e-3] * 4)
    assert controller.actor_lr_norm == pytest.approx(2e-3)


def test_declared_needs() -> None:
    adama = AdaMa()
    assert adama.needs_critic_contribution and adama.needs_actor_contributions
    assert adama.order == 1 and adama.direction == "optimizer"
    magnitude_only = AdaMa(adapt_direction=False)
    assert magnitude_only.needs_critic_contribution and not magnitude_only.needs_actor_contributions
    direction_only = AdaMa(adapt_magnitude=False, critic_lr=1e-3, actor_lr_norm=1e-3, order="lookahead")
    assert not direction_only.needs_critic_contribution and direction_only.needs_actor_contributions
    assert direction_only.order == "lookahead"
    assert AdaMa(order=2, direction="gradient").direction == "gradient"
    assert isinstance(adama, LRController)


# --- the rules against a hand-worked sequence ---------------------------------------------------------------


def test_first_order_hand_worked_sequence() -> None:
    # l = 0.1, m = 2, alpha = 0.5, epsilon = 0.1, N = 2: l_c = ||l_a|| = 0.05, l_a_i = 0.05 / sqrt(2).
    controller = _adama()
    la = [0.05 / math.sqrt(2), 0.05 / math.sqrt(2)]

    # Step 1: c = 3, c / m = 1.5 clipped to 0.9; l_c = 0.5 * 0.05 + 0.5 * 0.1 * 0.9 = 0.07, eta = 0.03.
    # d = (3, 4), d / ||d|| = (0.6, 0.8).
    controller.step(3.0, np.array([3.0, 4.0]))
    assert controller.critic_lr == pytest.approx(0.07, rel=1e-12)
    raw = [0.5 * la[0] + 0.5 * 0.03 * 0.6, 0.5 * la[1] + 0.5 * 0.03 * 0.8]
    norm = math.sqrt(raw[0] ** 2 + raw[1] ** 2)
    la = [0.03 * raw[0] / norm, 0.03 * raw[1] / norm]
    np.testing.assert_allclose(controller.actor_lrs, la, rtol=1e-12)

    # Step 2: c = 0.1, c / m = 0.05 clipped to 0.1; l_c = 0.5 * 0.07 + 0.5 * 0.1 * 0.1 = 0.04, eta = 0.06.
    # d = (0, 2), d / ||d|| = (0, 1).
    controller.step(0.1, np.array([0.0, 2.0]))
    assert controller.critic_lr == pytest.approx(0.04, rel=1e-12)
    raw = [0.5 * la[0] + 0.0, 0.5 * la[1] + 0.5 * 0.06 * 1.0]
    norm = math.sqrt(raw[0] ** 2 + raw[1] ** 2)
    la = [0.06 * raw[0] / norm, 0.06 * raw[1] / norm]
    np.testing.assert_allclose(controller.actor_lrs, la, rtol=1e-12)

    # Step 3: c = 1, c / m = 0.5 inside the clip; l_c = 0.5 * 0.04 + 0.5 * 0.1 * 0.5 = 0.045, eta = 0.055.
    # d = (5, 12), d / ||d|| = (5 / 13, 12 / 13).
    controller.step(1.0, np.array([5.0, 12.0]))
    assert controller.critic_lr == pytest.approx(0.045, rel=1e-12)
    raw = [0.5 * la[0] + 0.5 * 0.055 * 5 / 13, 0.5 * la[1] + 0.5 * 0.055 * 12 / 13]
    norm = math.sqrt(raw[0] ** 2 + raw[1] ** 2)
    la = [0.055 * raw[0] / norm, 0.055 * raw[1] / norm]
    np.testing.assert_allclose(controller.actor_lrs, la, rtol=1e-12)
    assert controller.actor_lr_norm == pytest.approx(0.055, rel=1e-12)
    assert controller.critic_contribution == 1.0
    np.testing.assert_array_equal(controller.actor_contributions, [5.0, 12.0])
    assert controller.n_updates == 3


def test_critic_contribution_is_used_in_absolute_value() -> None:
    signed, absolute = _adama(), _adama()
    signed.step(-3.0, np.array([1.0, 2.0]))
    absolute.step(3.0, np.array([1.0, 2.0]))
    assert signed.critic_lr == absolute.critic_lr == pytest.approx(0.07)
    np.testing.assert_array_equal(signed.actor_lrs, absolute.actor_lrs)


def test_adaptive_direction_ablation_keeps_the_magnitudes() -> None:
    # l_c = 0.01 and ||l_a|| = 0.02 fixed; only the direction moves: raw = 0.5 * l_a + 0.5 * 0.02 * (0.6, 0.8).
    controller = _adama(adapt_magnitude=False, critic_lr=0.01, actor_lr_norm=0.02)
    assert controller.critic_lr == 0.01
    np.testing.assert_allclose(controller.actor_lrs, [0.02 / math.sqrt(2)] * 2)
    controller.step(None, np.array([3.0, 4.0]))
    raw = [0.5 * 0.02 / math.sqrt(2) + 0.5 * 0.02 * 0.6, 0.5 * 0.02 / math.sqrt(2) + 0.5 * 0.02 * 0.8]
    norm = math.sqrt(raw[0] ** 2 + raw[1] ** 2)
    assert controller.critic_lr == 0.01
    np.testing.assert_allclose(controller.actor_lrs, [0.02 * raw[0] / norm, 0.02 * raw[1] / norm], rtol=1e-12)


def test_adaptive_magnitude_ablation_keeps_actors_uniform() -> None:
    controller = _adama(n_agents=4, adapt_direction=False)
    # c = 3: l_c = 0.07 as in the hand-worked sequence, eta = 0.03, each of 4 actors at 0.03 / 2.
    controller.step(3.0, None)
    assert controller.critic_lr == pytest.approx(0.07)
    np.testing.assert_allclose(controller.actor_lrs, [0.015] * 4, rtol=1e-12)


# --- safeguards ---------------------------------------------------------------------------------------------


def _turned_controller() -> AdaMa:
    controller = _adama()
    controller.step(3.0, np.array([1.0, 9.0]))
    assert not np.allclose(controller.actor_lrs[0], controller.actor_lrs[1])
    return controller


@pytest.mark.parametrize(
    "d", [[0.0, 0.0], [np.nan, 1.0], [np.inf, 1.0], [-np.inf, -np.inf]], ids=["zero", "nan", "inf", "-inf"]
)
def test_zero_or_nonfinite_d_keeps_the_direction(d: list[float]) -> None:
    controller = _turned_controller()
    direction_before = _direction(controller.actor_lrs)
    # c = 0.1: l_c = 0.5 * 0.07 + 0.5 * 0.1 * 0.1 = 0.04, so only the magnitude changes, to eta = 0.06.
    controller.step(0.1, np.array(d))
    assert controller.critic_lr == pytest.approx(0.04)
    np.testing.assert_allclose(controller.actor_lrs, 0.06 * direction_before, rtol=1e-12)


@pytest.mark.parametrize("c", [np.nan, np.inf, -np.inf])
def test_nonfinite_critic_contribution_keeps_critic_lr(c: float) -> None:
    controller = _turned_controller()
    critic_lr = controller.critic_lr
    controller.step(c, np.array([3.0, 4.0]))
    assert controller.critic_lr == critic_lr
    assert controller.actor_lr_norm == pytest.approx(0.1 - critic_lr, rel=1e-12)
    assert math.isnan(controller.critic_contribution) or math.isinf(controller.critic_contribution)


def test_negative_actor_rates_are_clipped_before_renormalising() -> None:
    # c = 0 -> clip to 0.1: l_c = 0.5 * 0.05 + 0.5 * 0.1 * 0.1 = 0.03, eta = 0.07.
    # d = (-1, 0.1): raw_0 = 0.5 * 0.05 / sqrt(2) - 0.5 * 0.07 * 0.995 < 0, raw_1 > 0, so l_a = (0, eta).
    controller = _adama(order=2)
    controller.step(0.0, np.array([-1.0, 0.1]))
    assert controller.critic_lr == pytest.approx(0.03)
    np.testing.assert_allclose(controller.actor_lrs, [0.0, 0.07], rtol=1e-12, atol=0)


def test_all_zero_actor_rates_fall_back_to_uniform() -> None:
    # alpha = 0: l_a = eta * d / ||d|| = (-eta, 0), clipped to (0, 0), then uniform at eta / sqrt(2).
    controller = _adama(alpha=0.0, order=2)
    controller.step(0.0, np.array([-1.0, 0.0]))
    eta = 0.1 - 0.1 * 0.1
    assert controller.critic_lr == pytest.approx(0.01)
    np.testing.assert_allclose(controller.actor_lrs, [eta / math.sqrt(2)] * 2, rtol=1e-12)


@pytest.mark.parametrize(
    ("d", "direction"),
    [
        ([3e300, 4e300], [0.6, 0.8]),
        ([1.7e308, 1.7e308], [0.5**0.5] * 2),
        ([3e-300, 4e-300], [0.6, 0.8]),
        ([0, 5e-324], [0, 1]),
    ],
)
def test_extreme_but_finite_d_keeps_its_direction(d: list[float], direction: list[float]) -> None:
    # alpha = 0 and c / m = 0.5: l_c = 0.1 * 0.5 = 0.05, eta = 0.05, l_a = eta * d / ||d|| (||d|| over/underflows).
    controller = _adama(alpha=0.0)
    controller.step(1.0, np.array(d))
    assert controller.critic_lr == pytest.approx(0.05)
    np.testing.assert_allclose(controller.actor_lrs, 0.05 * np.array(direction), rtol=1e-12, atol=0)


# --- m="auto" -------------------------------------------------------------------------------------------------


def test_auto_m_keeps_initial_rates_then_adapts_with_the_mean() -> None:
    controller = _adama(m="auto", auto_m_updates=3)
    initial_actor_lrs = controller.actor_lrs.copy()
    # The non-finite value is not recorded: m = mean(1, 5) = 3, the sign dropped as in eq. (2).
    for c in [1.0, np.nan, -5.0]:
        assert controller.m is None
        controller.step(c, np.array([3.0, 4.0]))
        assert controller.critic_lr == 0.05
        np.testing.assert_array_equal(controller.actor_lrs, initial_actor_lrs)
    assert controller.m == pytest.approx(3.0)
    # First adaptive step: c / m = 1.5 -> 0.9, l_c = 0.5 * 0.05 + 0.5 * 0.1 * 0.9 = 0.07.
    controller.step(4.5, np.array([3.0, 4.0]))
    assert controller.critic_lr == pytest.approx(0.07)
    assert controller.actor_lr_norm == pytest.approx(0.03)
    controller.step(1.5, np.array([3.0, 4.0]))  # c / m = 0.5: l_c = 0.035 + 0.025 = 0.06.
    assert controller.critic_lr == pytest.approx(0.06)


def test_auto_m_waits_for_a_positive_mean() -> None:
    controller = _adama(m="auto", auto_m_updates=3)
    for c in [0.0, 0.0, np.inf, 0.0]:
        controller.step(c, np.array([3.0, 4.0]))
        assert controller.m is None and controller.critic_lr == 0.05
    # Finite values so far: 0, 0, 0, 8 -> mean 2 > 0; this step only records.
    controller.step(8.0, np.array([3.0, 4.0]))
    assert controller.m == pytest.approx(2.0) and controller.critic_lr == 0.05
    controller.step(6.0, np.array([3.0, 4.0]))
    assert controller.critic_lr == pytest.approx(0.07)


def test_auto_m_is_unused_without_magnitude_adaptation() -> None:
    controller = _adama(m="auto", adapt_magnitude=False, critic_lr=0.01, actor_lr_norm=0.02)
    controller.step(None, np.array([0.0, 1.0]))
    assert controller.m is None
    assert controller.actor_lrs[1] > controller.actor_lrs[0]


@pytest.mark.parametrize("floor", [0.1, 0.5, 1.0])
def test_actor_floor_keeps_every_actor_learning_without_compounding(floor: float) -> None:
    # One actor's contribution far below the other's, as DOP's starved leg in HalfCheetah: eq. (1) alone takes its
    # share to 0; with a floor its share is the floored mix of eq. (1)'s own direction, which goes on unfloored.
    d = np.array([1.0, 1e-4])
    paper, floored = _adama(alpha=0.9), _adama(alpha=0.9, actor_floor=floor)
    even = np.full(2, 1 / math.sqrt(2))
    for _ in range(300):
        paper.step(1.0, d)
        floored.step(1.0, d)
        assert floored.critic_lr == paper.critic_lr
        assert floored.actor_lr_norm == pytest.approx(paper.actor_lr_norm, rel=1e-12)  # ||l_a|| = η in both
        share = floored.actor_lrs / floored.actor_lr_norm
        assert np.all(share >= floor / math.sqrt(2) - 1e-12)
        expected = _direction((1 - floor) * _direction(paper.actor_lrs) + floor * even)
        np.testing.assert_allclose(share, expected, rtol=1e-9)
    assert paper.actor_lrs[1] / paper.actor_lr_norm < 1e-3  # starved under the paper's rule
    assert f"actor_floor={floor!r}" in repr(floored) and "actor_floor=0.0" in repr(paper)


def test_the_default_floor_is_half_the_even_share_and_zero_without_a_direction() -> None:
    # A user who leaves actor_floor out gets the floor (the paper's eq. (1) is actor_floor=0, said in repr); the
    # ablation without direction adaptation has every actor at the even share already, so no floor there.
    assert AdaMa().actor_floor == DEFAULT_ACTOR_FLOOR == 0.5
    assert make_lr_controller("adama", None, 0.02).actor_floor == 0.5
    assert AdaMa(adapt_direction=False).actor_floor == 0.0
    assert make_lr_controller("adaptive_magnitude", None, 0.02).actor_floor == 0.0
    d = np.array([1.0, 1e-4])  # one actor's contribution far below the other's
    default, paper = _adama(actor_floor=None, alpha=0.9), _adama(alpha=0.9)
    for _ in range(300):
        default.step(1.0, d)
        paper.step(1.0, d)
    assert default.actor_lrs.min() / default.actor_lr_norm >= 0.5 / math.sqrt(2) - 1e-12
    assert paper.actor_lrs.min() / paper.actor_lr_norm < 1e-3


def test_actor_floor_of_a_controller_saved_without_one_is_zero() -> None:
    controller = _adama()
    state = controller.__getstate__()
    del state["actor_floor"], state["_direction_rates"]  # as saved before the floor existed
    restored = AdaMa.__new__(AdaMa)
    restored.__setstate__(state)
    controller.step(1.0, np.array([1.0, 0.5]))
    restored.step(1.0, np.array([1.0, 0.5]))
    np.testing.assert_array_equal(restored.actor_lrs, controller.actor_lrs)


# --- state ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dumps_loads", [pickle, cloudpickle], ids=["pickle", "cloudpickle"])
@pytest.mark.parametrize("steps_before", [2, 6])
def test_pickle_round_trip_continues_identically(dumps_loads, steps_before: int) -> None:
    rng = np.random.default_rng(0)
    inputs = [(float(rng.exponential()), rng.normal(size=3)) for _ in range(steps_before + 4)]
    controller = AdaMa(l=0.02, m="auto", auto_m_updates=4, order=2, actor_floor=0.3)
    controller.setup(3)
    for c, d in inputs[:steps_before]:
        controller.step(c, d)
    restored = pickle.loads(dumps_loads.dumps(controller))
    restored.setup(3)  # As load does: the same N keeps the state.
    assert restored.m == controller.m and restored.n_updates == controller.n_updates
    for c, d in inputs[steps_before:]:
        controller.step(c, d)
        restored.step(c, d)
        assert restored.critic_lr == controller.critic_lr
        np.testing.assert_array_equal(restored.actor_lrs, controller.actor_lrs)
    assert restored.m is not None


def test_state_is_plain_and_versioned() -> None:
    controller = _adama()
    state = controller.__getstate__()
    assert state["_state_version"] == 1
    assert all(isinstance(v, (int, float, str, bool, type(None), np.ndarray)) for v in state.values())
    for bad_version in [2, None]:
        copy = AdaMa.__new__(AdaMa)
        bad_state = {k: v for k, v in state.items() if k != "_state_version"}
        if bad_version is not None:
            bad_state["_state_version"] = bad_version
        with pytest.raises(ValueError, match="state version"):
            copy.__setstate__(bad_state)


def test_setup_twice_keeps_state_and_other_n_raises() -> None:
    controller = _adama(n_agents=3)
    controller.step(3.0, np.array([1.0, 2.0, 3.0]))
    critic_lr, actor_lrs = controller.critic_lr, controller.actor_lrs.copy()
    controller.setup(3)
    assert controller.critic_lr == critic_lr
    np.testing.assert_array_equal(controller.actor_lrs, actor_lrs)
    with pytest.raises(ValueError, match="3 agents"):
        controller.setup(4)
    with pytest.raises(ValueError, match="n_agents"):
        AdaMa().setup(0)


def test_step_checks_its_inputs() -> None:
    with pytest.raises(RuntimeError, match="setup"):
        AdaMa().step(1.0, np.ones(2))
    controller = _adama()
    with pytest.raises(ValueError, match="shape"):
        controller.step(1.0, np.ones(3))
    with pytest.raises(ValueError, match="actor contributions"):
        controller.step(1.0, None)
    with pytest.raises(ValueError, match="critic contribution"):
        controller.step(None, np.ones(2))
    d = np.array([3.0, 4.0])
    controller.step(1.0, d)
    d[0] = 100.0
    np.testing.assert_array_equal(controller.actor_contributions, [3.0, 4.0])


# --- validation -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"l": 0.0}, "l must"),
        ({"l": -1e-3}, "l must"),
        ({"l": np.nan}, "l must"),
        ({"m": 0.0}, "m must"),
        ({"m": -5}, "m must"),
        ({"m": "mean"}, "m must"),
        ({"m": np.inf}, "m must"),
        ({"alpha": 1.0}, r"alpha must be in \[0, 1\)"),
        ({"alpha": -0.1}, "alpha"),
        ({"epsilon": 0.0}, r"epsilon must be in \(0, 0.5\)"),
        ({"epsilon": 0.5}, "epsilon"),
        ({"order": 3}, "order must be one of"),
        ({"order": "second"}, "order"),
        ({"order": True}, "order"),
        ({"order": 1.0}, "order"),
        ({"direction": "adam"}, "direction must be one of"),
        ({"auto_m_updates": 0}, "auto_m_updates"),
        ({"adapt_direction": False, "adapt_magnitude": False}, "FixedLR"),
        ({"adapt_magnitude": False}, "critic_lr and actor_lr_norm"),
        ({"adapt_magnitude": False, "critic_lr": 1e-3}, "critic_lr and actor_lr_norm"),
        ({"adapt_magnitude": False, "critic_lr": 0.0, "actor_lr_norm": 1e-3}, "critic_lr must"),
        ({"critic_lr": 1e-3}, "adapt_magnitude=False"),
        ({"actor_floor": -0.1}, "actor_floor"),
        ({"actor_floor": 1.5}, "actor_floor"),
        ({"actor_floor": "0.1"}, "actor_floor"),
        ({"actor_floor": np.nan}, "actor_floor"),
        ({"actor_floor": 0.5, "adapt_direction": False}, "actor_floor"),
    ],
)
def test_bad_hyperparameters_raise(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        AdaMa(**kwargs)


@pytest.mark.parametrize(("critic_lr", "actor_lr_norm"), [(0.0, 1e-3), (1e-3, -1.0), (np.inf, 1e-3)])
def test_bad_fixed_rates_raise(critic_lr: float, actor_lr_norm: float) -> None:
    with pytest.raises(ValueError, match="critic_lr|actor_lr_norm"):
        FixedLR(critic_lr, actor_lr_norm)


# --- aliases --------------------------------------------------------------------------------------------------


def test_aliases() -> None:
    adama = make_lr_controller("adama", {"m": 50, "order": 2}, default_l=0.02)
    assert isinstance(adama, AdaMa) and adama.l == 0.02 and adama.m == 50 and adama.order == 2
    assert make_lr_controller("adama", {"l": 0.5}, default_l=0.02).l == 0.5

    fixed = make_lr_controller("fixed", None, default_l=0.02)
    fixed.setup(4)
    assert isinstance(fixed, FixedLR) and fixed.critic_lr == 0.01 and fixed.actor_lr_norm == pytest.approx(0.01)
    fixed = make_lr_controller("fixed", {"critic_lr": 1e-3}, default_l=0.02)
    fixed.setup(1)
    assert fixed.critic_lr == 1e-3 and fixed.actor_lrs[0] == 0.01

    direction = make_lr_controller("adaptive_direction", {"critic_lr": 1e-3, "actor_lr_norm": 2e-3}, default_l=0.02)
    assert isinstance(direction, AdaMa) and not direction.adapt_magnitude and direction.adapt_direction
    direction.setup(2)
    assert direction.critic_lr == 1e-3 and direction.actor_lr_norm == pytest.approx(2e-3)
    direction = make_lr_controller("adaptive_direction", None, default_l=0.02)
    direction.setup(2)
    assert direction.critic_lr == 0.01 and direction.actor_lr_norm == pytest.approx(0.01)

    magnitude = make_lr_controller("adaptive_magnitude", {"m": 3.0}, default_l=0.02)
    assert isinstance(magnitude, AdaMa) and magnitude.adapt_magnitude and not magnitude.adapt_direction

    instance = FixedLR(1e-3, 1e-3)
    assert make_lr_controller(instance, None, default_l=0.02) is instance
    assert make_lr_controller(instance, {}, default_l=0.02) is instance


def test_alias_errors() -> None:
    with pytest.raises(ValueError, match="adama.*fixed.*adaptive_direction.*adaptive_magnitude"):
        make_lr_controller("adam", None, default_l=0.02)
    with pytest.raises(ValueError, match="lr_controller_kwargs"):
        make_lr_controller(AdaMa(), {"m": 3.0}, default_l=0.02)
    with pytest.raises(ValueError, match="adapt_magnitude"):
        make_lr_controller("adaptive_direction", {"adapt_magnitude": True}, default_l=0.02)
    with pytest.raises(ValueError, match=r"learning_rate \(the budget l.*must be a finite number > 0, got 0.0"):
        make_lr_controller("adama", None, default_l=0.0)
    # The budget of "fixed" and "adaptive_direction" is checked as AdaMa's is, under its own name.
    for alias in ("fixed", "adaptive_direction"):
        for budget in ("abc", True, 0, -1e-3, np.nan):
            with pytest.raises(ValueError, match=r"^l must be a finite number > 0"):
                make_lr_controller(alias, {"l": budget}, default_l=0.02)
    # Both rates given: "fixed" needs no budget.
    assert make_lr_controller("fixed", {"critic_lr": 1e-3, "actor_lr_norm": 2e-3}, default_l=0.02).critic_lr == 1e-3


@pytest.mark.parametrize("switch", ["adapt_direction", "adapt_magnitude"])
@pytest.mark.parametrize("value", ["false", "False", "yes", 0, 1, None])
def test_the_switches_take_only_true_or_false(switch: str, value) -> None:
    # bool("false") is True: a string (from a command line or a config) would silently switch the ablation off.
    with pytest.raises(ValueError, match=f"{switch} must be True or False, got {value!r}"):
        AdaMa(**{switch: value})
    assert getattr(AdaMa(**{switch: np.bool_(True)}), switch) is True


# --- no rate ever negative, NaN or infinite -------------------------------------------------------------------


def _adversarial(rng: np.random.Generator, size: int | None = None):
    specials = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, 1e308, -1e308, 1e-320, -1.0, 5e-324])
    values = rng.normal(size=size) * 10.0 ** rng.integers(-30, 30, size=size)
    mask = rng.random(size=size) < 0.3
    return np.where(mask, rng.choice(specials, size=size), values)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"m": 1.0},
        {"m": "auto", "auto_m_updates": 5, "order": 2},
        {"m": 1e-6, "alpha": 0.0, "order": "lookahead"},
        {"m": 1e6, "alpha": 0.5, "epsilon": 0.49},
        {"adapt_direction": False, "m": "auto", "auto_m_updates": 2},
        {"adapt_magnitude": False, "critic_lr": 1e-3, "actor_lr_norm": 1e-3},
    ],
)
@pytest.mark.parametrize("n_agents", [1, 3, 6])
def test_rates_stay_finite_and_nonnegative(kwargs: dict, n_agents: int) -> None:
    rng = np.random.default_rng(n_agents)
    controller = AdaMa(l=1e-2, **kwargs)
    controller.setup(n_agents)
    for _ in range(300):
        c = float(_adversarial(rng)) if controller.needs_critic_contribution else None
        d = _adversarial(rng, n_agents) if controller.needs_actor_contributions else None
        controller.step(c, d)
        rates = np.append(controller.actor_lrs, controller.critic_lr)
        assert np.all(np.isfinite(rates)) and np.all(rates >= 0)
        assert controller.actor_lr_norm > 0
        if controller.adapt_magnitude:
            assert 1e-2 * controller.epsilon * (1 - 1e-12) <= controller.critic_lr <= 1e-2 * (1 - controller.epsilon)
            assert controller.critic_lr + controller.actor_lr_norm == pytest.approx(1e-2, rel=1e-9)
        else:
            assert controller.critic_lr == 1e-3 and controller.actor_lr_norm == pytest.approx(1e-3, rel=1e-9)
