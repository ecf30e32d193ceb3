"""Deterministic DOP: MADDPG's update with DOP's linearly decomposed critic, learning rates from AdaMa."""

from typing import ClassVar, TypeVar

from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_adama.dop.policies import DecomposedCritic, DOPPolicy, MlpPolicy
from sb3_adama.maddpg.maddpg import MADDPG
from sb3_adama.maddpg.policies import CriticEnsemble

SelfDOP = TypeVar("SelfDOP", bound="DOP")


class DOP(MADDPG):
    """
    Deterministic DOP whose learning rates come from a controller, by default AdaMa.

    Paper: Jiechuan Jiang and Zongqing Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning",
    AAMAS 2023, Section 4.5, which runs AdaMa on "the deterministic version of DOP"; DOP is Yihan Wang, Beining Han,
    Tonghan Wang, Heng Dong and Chongjie Zhang, "DOP: Off-Policy Multi-Agent Decomposed Policy Gradients",
    ICLR 2021.

    It is MADDPG (same arguments, same update, same AdaMa contributions) with DOP's critic: the joint critic
    Q(o, a) becomes the linearly decomposed

        Q_tot(s, a) = sum_i k_i(s) Q_i(o_i, a_i) + b(s),   k_i(s) >= 0                         (D1)

    (``sb3_adama.dop.policies.DecomposedCritic``), trained on MADDPG's TD loss of Q_tot with the target
    y = r + gamma (1 - done) Q_tot^-(s', pi^-(o')). The actors ascend J = mean Q_tot(s, pi_1(o_1), ..., pi_N(o_N)),
    so actor i's gradient is k_i(s) dQ_i/da_i da_i/dtheta_i: it climbs its own utility, weighted by its credit
    k_i(s), which is DOP's deterministic decomposed policy gradient. AdaMa's contributions take Q = Q_tot unchanged:
    the critic's contribution runs over all of its parameters (the Q_i, w and b), and each actor's over its own.

    Relation to the DOP paper: DOP's linear critic decomposition (numbered D1 here) and its deterministic policy
    gradient are kept; Q_i and the actors read the agent's current observation o_i where DOP uses its
    observation-action history tau_i (no recurrent networks), and k and b read the critic's input s (the global
    state on MaMuJoCo, via ``JointActionWrapper(append_state=True)``). "Deterministic" leaves out what belongs
    to stochastic DOP: no stochastic (softmax) policies and their decomposed stochastic policy gradient with a
    counterfactual baseline, and no off-policy tree-backup (TB(lambda)) critic target; the critic learns from
    one-step TD targets on replayed transitions, as in MADDPG (``n_steps`` gives n-step targets, still without
    importance corrections). The paper's settings for the
    MuJoCo tasks are in ``sb3_adama.envs.mamujoco.TABLE2["dop"]``.

    All arguments are MADDPG's (see :class:`sb3_adama.MADDPG`), except:

    :param policy: the policy model to use (``"MlpPolicy"``, :class:`sb3_adama.dop.DOPPolicy`, or a subclass)
    :param policy_kwargs: MADDPG's policy arguments, plus ``mixer_net_arch``, the hidden layers of w(s) and b(s)
        (default ``[64]``); ``net_arch``'s ``qf`` part sizes each Q_i
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    policy: DOPPolicy
    _decomposed_critic: ClassVar[bool] = True

    def _setup_model(self) -> None:
        super()._setup_model()
        critic = self.policy.critic
        critics = critic.critics if isinstance(critic, CriticEnsemble) else [critic]  # several: TD3's twin critics
        if not all(isinstance(q, DecomposedCritic) for q in critics):
            raise ValueError(
                f"DOP needs a policy with DOP's decomposed critic, got {type(self.policy).__name__} whose critic is "
                f"{type(critics[0]).__name__}. Use policy='MlpPolicy' (DOPPolicy), or MADDPG for a joint "
                "critic."
            )

    def learn(
        self: SelfDOP,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "DOP",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfDOP:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
