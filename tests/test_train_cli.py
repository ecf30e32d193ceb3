"""The README's training command: ``python -m sb3_adama.train``."""

import json
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch as th
from toy_envs import installed_simple_spread

from sb3_adama import MADDPG
from sb3_adama.envs.registry import resolve_env_id
from sb3_adama.train import T_975, main, parse_key_values, t_975, verdict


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


@pytest.mark.parametrize("name", ["module", "registry id"])
def test_train_on_a_pettingzoo_module_or_registry_id(name, tmp_path):
    env = installed_simple_spread()
    if name == "registry id":
        import pettingzoo

        # mpe2 1.2 registers mpe/simple_spread-v4 in PettingZoo's registry (1.28); elsewhere the same id is found as
        # the module mpe2.simple_spread_v<N>.
        env = "mpe/simple_spread-v" + env.rsplit("_v", 1)[1]
        assert hasattr(pettingzoo, "parallel_registry") or resolve_env_id(env) == env
    code = main([
        "--env", env, "--eval-episodes", "2", "--env-kwargs", "N=2", "continuous_actions=True", "max_cycles=10",
        "--timesteps", "200", "--output", str(tmp_path), "--hyperparams", "learning_starts=50", "batch_size=16",
        "--lr-controller", "fixed", "--no-progress-bar",
    ])
    assert code == 0
    assert MADDPG.load(tmp_path / "model.zip").policy.n_agents == 2


def test_bad_arguments():
    parsed = parse_key_values(["m=50", "order='lookahead'", "name=word"])
    assert parsed == {"m": 50, "order": "lookahead", "name": "word"}
    # YAML's words for booleans and null, as a shell user writes them.
    parsed = parse_key_values(["adapt_direction=false", "a=True", "b=TRUE", "c=null", "d=None", "e=falsey"])
    assert parsed == {"adapt_direction": False, "a": True, "b": True, "c": None, "d": None, "e": "falsey"}
    with pytest.raises(ValueError, match="key=value"):
        parse_key_values(["m"])
    # A misspelt boolean was a truthy string: `continuous_actions=Tru` asked for continuous actions by accident.
    for word, meant in (("Tru", "True"), ("fals", "False"), ("flase", "False"), ("nul", "None")):
        with pytest.raises(ValueError, match=rf"did you mean k={meant}\? .*quote it, \"k='{word}'\" on a command"):
            parse_key_values([f"k={word}"])
    assert parse_key_values(["k='Tru'", "j=one", "i=tree"]) == {"k": "Tru", "j": "one", "i": "tree"}


def test_an_unknown_env_is_one_message_with_the_forms_and_the_closest_names(tmp_path):
    # As a user runs it: no traceback, a non-zero exit, nothing written.
    spread = installed_simple_spread()
    misspelt = spread.replace("spread", "spred")
    commands = [
        ["sb3_adama.train", "--output", str(tmp_path / "out")],
        ["sb3_adama.experiments", "run", "--output", str(tmp_path / "out")],
        ["sb3_adama.zoo", "train", "--algo", "maddpg"],
    ]
    for command in commands:
        argv = [sys.executable, "-m", *command, "--env", misspelt]
        result = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert result.returncode != 0, command
        assert "Traceback" not in result.stderr, result.stderr
        for form in ("Gymnasium id", "PettingZoo registry id", "module with parallel_env"):
            assert form in result.stderr, (command, result.stderr)
        assert spread in result.stderr.split("Closest known names:")[1]
        assert not (tmp_path / "out").exists() and not (tmp_path / "logs").exists()


def test_train_prints_the_policys_return_next_to_random_actions(tmp_path, capsys):
    output = tmp_path / "my run"  # the tensorboard command it prints is one a shell takes as it is
    code = main([
        "--env", "gt", "--timesteps", "3000", "--output", str(output), "--hyperparams", "learning_starts=500",
        "--lr-controller", "fixed", "--no-progress-bar", "--eval-episodes", "20",
    ])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    found = re.findall(r"(?:trained policy|random actions) (\S+) ± \S+", out)
    trained, random = (float(value) for value in found)
    assert trained > random  # going together is learnt in a few thousand steps (test_learning.py)
    assert "policy is above random" in out and f"tensorboard --logdir '{output / 'tb'}'" in out


def test_the_verdict_needs_the_difference_to_stand_out_from_its_noise():
    random = np.array([-20.0, -18.0, -22.0, -19.0, -21.0])
    assert verdict(random + 5.0 + np.array([0.1, -0.1, 0.2, -0.2, 0.0]), random) == "the policy is above random"
    assert "BELOW random" in verdict(random - 5.0, random)
    # A higher mean that one lucky episode makes is not "above random".
    lucky = random + np.array([30.0, -5.0, -5.0, -5.0, -5.0])
    assert lucky.mean() > random.mean() and "NOT clearly above random" in verdict(lucky, random)
    assert "too few" in verdict(random[:1] + 5.0, random[:1])
    # Two episodes, the difference 3 standard errors from 0: "above" by twice the standard error, wrongly about
    # 30% of the time with no difference at all; Student's t with one degree of freedom asks 12.7.
    two = np.array([1.0, 3.0])
    assert "NOT clearly above random" in verdict(two, 0 * two) and "± 12.71 over 2 episodes" in verdict(two, 0 * two)
    assert verdict(np.array([10.0, 10.5]), np.zeros(2)) == "the policy is above random"


