"""MADDPG with AdaMa learns the built-in "going together" task (seeded, small budget)."""

import numpy as np
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_adama import MADDPG
from sb3_adama.envs.mpe import make_vec_env


class RandomPolicy:
    def __init__(self, action_dim: int, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.action_dim = action_dim

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.rng.uniform(-1, 1, (obs.shape[0], self.action_dim)).astype(np.float32), None


def test_adama_beats_random_actions_on_going_together():
    model = MADDPG("MlpPolicy", make_vec_env("going_together", 1, seed=0), seed=0, exploration_episodes=500)
    model.learn(8_000)
    trained, _ = evaluate_policy(model, make_vec_env("going_together", 1, seed=100), n_eval_episodes=50, warn=False)
    random, _ = evaluate_policy(
        RandomPolicy(4, 0), make_vec_env("going_together", 1, seed=100), n_eval_episodes=50, warn=False
    )
    # Random actions score about -21 per episode; a team that walks to the landmark together about -11.
    assert trained > random + 5.0, (trained, random)
