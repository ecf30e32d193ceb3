"""The rl-zoo configs hold the paper's Tables 1 and 2, every entry builds a model, and rl-zoo runs them."""

import argparse
import os
import pathlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import optuna
import pytest
import torch as th
import yaml
from toy_envs import installed_simple_spread

import sb3_adama
from sb3_adama import DOP, MADDPG, AdaMa, FixedLR
from sb3_adama.common.lr_controllers import LR_CONTROLLER_ALIASES, make_lr_controller
from sb3_adama.zoo import convert_lr_controller_params, main, sample_lr_controller_params

ROOT = pathlib.Path(__file__).resolve().parents[1]
GT = "sb3_adama/GoingTogether-v0"
CONFIGS = {"maddpg": ROOT / "zoo_configs" / "maddpg.yml", "dop": ROOT / "zoo_configs" / "dop.yml"}
ENTRIES = [(algo, env_id) for algo, path in CONFIGS.items() for env_id in yaml.safe_load(path.read_text())]

# Table 1: horizon, gamma, buffer size, l_c and ||l_a|| of Fixed lr's grid search, m.
TABLE_1 = {
    "sb3_adama/GoingTogether-v0": (10, 0.96, 500_000, 8e-3, 3e-3, 10),
    "sb3_adama/CooperativeNavigation-v0": (6, 0.9, 500_000, 9e-3, 2e-3, 5),
    "sb3_adama/PredatorPrey-v0": (20, 0.97, 1_000_000, 7e-3, 2e-3, 50),
    "sb3_adama/Clustering-v0": (10, 0.95, 1_000_000, 8e-3, 1e-3, 80),
}


def entry(algo, env_id):
    return yaml.safe_load(CONFIGS[algo].read_text())[env_id]


def build_with_rl_zoo(algo, env_id, tmp_path, **overrides):
    """The model rl-zoo's ExperimentManager builds from the entry (what `train` would train)."""
    from rl_zoo3.exp_manager import ExperimentManager

    from sb3_adama.zoo import register

    register()
    manager = ExperimentManager(
        argparse.Namespace(), algo, env_id, str(tmp_path), eval_freq=-1, hyperparams={"buffer_size": 1000, **overrides},
        config=str(CONFIGS[algo]), seed=0, verbose=0, device="cpu",
    )  # fmt: skip
    model, _ = manager.setup_experiment()
    return model


@pytest.mark.parametrize(("algo", "env_id"), ENTRIES)
def test_every_config_entry_builds_a_model(algo, env_id, tmp_path):
    model = build_with_rl_zoo(algo, env_id, tmp_path)
    assert type(model) is {"maddpg": MADDPG, "dop": DOP}[algo]
    controller = model.lr_controller
    assert isinstance(controller, AdaMa) and controller.adapt_direction and controller.adapt_magnitude
    assert type(model.policy.critic_optimizer) is th.optim.SGD and type(model.policy.actors_optimizer) is th.optim.SGD
    assert model.batch_size == 1024
    assert model.policy_kwargs["net_arch"] == [64, 64] and model.policy_kwargs["activation_fn"] is th.nn.ReLU
    assert (controller.alpha, model.train_freq.frequency, model.gradient_steps) == (0.99, 1, 1)
    # The paper's eq. (1) as written, not the package's default floor, in every method the entry switches between.
    raw_controllers = entry(algo, env_id)["lr_controller_kwargs"]
    assert controller.actor_floor == 0
    for alias in ("adama", "adaptive_direction", "adaptive_magnitude"):
        assert make_lr_controller(alias, raw_controllers, 1.0).actor_floor == 0
    if env_id in TABLE_1:
        horizon, gamma, buffer_size, critic_lr, actor_lr_norm, m = TABLE_1[env_id]
        raw = entry(algo, env_id)
        assert raw["env_kwargs"]["horizon"] == horizon and raw["buffer_size"] == buffer_size
        assert model.gamma == gamma and (controller.l, controller.m, controller.epsilon) == (1e-2, m, 0.1)
        assert (model.tau, model.target_update_interval) == (1.0, 20)
        assert (model.exploration_final_eps, model.exploration_episodes) == (0.1, 10_000)
        fixed = make_lr_controller("fixed", raw["lr_controller_kwargs"], 1.0)
        assert (fixed.critic_lr, fixed.fixed_actor_lr_norm) == (critic_lr, actor_lr_norm)
    else:
        from sb3_adama.envs.mamujoco import table2_kwargs

        table = table2_kwargs(algo, env_id, "adama")
        assert model.gamma == table["gamma"] and controller.l == table["learning_rate"]
        assert (controller.m, controller.epsilon) == (table["lr_controller_kwargs"]["m"], 0.05)
        assert (model.tau, model.target_update_interval, model.exploration_episodes) == (0.02, 1, 1000)
        sgd = table2_kwargs(algo, env_id, "sgd")["lr_controller_kwargs"]
        fixed = make_lr_controller("fixed", entry(algo, env_id)["lr_controller_kwargs"], 1.0)
        assert fixed.critic_lr == pytest.approx(sgd["critic_lr"])
        assert fixed.fixed_actor_lr_norm == pytest.approx(sgd["actor_lr_norm"])