def test_the_verdicts_t_quantiles_are_students():
    stats = pytest.importorskip("scipy.stats")
    for degrees in T_975:
        assert t_975(degrees) == pytest.approx(stats.t.ppf(0.975, degrees), abs=2e-3)
    for degrees in (11, 13, 25, 45, 100, 500):  # between rows: the row below's, never a narrower interval
        assert stats.t.ppf(0.975, degrees) <= t_975(degrees) < stats.t.ppf(0.975, degrees) + 0.05


def _train(out, *extra):
    argv = ["--timesteps", "200", "--output", str(out), "--eval-episodes", "0", "--no-progress-bar"]
    return main([*argv, "--hyperparams", "learning_starts=50", "batch_size=16", *extra])


def test_a_second_run_into_the_same_output_keeps_the_first_model_unless_told_to_overwrite(
    tmp_path, capsys, monkeypatch
):
    out = tmp_path / "run"
    assert _train(out) == 0
    model_bytes, config = (out / "model.zip").read_bytes(), json.loads((out / "config.json").read_text())
    assert config["device"] == str(MADDPG.load(out / "model.zip", device="auto").device)  # not "auto"
    assert config["optimizer"] == "torch.optim.adam.Adam"
    # Refused before anything is touched, also when the second run would have failed later (gamma="abc").
    for extra in ([], ["gamma=abc"], ["--env", "Pendulum-v1"]):
        with pytest.raises(SystemExit) as refused:
            _train(out, *extra)
        assert refused.value.code == 2
        assert (out / "model.zip").read_bytes() == model_bytes
        assert json.loads((out / "config.json").read_text()) == config
    assert "--overwrite" in capsys.readouterr().err
    (old_logs,) = (out / "tb").iterdir()
    assert _train(out, "--env", "Pendulum-v1", "--overwrite") == 0
    # The replaced run's curves go with it: one tensorboard run, the new one's (SB3 would have added MADDPG_2).
    (new_logs,) = (out / "tb").iterdir()
    assert new_logs.name == old_logs.name and any(new_logs.iterdir())
    assert json.loads((out / "config.json").read_text())["env"] == "Pendulum-v1"
    assert MADDPG.load(out / "model.zip").observation_space.shape == (3,)

    # A replacing run that fails or is interrupted while training puts the run it was replacing back in place
    # (the old code deleted it before training: Ctrl-C left no model at all).
    saved = {name: (out / name).read_bytes() for name in ("model.zip", "config.json")}
    (logs,) = (out / "tb").iterdir()
    events = sorted(path.name for path in logs.iterdir())
    real_learn = MADDPG.learn

    def fail(error):
        def learn(self, *args, **kwargs):
            real_learn(self, 60, progress_bar=False)  # some training first: its logs and steps must not stay
            raise error

        return learn

    monkeypatch.setattr(MADDPG, "learn", fail(RuntimeError("broken")))
    with pytest.raises(RuntimeError, match="broken"):
        _train(out, "gamma=0.5", "--overwrite")
    assert "the run it was replacing is back" in capsys.readouterr().err
    monkeypatch.setattr(MADDPG, "learn", fail(KeyboardInterrupt()))
    for attempt in ("interrupted", "interrupted_2"):  # a second interruption keeps the first's run too
        assert _train(out, "gamma=0.5", "--overwrite") == 130
        err = capsys.readouterr().err
        so_far = "the run so far (its model, config.json and tensorboard logs) is in"
        assert f"Interrupted at 60 of 200 env steps: {so_far} {out / attempt}; the run it was replacing is back" in err
        assert MADDPG.load(out / attempt / "model.zip").gamma == 0.5
        config = json.loads((out / attempt / "config.json").read_text())
        assert config["interrupted_at"] == 60 and "gamma=0.5" in config["hyperparams"]
        assert any((out / attempt / "tb").rglob("events.out.tfevents.*"))
        assert {name: (out / name).read_bytes() for name in ("model.zip", "config.json")} == saved
        assert [path.name for path in (out / "tb").iterdir()] == [logs.name]
        assert sorted(path.name for path in logs.iterdir()) == events
        assert not (out / ".replaced").exists()
    # Into a fresh output: the interrupted run is kept beside nothing, and a plain rerun leaves it alone.
    fresh = tmp_path / "fresh"
    assert _train(fresh) == 130 and "run it was replacing" not in capsys.readouterr().err
    monkeypatch.setattr(MADDPG, "learn", real_learn)
    assert _train(fresh) == 0 and (fresh / "model.zip").is_file() and (fresh / "interrupted" / "model.zip").is_file()

    # Killed while training (no handler ran): the next command finds the old run put aside and puts it back.
    (out / ".replaced").mkdir()
    for name in ("model.zip", "config.json"):
        (out / name).rename(out / ".replaced" / name)
    with pytest.raises(SystemExit):
        _train(out)  # refused: the model is back in OUTPUT
    assert {name: (out / name).read_bytes() for name in ("model.zip", "config.json")} == saved


