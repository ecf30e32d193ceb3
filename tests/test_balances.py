"""AdaMa's balances without m (``balance=``): safeguards, scale invariance, hand-worked steps, and eq. (2) kept."""

import math
import pickle

import numpy as np
import pytest

from sb3_adama import AdaMa
from sb3_adama.common.lr_controllers import BALANCES

WITHOUT_M = [balance for balance in BALANCES if balance != "eq2"]
NASTY = [0.0, -3.0, float("nan"), float("inf"), -float("inf"), 1e308, 1e-308, 5e-324]


def check_rates(controller: AdaMa) -> None:
    budget, eps = controller.l, controller.epsilon
    lrs = controller.actor_lrs
    assert math.isfinite(controller.critic_lr) and np.all(np.isfinite(lrs)) and np.all(lrs >= 0)
    assert budget * eps * (1 - 1e-9) <= controller.critic_lr <= budget * (1 - eps) * (1 + 1e-9)
    assert math.isclose(controller.critic_lr + np.linalg.norm(lrs), budget, rel_tol=1e-9)


@pytest.mark.parametrize("balance", BALANCES)
def test_zero_nan_negative_and_huge_contributions_keep_every_rate_valid(balance):
    controller = AdaMa(l=0.02, balance=balance, auto_m_updates=3)
    controller.setup(3)
    rng = np.random.default_rng(0)
    for k in range(400):
        c = NASTY[k % len(NASTY)] if k % 2 else float(rng.lognormal(0, 3))
        d = rng.lognormal(0, 3, 3) * rng.choice([-1, 1], 3)
        if k % 3 == 0:
            d[k % 3] = NASTY[(k // 3) % len(NASTY)]
        controller.step(c, d)
        check_rates(controller)
        if controller.critic_share is not None:
            assert math.isfinite(controller.critic_share) and controller.critic_share >= 0


@pytest.mark.parametrize("balance", ["tracking", "relative", "rank"])
def test_the_rates_do_not_depend_on_the_contributions_scale(balance):
    # The point of a balance without m: contributions 10^4 times larger (SGD against Adam) give the same rates.
    rng = np.random.default_rng(1)
    critic = rng.lognormal(0, 1, 300)
    actors = rng.lognormal(0, 1, (300, 2))
    runs = []
    for scale in (1.0, 1e4):
        controller = AdaMa(l=0.01, balance=balance)
        controller.setup(2)
        for c, d in zip(critic, actors, strict=True):
            controller.step(c * scale, d * (scale if balance != "relative" else 1 / scale))
        runs.append((controller.critic_lr, controller.actor_lrs.copy()))
    assert math.isclose(runs[0][0], runs[1][0], rel_tol=1e-9)
    np.testing.assert_allclose(runs[0][1], runs[1][1], rtol=1e-9)


def test_tracking_by_hand():
    # s = |c| / (2 c̄), c̄ the bias-corrected running mean of the contributions before this one.
    controller = AdaMa(l=1.0, balance="tracking", alpha=0.5, epsilon=0.1, adapt_direction=False)
    controller.setup(1)
    controller.step(2.0, None)  # no mean yet: l_c stays 0.5
    assert controller.critic_lr == 0.5 and controller.critic_share is None
    controller.step(1.0, None)  # c̄ = 2: s = 1/4, l_c = 0.5 * 0.5 + 0.5 * 0.25
    assert controller.critic_share == 0.25 and math.isclose(controller.critic_lr, 0.375)
    # c̄ = (0.99 * 0.01 * 2 + 0.01 * 1) / (1 - 0.99^2), s = 8 / (2 c̄) clipped to 0.9
    mean = (0.99 * 0.01 * 2 + 0.01 * 1) / (1 - 0.99**2)
    controller.step(8.0, None)
    assert math.isclose(controller.critic_share, 8 / (2 * mean))
    assert math.isclose(controller.critic_lr, 0.5 * 0.375 + 0.5 * 0.9)
    assert math.isclose(controller.actor_lrs[0], 1 - controller.critic_lr)


def test_relative_and_share_by_hand():
    relative = AdaMa(l=1.0, balance="relative", alpha=0.0, adapt_direction=False)
    relative.setup(2)
    relative.step(4.0, np.array([3.0, -4.0]))  # means start: ||d+|| = 3
    relative.step(2.0, np.array([6.0, 0.0]))  # ρ_c = 2 / 4, ρ_a = 6 / 3: s = 0.5 / 2.5
    assert math.isclose(relative.critic_share, 0.2) and math.isclose(relative.critic_lr, 0.2)
    share = AdaMa(l=1.0, balance="share", alpha=0.0, adapt_direction=False)
    share.setup(2)
    share.step(-1.0, np.array([3.0, -4.0]))  # |c| / (|c| + ||d+||) = 1 / 4
    assert math.isclose(share.critic_share, 0.25) and math.isclose(share.critic_lr, 0.25)


def test_rank_by_hand():
    controller = AdaMa(l=1.0, balance="rank", alpha=0.0, rank_window=4, adapt_direction=False)
    controller.setup(1)
    for c in (1.0, 2.0, 3.0):  # fewer than min(10, window) = 4 contributions: unchanged
        controller.step(c, None)
        assert controller.critic_lr == 0.5
    controller.step(4.0, None)  # window [1, 2, 3] is still 3 long
    controller.step(2.0, None)  # window [1, 2, 3, 4]: below 1, equal 1 -> 1.5 / 4
    assert math.isclose(controller.critic_share, 0.375)
    controller.step(10.0, None)  # window [2, 3, 4, 2]: all below -> 1, clipped to 0.9
    assert controller.critic_share == 1.0 and math.isclose(controller.critic_lr, 0.9)


def test_m_belongs_to_eq2_only_and_eq2_is_the_default():
    for balance in WITHOUT_M:
        with pytest.raises(ValueError, match="m is the scale of eq. \\(2\\)"):
            AdaMa(balance=balance, m=10)
    with pytest.raises(ValueError, match="balance must be one of"):
        AdaMa(balance="nope")
    assert AdaMa().balance == "eq2" and AdaMa().auto_m and AdaMa(m=5).m == 5
    assert AdaMa(balance="relative").needs_actor_contributions and AdaMa(balance="share").needs_actor_contributions
    assert not AdaMa(balance="rank", adapt_direction=False).needs_actor_contributions


@pytest.mark.parametrize("balance", BALANCES)
def test_pickle_mid_run_continues_identically(balance):
    rng = np.random.default_rng(2)
    steps = [(float(rng.lognormal()), rng.lognormal(size=3)) for _ in range(200)]
    straight = AdaMa(balance=balance)
    straight.setup(3)
    resumed = AdaMa(balance=balance)
    resumed.setup(3)
    for c, d in steps[:120]:
        straight.step(c, d)
        resumed.step(c, d)
    resumed = pickle.loads(pickle.dumps(resumed))
    for c, d in steps[120:]:
        straight.step(c, d)
        resumed.step(c, d)
    assert straight.critic_lr == resumed.critic_lr and np.array_equal(straight.actor_lrs, resumed.actor_lrs)


def test_a_controller_saved_before_the_balances_loads_as_eq2():
    controller = AdaMa(m=3.0)
    controller.setup(2)
    state = controller.__getstate__()
    for key in ("balance", "scale_beta", "rank_window", "critic_share", "_critic_mean", "_critic_weight",
                "_actor_mean", "_actor_weight", "_recent_critic"):  # fmt: skip
        state.pop(key)
    old = AdaMa.__new__(AdaMa)
    old.__setstate__(state)
    old.step(6.0, np.array([1.0, 2.0]))
    controller.step(6.0, np.array([1.0, 2.0]))
    assert old.balance == "eq2" and old.critic_lr == controller.critic_lr