def test_changing_lr_controller_alone_switches_to_every_method(tmp_path):
    raw = entry("maddpg", "sb3_adama/PredatorPrey-v0")["lr_controller_kwargs"]
    assert set(raw) == set(LR_CONTROLLER_ALIASES)
    model = build_with_rl_zoo("maddpg", "sb3_adama/PredatorPrey-v0", tmp_path, lr_controller="fixed")
    assert isinstance(model.lr_controller, FixedLR)
    np.testing.assert_allclose(model.lr_controller.actor_lrs, [2e-3 / 2] * 4)  # ||l_a|| / sqrt(N)
    direction = make_lr_controller("adaptive_direction", raw, 1.0)
    assert (direction.critic_lr, direction.adapt_magnitude, direction.alpha) == (7e-3, False, 0.99)
    with pytest.raises(ValueError, match="add an entry 'fixed'"):
        make_lr_controller("fixed", {"adama": {"m": 1.0}}, 1.0)
    with pytest.raises(ValueError, match="mixes"):
        make_lr_controller("adama", {"adama": {"m": 1.0}, "m": 2.0}, 1.0)


def run_cli(*args, cwd, timeout=240):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    result = subprocess.run(
        [sys.executable, "-m", "sb3_adama.zoo", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result.stdout + result.stderr


def test_launcher_trains_1k_steps_from_a_config_then_enjoy_replays_it(tmp_path):
    run_cli(
        "train", "--algo", "maddpg", "--env", "sb3_adama/GoingTogether-v0", "--conf-file", str(CONFIGS["maddpg"]),
        "-n", "1000", "-params", "learning_starts:200", "batch_size:64", "--eval-freq", "500", "--eval-episodes", "2",
        "--save-freq", "500", "-tb", "tb", "-f", "logs", "--seed", "0", cwd=tmp_path,
    )  # fmt: skip
    run = tmp_path / "logs" / "maddpg" / "sb3_adama-GoingTogether-v0_1"
    assert (run / "sb3_adama-GoingTogether-v0.zip").is_file() and (run / "rl_model_1000_steps.zip").is_file()
    evaluations = np.load(run / "evaluations.npz")
    np.testing.assert_array_equal(evaluations["timesteps"], [500, 1000])
    model = MADDPG.load(run / "sb3_adama-GoingTogether-v0.zip")
    assert model.num_timesteps == 1000 and model._n_updates > 50 and model.lr_controller.m == 10
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (events,) = (tmp_path / "tb" / "sb3_adama-GoingTogether-v0").glob("MADDPG_1")
    accumulator = EventAccumulator(str(events))
    accumulator.Reload()
    assert {"lr/critic", "lr/actor_direction/agent_0", "eval/mean_reward"} <= set(accumulator.Tags()["scalars"])

    out = run_cli(
        "enjoy", "--algo", "maddpg", "--env", "sb3_adama/GoingTogether-v0", "-f", "logs", "--no-render", "-n", "30",
        "--deterministic", "--no-progress", cwd=tmp_path,
    )  # fmt: skip
    assert "3 Episodes" in out and "Mean reward" in out
    # rl-zoo's plotting scripts read the same logs.
    run_cli(
        "all_plots", "-a", "maddpg", "-e", "GoingTogether", "-f", "logs", "--no-display", "-o", "plots", cwd=tmp_path
    )
    assert (tmp_path / "plots.pkl").is_file()


def test_optimize_tunes_the_configured_controller(tmp_path):
    storage = f"sqlite:///{tmp_path / 'new folder' / 'optuna.db'}"  # its folder made (SQLite makes only the file)
    run_cli(
        "train", "--algo", "maddpg", "--env", "sb3_adama/GoingTogether-v0", "--conf-file", str(CONFIGS["maddpg"]),
        "-n", "300", "-params", "learning_starts:100", "batch_size:32", "lr_controller:'fixed'", "-optimize",
        "--n-trials", "2", "--n-evaluations", "1", "--eval-episodes", "2", "--storage", storage,
        "--study-name", "fixed", "--sampler", "random", "--pruner", "none", "--no-optim-plots", "-f", "logs",
        "--seed", "0", cwd=tmp_path,
    )  # fmt: skip
    trials = optuna.load_study(study_name="fixed", storage=storage).trials
    assert len(trials) == 2 and all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    for trial in trials:
        assert trial.params["lr_controller"] == "fixed"
        assert 1e-3 <= trial.params["critic_lr"] <= 1e-2 and 1e-3 <= trial.params["actor_lr_norm"] <= 1e-2
        # --trial-id rebuilds the whole controller from the trial's parameters.
        rebuilt = convert_lr_controller_params(trial.params)
        controller = make_lr_controller(rebuilt["lr_controller"], rebuilt["lr_controller_kwargs"], 1.0)
        assert controller.critic_lr == trial.params["critic_lr"]
    # -optimize trains no model in its run folder: removed, so that `enjoy` looks at the last trained run.
    assert not list((tmp_path / "logs" / "maddpg").glob("sb3_adama-GoingTogether-v0_*"))


def test_sampler_tunes_m_and_keeps_the_other_adama_settings():
    study = optuna.create_study()
    settings = entry("maddpg", "sb3_adama/Clustering-v0")
    # What rl-zoo writes into a study it creates.
    study.set_user_attr("lr_controller", "adama")
    study.set_user_attr("lr_controller_kwargs", str(settings["lr_controller_kwargs"]))
    sampled = sample_lr_controller_params(study.ask(), 16, 1, {})
    kwargs = sampled["lr_controller_kwargs"]
    assert sampled["lr_controller"] == "adama" and 1.0 <= kwargs["m"] <= 1000.0 and kwargs["m"] != 80
    assert (kwargs["l"], kwargs["alpha"], kwargs["epsilon"]) == (1e-2, 0.99, 0.1)
    with pytest.raises(ValueError, match="user attribute"):
        sample_lr_controller_params(optuna.create_study().ask(), 16, 1, {})
    # An entry without lr_controller trains the default controller, AdaMa: rl-zoo's study (it records the command)
    # has no lr_controller attribute then, and m is tuned.
    study = optuna.create_study()
    study.set_user_attr("command", "python -m sb3_adama.zoo train -optimize")
    study.set_user_attr("batch_size", "32")
    sampled = sample_lr_controller_params(study.ask(), 16, 1, {})
    assert sampled["lr_controller"] == "adama" and set(sampled["lr_controller_kwargs"]) == {"l"}  # m: "auto"
    # With m = "auto" (the default), the run chooses m: l, the one rate left, is tuned, and m stays "auto".
    study = optuna.create_study()
    study.set_user_attr("lr_controller", "adama")
    study.set_user_attr("lr_controller_kwargs", str({"m": "auto", "alpha": 0.99}))
    for _ in range(5):
        kwargs = sample_lr_controller_params(study.ask(), 16, 1, {})["lr_controller_kwargs"]
        assert kwargs["m"] == "auto" and kwargs["alpha"] == 0.99 and 1e-3 <= kwargs["l"] <= 1e-1
        controller = make_lr_controller("adama", kwargs, 1.0)
        assert "m='auto'" in repr(controller) and controller.l == kwargs["l"]


def test_launcher_help_and_unknown_script(capsys):
    assert main(["--help"]) == 0
    assert "--algo maddpg" in capsys.readouterr().out
    assert main(["bogus"]) == 2
    assert "unknown script 'bogus'" in capsys.readouterr().err
    assert "sb3_adama/GoingTogether-v0" in gym.registry and sb3_adama.MADDPG is MADDPG


def test_train_defaults_to_the_packages_config_and_checks_it_before_rl_zoo_runs(tmp_path, capsys):
    from sb3_adama.experiments.config import default_config
    from sb3_adama.zoo import _with_config

    args = _with_config(["--algo", "maddpg", "--env", "sb3_adama/GoingTogether-v0"], tmp_path)
    assert args[args.index("--conf-file") + 1] == str(default_config("maddpg"))
    assert args[-2:] == ["--eval-env-kwargs", "horizon:10"]  # the entry's env_kwargs
    td3 = ["--algo", "td3", "--env", "Pendulum-v1"]
    assert _with_config(td3, tmp_path) == td3
    # A config without the env's entry (dop.yml holds the paper's MuJoCo tasks) and a missing file: one line, rc 2.
    assert main(["train", "--algo", "dop", "--env", "sb3_adama/GoingTogether-v0", "-f", str(tmp_path)]) == 2
    assert "has no entry for 'sb3_adama/GoingTogether-v0'" in capsys.readouterr().err
    missing = ["--conf-file", str(tmp_path / "missing.yml")]
    assert main(["train", "--algo", "maddpg", "--env", "gt", "-f", str(tmp_path), *missing]) == 2
    assert "not found" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []
    # What rl-zoo itself accepts stays accepted: a "default" entry, a Python config (rl-zoo reads those).
    (tmp_path / "default.yml").write_text("default:\n  n_timesteps: 100\n  policy: MlpPolicy\n")
    assert _with_config(["--algo", "maddpg", "--env", "gt", "--conf-file", str(tmp_path / "default.yml")], tmp_path)
    python_config = ["--algo", "maddpg", "--env", "gt", "--conf-file", "mypackage.hyperparams"]
    assert _with_config(python_config, tmp_path) == python_config
    (tmp_path / "empty.yml").write_text("gt:\n")  # an entry with no keys: said here, not by rl-zoo's TypeError
    with pytest.raises(ValueError, match="'gt' of .*empty.yml is None, not a mapping of hyperparameters"):
        _with_config(["--algo", "maddpg", "--env", "gt", "--conf-file", str(tmp_path / "empty.yml")], tmp_path)
    # rl-zoo deletes n_timesteps (-n or not) and passes policy to the constructor: said here, not by its KeyError.
    for entry, missing in (("{batch_size: 32}", "no n_timesteps and no policy"), ("{n_timesteps: 9}", "no policy")):
        (tmp_path / "part.yml").write_text(f"gt: {entry}\n")
        with pytest.raises(ValueError, match=f"'gt' of .*part.yml has {missing}: rl-zoo needs both"):
            _with_config(["--algo", "maddpg", "--env", "gt", "--conf-file", str(tmp_path / "part.yml")], tmp_path)
    given = ["-params", "policy:'MlpPolicy'", "n_timesteps:9"]  # -params gives rl-zoo what the entry lacks
    assert _with_config(["--algo", "maddpg", "--env", "gt", "--conf", str(tmp_path / "part.yml"), *given], tmp_path)
    (tmp_path / "lin.yml").write_text("gt: {n_timesteps: 9, policy: MlpPolicy, learning_rate: lin_1e-3}\n")
    with pytest.raises(ValueError, match="learning_rate 'lin_1e-3': maddpg's learning_rate is .* a number"):
        _with_config(["--algo", "maddpg", "--env", "gt", "--conf-file", str(tmp_path / "lin.yml")], tmp_path)
    lin = ["--algo", "maddpg", "--env", "gt", "--conf", str(tmp_path / "lin.yml"), "-params", "learning_rate:0.002"]
    assert _with_config(lin, tmp_path)  # replaced on the command line
    (tmp_path / "broken.yml").write_text("a: [1\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        _with_config(["--algo", "maddpg", "--env", "gt", "--conf-file", str(tmp_path / "broken.yml")], tmp_path)
    with pytest.raises(ValueError, match="--env is required"):
        _with_config(["--algo", "maddpg"], tmp_path)


def test_train_finds_an_entry_by_another_name_and_evaluates_on_the_entrys_env_kwargs(tmp_path):
    """
    rl-zoo looks up the canonical name only, and builds its evaluation env from the command line's --env-kwargs
    only: an entry keyed `gt:` is found (as the package's other tools find it), and its env_kwargs make the
    evaluation env too (evaluated on 5-step episodes, as trained, not on the scenario's default 10).
    """
    from sb3_adama.zoo import _with_config

    entry = {"n_timesteps": 200, "policy": "MlpPolicy", "env_kwargs": {"horizon": 5}, "learning_starts": 50,
             "batch_size": 16, "lr_controller": "fixed"}  # fmt: skip
    (tmp_path / "short.yml").write_text(yaml.safe_dump({"gt": entry}))
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    args = _with_config(["--algo", "maddpg", "--env", GT, "--conf-file", str(tmp_path / "short.yml")], scratch)
    assert args[-2:] == ["--eval-env-kwargs", "horizon:5"]
    assert yaml.safe_load((scratch / "short.yml").read_text()) == {GT: entry}
    assert args[args.index("--conf-file") + 1] == str(scratch / "short.yml")
    # The config's path in each form argparse takes: replaced by the renamed copy, once.
    for form in (["--conf-file=" + str(tmp_path / "short.yml")], ["--conf", str(tmp_path / "short.yml")],
                 ["-conf", str(tmp_path / "short.yml")]):  # fmt: skip
        args = _with_config(["--algo", "maddpg", "--env", GT, *form, "-n", "10"], scratch)
        assert args == ["--algo", "maddpg", "--env", GT, "-n", "10", "--conf-file", str(scratch / "short.yml"),
                        "--eval-env-kwargs", "horizon:5"]  # fmt: skip
    # The command line's env kwargs stay rl-zoo's to apply (it applies them to both envs).
    short = ["--algo", "maddpg", "--env", GT, "--conf-file", str(tmp_path / "short.yml")]
    for given in (["--env-kwargs", "horizon:3"], ["--env-kw", "horizon:3"], ["--eval-env-kwargs", "horizon:3"],
                  ["-params", "batch_size:8", "env_kwargs:dict(horizon=3)"]):  # fmt: skip
        assert "--eval-env-kwargs" not in _with_config(short + given, scratch)[len(short) + len(given) :]
    assert _with_config(short + ["-params", "batch_size:8"], scratch)[-2:] == ["--eval-env-kwargs", "horizon:5"]
    # Values rl-zoo evaluates back as they were, or a clear error.
    odd = {**entry, "env_kwargs": {"a": float("inf"), "b": "x:y", "c": [1, {"d": None}], "e": True}}
    (tmp_path / "odd.yml").write_text(yaml.safe_dump({GT: odd}))
    args = _with_config(["--algo", "maddpg", "--env", GT, "--conf-file", str(tmp_path / "odd.yml")], scratch)
    values = args[args.index("--eval-env-kwargs") + 1 :]
    assert {v.split(":", 1)[0]: eval(v.split(":", 1)[1]) for v in values} == odd["env_kwargs"]  # as rl-zoo reads them
    dated = f"{GT}:\n  n_timesteps: 200\n  policy: MlpPolicy\n  env_kwargs: {{start: 2026-01-01}}\n"
    (tmp_path / "date.yml").write_text(dated)
    with pytest.raises(ValueError, match="env_kwargs start=datetime.date.*cannot be handed to rl-zoo"):
        _with_config(["--algo", "maddpg", "--env", GT, "--conf-file", str(tmp_path / "date.yml")], scratch)
    (tmp_path / "twice.yml").write_text(yaml.safe_dump({"gt": entry, "going_together": entry}))
    with pytest.raises(ValueError, match="several entries for 'sb3_adama/GoingTogether-v0'"):
        _with_config(["--algo", "maddpg", "--env", GT, "--conf-file", str(tmp_path / "twice.yml")], scratch)

    run_cli(
        "train", "--algo", "maddpg", "--env", "gt", "--conf-file", str(tmp_path / "short.yml"), "--eval-freq", "100",
        "--eval-episodes", "2", "-f", "logs", "--seed", "0", "--no-progress", cwd=tmp_path,
    )  # fmt: skip
    evaluations = np.load(tmp_path / "logs" / "maddpg" / "sb3_adama-GoingTogether-v0_1" / "evaluations.npz")
    assert evaluations["ep_lengths"].tolist() == [[5, 5], [5, 5]]


def test_an_env_named_by_its_module_trains_and_is_replayed_by_enjoy(tmp_path):
    # The README's fourth form of env name: a module path, whose dot SB3 took for a file suffix (no .zip added).
    spread = installed_simple_spread()
    conf = tmp_path / "spread.yml"
    conf.write_text(yaml.safe_dump({spread: {
        "n_timesteps": 300, "policy": "MlpPolicy", "learning_starts": 100, "batch_size": 16,
        "env_kwargs": {"N": 2, "continuous_actions": True, "max_cycles": 10},
    }}))  # fmt: skip
    run_cli(
        "train", "--algo", "maddpg", "--env", spread, "--conf-file", str(conf), "--eval-freq", "200",
        "--eval-episodes", "2", "-f", "logs", "--seed", "0", "--no-progress", cwd=tmp_path,
    )  # fmt: skip
    run = tmp_path / "logs" / "maddpg" / f"{spread}_1"
    assert (run / f"{spread}.zip").is_file() and not (run / f"{spread}_2").exists()
    out = run_cli(
        "enjoy", "--algo", "maddpg", "--env", spread, "-f", "logs", "--no-render", "-n", "20", "--no-progress",
        "--env-kwargs", "N:2", "continuous_actions:True", "max_cycles:10", cwd=tmp_path,
    )  # fmt: skip
    assert "Episodes" in out


def test_train_refuses_a_budget_below_one_step_and_a_mistyped_key_before_rl_zoo_runs(tmp_path, capsys):
    for budget in (["-n", "0"], ["-n", "-5"], ["--n-timesteps=0"], ["-n0"], ["-n-5"], ["-n=0"], ["--n-ti", "0"]):
        # rl-zoo reads n <= 0 as "not given" and trained the entry's whole budget.
        assert main(["train", "--algo", "maddpg", "--env", "gt", "-f", str(tmp_path), *budget]) == 2
        assert "the budget must be at least 1 env step" in capsys.readouterr().err
    (tmp_path / "typo.yml").write_text("gt: {n_timesteps: 100, policy: MlpPolicy, batch_sise: 16}\n")
    conf = ["--conf-file", str(tmp_path / "typo.yml")]
    assert main(["train", "--algo", "maddpg", "--env", "gt", "-f", str(tmp_path / "logs"), *conf]) == 2
    assert "has batch_sise (did you mean batch_size?): neither one of rl-zoo's keys" in capsys.readouterr().err
    assert main(["train", "--algo", "maddpg", "--env", "gt", "-f", str(tmp_path), "-params", "gama:0.9"]) == 2
    assert "-params has gama (did you mean gamma?)" in capsys.readouterr().err
    schedule = ["-params", "learning_rate:'lin_1'"]
    assert main(["train", "--algo", "maddpg", "--env", "gt", "-f", str(tmp_path), *schedule]) == 2
    assert "learning_rate:'lin_1': maddpg's learning_rate is its controller's rate" in capsys.readouterr().err
    assert os.listdir(tmp_path) == ["typo.yml"]


def test_a_failed_train_leaves_no_empty_run_folder_for_enjoy_to_pick(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    short = ["train", "--algo", "maddpg", "--env", "gt", "-f", "logs", "-n", "300", "--no-progress", "-params",
             "learning_starts:100", "batch_size:16"]  # fmt: skip
    assert main(short) == 0
    # A value the constructor refuses: rl-zoo has made the run's folder by then (its _2).
    with pytest.raises(ValueError, match="Unknown lr_controller 'bogus'"):
        main([*short, "lr_controller:'bogus'"])
    runs = tmp_path / "logs" / "maddpg"
    assert sorted(path.name for path in runs.iterdir()) == ["sb3_adama-GoingTogether-v0_1"]
    out = run_cli("enjoy", "--algo", "maddpg", "--env", "gt", "-f", "logs", "--no-render", "-n", "20", cwd=tmp_path)
    assert "sb3_adama-GoingTogether-v0_1" in out