@pytest.mark.slow
def test_kill_stops_an_overwriting_run_as_ctrl_c_does_and_loses_nothing(tmp_path):
    # `kill <pid>` (SIGTERM) left OUTPUT without a model: the old run put aside in .replaced/, the new one not saved.
    out = tmp_path / "run"
    assert _train(out) == 0
    saved = {name: (out / name).read_bytes() for name in ("model.zip", "config.json")}
    old_logs = {path.name for path in (out / "tb").rglob("events.out.tfevents.*")}
    command = [
        sys.executable, "-m", "sb3_adama.train", "--timesteps", "1000000", "--output", str(out), "--overwrite",
        "--eval-episodes", "0", "--no-progress-bar", "--hyperparams", "learning_starts=50", "batch_size=16",
    ]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # Killed once it is training (gradient steps taken and logged), not while it starts up.
        deadline = time.monotonic() + 120
        logs = (out / "tb").rglob
        while not any(path.name not in old_logs and path.stat().st_size > 500 for path in logs("events.out.*")):
            assert process.poll() is None and time.monotonic() < deadline, process.communicate()
            time.sleep(0.2)
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == 143, err
    assert "Interrupted (SIGTERM) at" in err and "the run it was replacing is back" in err and "Traceback" not in err
    assert {name: (out / name).read_bytes() for name in ("model.zip", "config.json")} == saved
    assert not (out / ".replaced").exists()
    so_far = MADDPG.load(out / "interrupted" / "model.zip")
    assert 50 < so_far.num_timesteps < 1_000_000 and so_far._n_updates > 0
    assert json.loads((out / "interrupted" / "config.json").read_text())["interrupted_at"] == so_far.num_timesteps


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--env", "CartPole-v1"], "Discrete"),  # SB3's assertion on the action space, as one line
        # mpe2 by name, with its default discrete actions: how to ask for the continuous ones on this command line
        (["--env", installed_simple_spread()], "--env-kwargs continuous_actions=True"),
        (["--timesteps", "0"], "--timesteps"),
        (["--hyperparams", "gamma=abc"], "gamma must be"),
        (["--hyperparams", "batch_size=0"], "batch_size"),
        (["--hyperparams", "gama=0.9"], "--hyperparams gama (did you mean gamma?): not an argument of MADDPG"),
        (["--hyperparams", "learning_rate=0.5"], "set it with --learning-rate, not --hyperparams"),
        (["--device", "cuda9"], "--device 'cuda9' is not a torch device"),
        (["--env-kwargs", "continuous_actions=Tru"], "did you mean continuous_actions=True?"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(argv, message, tmp_path):
    command = [sys.executable, "-m", "sb3_adama.train", "--output", str(tmp_path / "out"), "--no-progress-bar", *argv]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and message in result.stderr, result.stderr
    assert not (tmp_path / "out").exists()


def test_policy_kwargs_as_the_experiment_runner_and_rl_zoo_write_them(tmp_path, capsys):
    kwargs = "policy_kwargs=dict(net_arch=[16], activation_fn=nn.Tanh, optimizer_class=th.optim.SGD)"
    assert _train(tmp_path, kwargs) == 0
    model = MADDPG.load(tmp_path / "model.zip")
    actor = model.actors[0]
    assert [m.out_features for m in actor.modules() if hasattr(m, "out_features")][0] == 16
    assert any(type(m).__name__ == "Tanh" for m in actor.modules())
    assert type(model.policy.critic_optimizer) is th.optim.SGD  # the string's optimizer, not --optimizer's default
    with pytest.raises(SystemExit):
        _train(tmp_path / "other", kwargs, "--optimizer", "adam")
    assert "disagree" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["a file", "under a file"])
def test_an_output_that_is_no_folder_is_one_line(where, tmp_path):
    (tmp_path / "file").write_text("mine")
    output = tmp_path / "file" if where == "a file" else tmp_path / "file" / "run"
    command = [sys.executable, "-m", "sb3_adama.train", "--output", str(output), "--timesteps", "10"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert f"{str(tmp_path / 'file')!r} is a file, not a folder" in result.stderr
    assert (tmp_path / "file").read_text() == "mine"


def test_a_budget_before_learning_starts_is_warned_about(tmp_path, capsys):
    assert _train(tmp_path / "run", "learning_starts=500") == 0
    assert "ends before learning starts (learning_starts=500)" in capsys.readouterr().err
