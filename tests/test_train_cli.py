"""The README's training command: ``python -m sb3_adama.train``."""

import json

import pytest

from sb3_adama import MADDPG
from sb3_adama.train import main, parse_key_values


def test_train_writes_model_config_and_tensorboard_logs(tmp_path):
    out = tmp_path / "run"
    code = main([
        "--env", "sb3_adama/GoingTogether-v0", "--timesteps", "600", "--n-envs", "2", "--output", str(out),
        "--hyperparams", "learning_starts=100", "batch_size=32", "--lr-controller-kwargs", "auto_m_updates=5",
        "--no-progress-bar",
    ])
    assert code == 0
    model = MADDPG.load(out / "model.zip")
    assert model.num_timesteps >= 600 and model._n_updates > 0
    assert json.loads((out / "config.json").read_text())["env"] == "sb3_adama/GoingTogether-v0"
    assert any((out / "tb").rglob("events.out.tfevents.*"))


def test_train_on_a_pettingzoo_module(tmp_path):
    code = main([
        "--env", "mpe2.simple_spread_v3", "--env-kwargs", "N=2", "continuous_actions=True", "max_cycles=10",
        "--timesteps", "200", "--output", str(tmp_path), "--hyperparams", "learning_starts=50", "batch_size=16",
        "--lr-controller", "fixed", "--no-progress-bar",
    ])
    assert code == 0
    assert MADDPG.load(tmp_path / "model.zip").policy.n_agents == 2


def test_bad_arguments():
    assert parse_key_values(["m=50", "order='lookahead'", "name=word"]) == {"m": 50, "order": "lookahead", "name": "word"}
    with pytest.raises(ValueError, match="key=value"):
        parse_key_values(["m"])
    with pytest.raises(ValueError, match="neither a registered Gymnasium id nor an importable"):
        main(["--env", "no_such_env_anywhere", "--timesteps", "10"])
