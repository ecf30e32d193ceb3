"""The experiment runner: the paper's methods, seeded evaluations, resuming after an interruption."""

import csv
import json
import os
import pathlib
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch as th
from toy_envs import installed_simple_spread, without_actor_floor

from sb3_adama import AdaMa, FixedLR
from sb3_adama.experiments import METHODS, plan_runs, run_experiments
from sb3_adama.experiments.__main__ import main
from sb3_adama.experiments.runner import RunSpec, run_one

GT = "sb3_adama/GoingTogether-v0"
FAST = {"batch_size": 32, "learning_starts": 100, "buffer_size": 5000}


def plan(output, methods=("adama",), seeds=(0,), timesteps=400, hyperparams=None, **kwargs):
    return plan_runs(
        "maddpg", [GT], {GT: list(methods)}, seeds, output, timesteps=timesteps, eval_freq=200, eval_episodes=4,
        hyperparams=hyperparams or FAST, **kwargs,
    )  # fmt: skip


def build(spec: RunSpec):
    from sb3_adama import MADDPG
    from sb3_adama.envs.mpe import make_vec_env

    return MADDPG(env=make_vec_env(GT, 1, seed=0), seed=0, **spec.constructor_kwargs())


@pytest.mark.filterwarnings("ignore:AdaMa order=2")
def test_methods_follow_section_4_1(tmp_path):
    specs = {spec.method: spec for spec in plan(tmp_path, methods=list(METHODS))}
    models = {name: build(spec) for name, spec in specs.items()}
    optimizers = {name: type(model.policy.critic_optimizer) for name, model in models.items()}
    # "Except AdaGrad, all other methods use SGD optimizer without momentum"; RMSprop and the Adam baselines aside.
    assert optimizers.pop("adagrad") is th.optim.Adagrad and optimizers.pop("rmsprop") is th.optim.RMSprop
    assert optimizers.pop("adam") is th.optim.Adam and optimizers.pop("adama_adam") is th.optim.Adam
    assert optimizers.pop("adama_adam_floor") is th.optim.Adam
    assert optimizers.pop("adam_fixed") is th.optim.Adam
    for balance in ("tracking", "relative", "rank", "share"):  # the balances without m, on Adam and on SGD
        assert optimizers.pop(f"adama_adam_{balance}") is th.optim.Adam
        assert models[f"adama_{balance}"].lr_controller.balance == balance
    assert set(optimizers.values()) == {th.optim.SGD}
    assert all(model.policy.critic_optimizer.defaults.get("momentum", 0) == 0 for model in models.values())
    controllers = {name: model.lr_controller for name, model in models.items()}
    # Fixed lr, AdaGrad (its initial rates), RMSprop and SGD: Table 1's grid-searched rates, ||l_a|| / sqrt(N) each.
    for name in ("fixed", "adagrad", "rmsprop", "sgd", "adam_fixed"):
        assert isinstance(controllers[name], FixedLR) and controllers[name].critic_lr == 8e-3
        np.testing.assert_allclose(controllers[name].actor_lrs, [3e-3 / np.sqrt(2)] * 2)
    for name, order in (("adama", 1), ("adama_2nd", 2), ("adama_lookahead", "lookahead")):
        c = controllers[name]
        assert isinstance(c, AdaMa) and c.adapt_direction and c.adapt_magnitude and c.order == order and c.m == 10
    for name, order in (("adaptive_direction", 1), ("adaptive_direction_2nd", 2)):
        c = controllers[name]
        assert not c.adapt_magnitude and (c.critic_lr, c.fixed_actor_lr_norm, c.order) == (8e-3, 3e-3, order)
    assert not controllers["adaptive_magnitude"].adapt_direction and controllers["adaptive_magnitude"].m == 10
    np.testing.assert_allclose([controllers["adam"].critic_lr, *controllers["adam"].actor_lrs], [0.01] * 3)
    assert controllers["adama_adam"].auto_m and controllers["adama_adam"].l == 2e-2
    # The paper's AdaMa and its direction ablations keep eq. (1) as written; the package's default floors it.
    paper = ("adama", "adama_2nd", "adama_lookahead", "adaptive_direction", "adaptive_direction_2nd", "adama_adam")
    assert all(controllers[name].actor_floor == 0 for name in paper)
    default = controllers["adama_adam_floor"]
    assert (default.actor_floor, default.l, default.auto_m) == (0.5, 2e-2, True)


def test_a_run_is_reproducible_from_its_seed_and_evaluates_from_the_same_states(tmp_path):
    first, second = plan(tmp_path / "a")[0], plan(tmp_path / "b")[0]
    summaries = run_one(first), run_one(second)
    for summary in summaries:
        summary.pop("wall_time_s")
    assert summaries[0] == summaries[1]
    rows = [list(csv.DictReader((spec.path / "evaluations.csv").open())) for spec in (first, second)]
    assert [int(r["timesteps"]) for r in rows[0]] == [0, 200, 400]
    assert [r["mean_return"] for r in rows[0]] == [r["mean_return"] for r in rows[1]]
    # Another seed: another initial policy, evaluated on the same episodes (so the same policy would score the same).
    (other,) = plan(tmp_path / "c", seeds=(1,))
    run_one(other)
    assert list(csv.DictReader((other.path / "evaluations.csv").open()))[0]["mean_return"] != rows[0][0]["mean_return"]


def test_finished_runs_are_kept_and_other_settings_refused(tmp_path):
    (spec,) = plan(tmp_path)
    run_experiments([spec], tmp_path, workers=1, progress_bar=False)
    stamp = (spec.path / "done.json").stat().st_mtime_ns
    run_experiments(plan(tmp_path), tmp_path, workers=1, progress_bar=False)
    assert (spec.path / "done.json").stat().st_mtime_ns == stamp
    with pytest.raises(ValueError, match="timesteps"):
        run_experiments(plan(tmp_path, timesteps=600), tmp_path, workers=1, progress_bar=False)


def test_rerun_after_an_interruption_redoes_only_the_unfinished_runs(tmp_path):
    args = [
        sys.executable, "-m", "sb3_adama.experiments", "run", "--env", "gt", "--methods", "adama,fixed", "--seeds", "2",
        "--timesteps", "3000", "--eval-freq", "1000", "--eval-episodes", "4", "--output", str(tmp_path),
        "--hyperparams", "batch_size=32", "learning_starts=100", "buffer_size=5000", "--no-progress-bar",
    ]  # fmt: skip
    process = subprocess.Popen([*args, "--workers", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    runs = tmp_path / "maddpg" / "sb3_adama-GoingTogether-v0"
    first, second = runs / "adama" / "seed_0", runs / "adama" / "seed_1"
    deadline = time.time() + 120
    while not ((first / "done.json").is_file() and (second / "evaluations.csv").is_file()):
        assert process.poll() is None and time.time() < deadline, process.stderr.read() if process.poll() else "timeout"
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not (second / "done.json").is_file()
    stamp = (first / "done.json").stat().st_mtime_ns

    # Resumed, now with two worker processes.
    assert main([*args[3:], "--workers", "2"]) == 0
    assert (first / "done.json").stat().st_mtime_ns == stamp
    for run in (first, second, runs / "fixed" / "seed_0", runs / "fixed" / "seed_1"):
        steps = [int(r["timesteps"]) for r in csv.DictReader((run / "evaluations.csv").open())]
        assert steps == [0, 1000, 2000, 3000]
        assert len(list(run.glob("tb/*/events.out.tfevents.*"))) == 1
    results = list(csv.DictReader((tmp_path / "results.csv").open()))
    assert len(results) == 4 * 4 and {r["method"] for r in results} == {"adama", "fixed"}
    summary = list(csv.DictReader((tmp_path / "summary.csv").open()))
    assert sorted((r["method"], r["seed"]) for r in summary) == [
        ("adama", "0"),
        ("adama", "1"),
        ("fixed", "0"),
        ("fixed", "1"),
    ]
    assert all(int(r["episodes"]) == 300 for r in summary)


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGKILL])
def test_stopping_the_command_stops_its_worker_processes(tmp_path, stop):
    import psutil

    args = [
        sys.executable, "-m", "sb3_adama.experiments", "run", "--env", "gt", "--methods", "adama", "--seeds", "2",
        "--timesteps", "1000000", "--output", str(tmp_path), "--workers", "2", "--no-progress-bar",
        "--hyperparams", "batch_size=32", "learning_starts=100", "buffer_size=5000",
    ]  # fmt: skip
    process = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    runs = tmp_path / "maddpg" / "sb3_adama-GoingTogether-v0" / "adama"
    deadline = time.time() + 120
    while not all((runs / f"seed_{k}" / "config.json").is_file() for k in range(2)):  # both workers are training
        assert process.poll() is None and time.time() < deadline, process.stderr.read() if process.poll() else "timeout"
        time.sleep(0.05)
    workers = [
        child
        for child in psutil.Process(process.pid).children(recursive=True)
        if "spawn_main" in " ".join(child.cmdline())
    ]
    assert len(workers) >= 2
    process.send_signal(stop)
    returncode = process.wait(timeout=60)
    _, alive = psutil.wait_procs(workers, timeout=15)
    assert not alive, f"{len(alive)} worker(s) still running after the command was stopped"
    if stop == signal.SIGTERM:
        assert returncode == 130 and "Run the same command again to resume" in process.stderr.read()
    assert not any((runs / f"seed_{k}" / "done.json").is_file() for k in range(2))


def test_bad_input_names_the_fix(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["run", "--env", "gt", "--methods", "adama,bogus", "--output", str(tmp_path)])
    assert "Unknown method 'bogus'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["run", "--env", "nowhere", "--output", str(tmp_path)])
    assert "Unknown env 'nowhere'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["run", "--env", "gt", "--conf-file", str(tmp_path / "missing.yml"), "--output", str(tmp_path)])
    assert "not found" in capsys.readouterr().err
    broken = tmp_path.parent / f"{tmp_path.name}_broken.yml"
    broken.write_text("gt: [1\n")
    with pytest.raises(SystemExit):
        main(["run", "--env", "gt", "--conf-file", str(broken), "--output", str(tmp_path)])
    assert "is not valid YAML" in capsys.readouterr().err
    # 0 is a value, not "the default" (it once trained the entry's 500,000 steps).
    for option in ("--timesteps", "--eval-freq"):
        with pytest.raises(SystemExit):
            main(["run", "--env", "gt", "--methods", "fixed", "--timesteps", "300", option, "0",
                  "--output", str(tmp_path)])  # fmt: skip
        err = capsys.readouterr().err
        # Only the wrong one is named (--timesteps 0 said "got 0, 1 and 10", the 1 an --eval-freq never given).
        assert f"error: {option} 0: each of --timesteps, --eval-freq, --eval-episodes must be >= 1." in err
    with pytest.raises(SystemExit):
        main(["run", "--env", "gt", "--methods", "fixed", "--timesteps", "300", "--workers", "0", "--output",
              str(tmp_path)])  # fmt: skip
    assert "workers must be >= 1" in capsys.readouterr().err
    # An output that cannot hold the runs is said before anything trains.
    a_file = tmp_path.parent / f"{tmp_path.name}_file"
    a_file.write_text("not a folder")
    with pytest.raises(SystemExit):
        main(["run", "--env", "gt", "--methods", "fixed", "--timesteps", "300", "--output", str(a_file)])
    assert f"The output '{a_file}' is not a folder the runs can be written to" in capsys.readouterr().err
    assert a_file.read_text() == "not a folder"
    assert os.listdir(tmp_path) == []


def test_a_config_entry_is_found_by_any_of_the_envs_names(tmp_path):
    from sb3_adama.experiments.config import load_entry

    conf = tmp_path / "conf.yml"
    conf.write_text("gt: {n_timesteps: 100}\nnot an env: {n_timesteps: 1}\nsb3_adama/Clustering-v0: {n_timesteps: 7}\n")
    assert load_entry(conf, "sb3_adama/GoingTogether-v0") == {"n_timesteps": 100}
    assert load_entry(conf, "sb3_adama/Clustering-v0") == {"n_timesteps": 7}
    with pytest.raises(ValueError, match=r"no entry for 'sb3_adama/PredatorPrey-v0'; its entries are \["):
        load_entry(conf, "sb3_adama/PredatorPrey-v0")
    conf.write_text("gt:\n  n_timesteps: 100\nGoingTogether-v0:\n  n_timesteps: 5\n")
    with pytest.raises(ValueError, match=r"several entries for '\S+': \['gt', 'GoingTogether-v0'\]"):
        load_entry(conf, "sb3_adama/GoingTogether-v0")


def test_an_entry_without_controller_settings_runs_every_method_at_its_defaults(tmp_path):
    # A user's own entry (no lr_controller_kwargs): the methods that are not its controller take their defaults.
    from sb3_adama.common.lr_controllers import settings_for

    conf = tmp_path / "conf.yml"
    conf.write_text("gt: {n_timesteps: 100, policy: MlpPolicy, learning_starts: 10, batch_size: 8}\n")
    specs = plan_runs("maddpg", [GT], {GT: ["adam", "fixed", "sgd", "adama"]}, [0], tmp_path / "out", conf_file=conf)
    controllers = {spec.method: build(spec).lr_controller for spec in specs}
    assert controllers["adam"].critic_lr == 0.01 and type(controllers["fixed"]).__name__ == "FixedLR"
    assert settings_for(None, "fixed", "adama") == {} == settings_for({}, "fixed", "adama")
    with pytest.raises(ValueError, match="plain arguments of 'adama', but 'fixed''s are needed"):
        settings_for({"m": 5}, "fixed", "adama")  # settings that are another controller's still are an error


def test_a_pettingzoo_module_is_an_env_for_the_runner():
    from sb3_adama.experiments.config import resolve_env_id

    spread = installed_simple_spread()
    assert resolve_env_id(spread) == spread
    assert resolve_env_id("gt") == "sb3_adama/GoingTogether-v0"
    with pytest.raises(ValueError, match="module with parallel_env"):
        resolve_env_id("mpe2.no_such_module")


def test_omp_num_threads_caps_the_cores_runs_use(monkeypatch):
    from sb3_adama.experiments.runner import available_cores

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    all_cores = available_cores()
    assert all_cores == len(os.sched_getaffinity(0))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # a run started beside another training
    assert available_cores() == 1
    monkeypatch.setenv("OMP_NUM_THREADS", str(all_cores + 8))  # never more than there are
    assert available_cores() == all_cores


def test_controller_arguments_replace_the_entrys_and_the_methods(tmp_path):
    # The budget sweep's knob: `run --controller l=0.003` sets l even for methods that fix their own (AdaMa on Adam).
    specs = plan(tmp_path, methods=("adama_adam", "adama_adam_rank"), controller_overrides={"l": 0.003})
    for spec in specs:
        controller = build(spec).lr_controller
        assert controller.l == 0.003 and controller.critic_lr == 0.0015
    rates = {"critic_lr": 0.002, "actor_lr_norm": 0.004}
    (fixed,) = plan(tmp_path, methods=("adam_fixed",), controller_overrides=rates)
    controller = build(fixed).lr_controller
    assert controller.critic_lr == 0.002 and np.isclose(np.linalg.norm(controller.actor_lrs), 0.004)
    assert fixed.settings()["model_kwargs"]["lr_controller_kwargs"]["critic_lr"] == 0.002  # part of the run's identity


def test_env_arguments_from_the_command_line_join_the_entrys_and_are_part_of_a_runs_identity(tmp_path, capsys):
    # rl-zoo's --env-kwargs: the entry's env_kwargs with the given keys replaced or added; the runs train on that env,
    # a rerun with other env arguments is refused, and env arguments given as --hyperparams say where they go.
    argv = ["run", "--env", "gt", "--methods", "adam", "--seeds", "1", "--timesteps", "120", "--eval-freq", "60",
            "--eval-episodes", "2", "--workers", "1", "--no-progress-bar", "--hyperparams", "batch_size=8",
            "learning_starts=20", "buffer_size=500"]  # fmt: skip
    out = tmp_path / "out"
    (spec,) = plan(out, methods=("adam",), env_kwargs={"horizon": 4})
    assert spec.env_kwargs == {"horizon": 4} and spec.settings()["env_kwargs"] == {"horizon": 4}
    (entrys,) = plan(out, methods=("adam",))
    assert entrys.env_kwargs == {"horizon": 10}  # zoo_configs/maddpg.yml's, untouched without the option
    assert main([*argv, "--output", str(out), "--env-kwargs", "horizon=4"]) == 0
    config = json.loads((spec.path / "config.json").read_text())
    assert config["settings"]["env_kwargs"] == {"horizon": 4}
    with (spec.path / "evaluations.csv").open() as f:
        episodes = {int(row["timesteps"]): int(row["episodes"]) for row in csv.DictReader(f)}
    assert episodes == {0: 0, 60: 15, 120: 30}  # it trained on 4-step episodes (the entry's are 10 steps long)
    capsys.readouterr()
    with pytest.raises(SystemExit) as refused:  # the same folder, other env arguments: not taken as the same runs
        main([*argv, "--output", str(out), "--env-kwargs", "horizon=5"])
    assert refused.value.code == 2 and "env_kwargs" in capsys.readouterr().err
    with pytest.raises(SystemExit) as refused:  # an argument the env does not take is named before any run starts
        main([*argv, "--output", str(tmp_path / "other"), "--env-kwargs", "horizn=4"])
    assert refused.value.code == 2 and "horizn" in capsys.readouterr().err
    assert not (tmp_path / "other").exists() or not any((tmp_path / "other").rglob("config.json"))
    with pytest.raises(ValueError, match="--env-kwargs"):
        plan(out, hyperparams={**FAST, "env_kwargs": {"horizon": 4}})


def test_the_progress_bar_shows_the_latest_evaluation_return(tmp_path, capsys):
    code = main([
        "run", "--env", "gt", "--methods", "fixed", "--seeds", "1", "--timesteps", "600", "--eval-freq", "200",
        "--eval-episodes", "2", "--output", str(tmp_path), "--workers", "1",
        "--hyperparams", *[f"{key}={value}" for key, value in FAST.items()],
    ])  # fmt: skip
    assert code == 0
    err = capsys.readouterr().err
    run = tmp_path / "maddpg" / "sb3_adama-GoingTogether-v0" / "fixed" / "seed_0"
    evaluations = (run / "evaluations.csv").read_text().splitlines()[1:]
    shown = re.findall(r"fixed/seed_0: eval (-?[\d.e+-]+)", err)
    # The bar shows the run's evaluation returns as they come (and tqdm its rate and time left).
    assert shown and "step/s" in err
    assert {float(value) for value in shown} <= {float(f"{float(row.split(',')[2]):.4g}") for row in evaluations}


def test_the_bar_rates_a_continued_run_by_the_steps_it_trains_not_those_before_its_checkpoint():
    import io

    from tqdm import tqdm

    from sb3_adama.experiments.runner import _progress_report

    bar = tqdm(total=3000, file=io.StringIO(), mininterval=0.01)
    report = _progress_report(bar, "run")
    report(2000, 5.0, continued=True)  # trained before the checkpoint, by an earlier process
    time.sleep(0.05)
    report(10, 5.0)
    bar_state = bar.format_dict
    assert bar_state["n"] == 2010 and "run: eval 5" in bar_state["postfix"]
    steps_per_second = bar_state["rate"] or (bar_state["n"] - bar_state["initial"]) / bar_state["elapsed"]
    # The rate (and so the time left) comes from the 10 steps trained in this process, not from 2010.
    assert steps_per_second * bar_state["elapsed"] < 100
    bar.close()


def test_gaussian_action_noise_from_a_config_as_rl_zoo_reads_it(tmp_path):
    from stable_baselines3.common.noise import NormalActionNoise

    from sb3_adama.experiments.config import with_action_noise

    kwargs = with_action_noise({"noise_type": "normal", "noise_std": 0.2, "batch_size": 32}, n_actions=4)
    noise = kwargs.pop("action_noise")
    assert kwargs == {"batch_size": 32} and isinstance(noise, NormalActionNoise)
    assert noise._sigma.tolist() == [0.2] * 4 and noise._mu.tolist() == [0.0] * 4
    # A run trained with it explores differently, and records the noise among its settings.
    noisy = plan(tmp_path / "noisy", hyperparams={**FAST, "noise_type": "normal", "noise_std": 0.3})[0]
    plain = plan(tmp_path / "plain")[0]
    assert run_one(noisy)["final_mean_return"] != run_one(plain)["final_mean_return"]
    assert noisy.settings()["model_kwargs"]["noise_std"] == 0.3
    # Wrong settings are said when the runs are planned, before anything trains.
    for bad, message in (
        ({"noise_type": "gauss", "noise_std": 0.1}, "noise_type must be one of"),
        ({"noise_type": "ornstein-uhlenbeck", "noise_std": 0.1}, "restart an Ornstein-Uhlenbeck process"),
        ({"noise_type": "normal"}, "needs noise_std"),
        ({"noise_std": 0.1}, "without noise_type"),
    ):
        with pytest.raises(ValueError, match=message):
            plan(tmp_path / "bad", hyperparams={**FAST, **bad})
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize(
    "option, value, message",
    [
        ("--hyperparams", "gama=0.9", "gama"),
        ("--controller", "m=-1", "m must be"),
        ("--hyperparams", "gamma=abc", "gamma"),
    ],
)
def test_a_setting_the_algorithm_refuses_is_reported_before_any_run_starts(option, value, message, tmp_path, capsys):
    argv = ["run", "--env", "gt", "--methods", "adama", "--seeds", "1", "--timesteps", "300", "--eval-freq", "150"]
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as refused:
        main([*argv, "--output", str(out), "--workers", "1", "--no-progress-bar", option, value])
    assert refused.value.code == 2
    err = capsys.readouterr().err
    assert "error:" in err and message in err and "Traceback" not in err
    assert not out.exists() or not any(out.rglob("config.json"))
    with pytest.raises(SystemExit) as refused:  # the dry run says so too (it listed the runs as pending)
        main([*argv, "--output", str(out), "--dry-run", option, value])
    assert refused.value.code == 2 and message in capsys.readouterr().err
    # With finished runs in the folder, the typo is still what is reported (not "other settings than these").
    main([*argv, "--output", str(out), "--workers", "1", "--no-progress-bar", "--hyperparams", "batch_size=32"])
    with pytest.raises(SystemExit):
        main([*argv, "--output", str(out), "--workers", "1", "--no-progress-bar", option, value])
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    "option, value, message",
    [
        ("--n-envs", "0", "--n-envs must be >= 1, got 0"),
        ("--n-envs", "-1", "--n-envs must be >= 1, got -1"),
        ("--log-freq", "0", "--log-freq must be >= 1, got 0"),
        ("--first-seed", "-1", "--first-seed must be >= 0, got -1"),
        ("--methods", "", "--methods is empty"),
        ("--workers", "0", "--workers must be >= 1, got 0"),
        ("--device", "cuda9", "--device 'cuda9' is not a torch device"),
    ],
)
def test_a_bad_run_option_is_refused_before_any_run_folder_is_made(option, value, message, tmp_path, capsys):
    # --n-envs 0 used to mean the entry's n_envs, --methods "" the default methods; --log-freq 0 and --first-seed -1
    # failed inside each run, after its folder was made.
    out = tmp_path / "out"
    argv = ["run", "--env", "gt", "--seeds", "1", "--timesteps", "300", "--eval-freq", "150", "--workers", "1",
            "--no-progress-bar", "--output", str(out)]  # fmt: skip
    if option != "--methods":
        argv += ["--methods", "adama"]
    with pytest.raises(SystemExit) as refused:
        main([*argv, option, value])
    assert refused.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize(
    "entry, message",
    [
        ("", "has no n_timesteps (its training budget in env steps): add one, or give the budget with --timesteps"),
        (" 3", "must be a mapping of hyperparameters, got 3"),
    ],
    ids=["empty", "scalar"],
)
def test_a_config_entry_without_hyperparameters_is_refused_in_one_line(entry, message, tmp_path, capsys):
    # `env_id:` alone in the YAML used to end in a TypeError traceback.
    (tmp_path / "conf.yml").write_text(f"sb3_adama/GoingTogether-v0:{entry}\n")
    conf, out = str(tmp_path / "conf.yml"), str(tmp_path / "out")
    argv = ["run", "--env", "gt", "--methods", "adama", "--seeds", "1", "--eval-freq", "150", "--workers", "1",
            "--no-progress-bar", "--conf-file", conf, "--output", out]  # fmt: skip
    with pytest.raises(SystemExit) as refused:
        main(argv)
    err = capsys.readouterr().err
    assert refused.value.code == 2 and message in err and "Traceback" not in err


def test_an_entry_without_a_budget_takes_it_from_timesteps_and_a_missing_entry_says_how_to_add_one(tmp_path):
    conf = tmp_path / "conf.yml"
    conf.write_text("gt: {batch_size: 32}\n")
    (spec,) = plan_runs("maddpg", [GT], {GT: ["adama"]}, [0], tmp_path / "out", conf_file=conf, timesteps=300)
    assert spec.timesteps == 300 and spec.constructor_kwargs()["batch_size"] == 32
    with pytest.raises(ValueError, match="has no n_timesteps"):
        plan_runs("maddpg", [GT], {GT: ["adama"]}, [0], tmp_path / "out", conf_file=conf)
    cl = "sb3_adama/Clustering-v0"
    advice = f"'{cl}': {{n_timesteps: 100000, policy: MlpPolicy}} for the defaults.* --conf-file, or .* sb3_adama.train"
    with pytest.raises(ValueError, match=advice):
        plan_runs("maddpg", [cl], {cl: ["adama"]}, [0], tmp_path / "out", conf_file=conf, timesteps=300)


def test_an_unfinished_run_of_other_settings_is_refused_and_its_checkpoint_kept(tmp_path, capsys):
    # Rerunning with a mistyped budget used to throw the run's checkpoints away and train it again from scratch.
    specs = plan(tmp_path, timesteps=300, checkpoint_freq=100)
    (spec,) = specs
    spec.path.mkdir(parents=True)
    (spec.path / "config.json").write_text(json.dumps({"settings": {**spec.settings(), "timesteps": 200}}))
    (spec.path / "checkpoint").mkdir()
    (spec.path / "checkpoint" / "state.json").write_text("{}")
    with pytest.raises(ValueError, match=r"1 unfinished run\(s\) were started with other settings.*\(timesteps\)"):
        run_experiments(specs, tmp_path, workers=1, progress_bar=False)
    assert (spec.path / "checkpoint" / "state.json").read_text() == "{}"
    assert json.loads((spec.path / "config.json").read_text())["settings"]["timesteps"] == 200
    # The dry run says so too, where it used to list the run as pending (and a finished one as done).
    (spec.path / "done.json").write_text("{}")
    argv = ["run", "--env", "gt", "--methods", "adama", "--seeds", "1", "--timesteps", "300", "--eval-freq", "200",
            "--eval-episodes", "4", "--output", str(tmp_path), "--dry-run", "--hyperparams"]  # fmt: skip
    assert main([*argv, *(f"{key}={value}" for key, value in FAST.items())]) == 0
    assert re.search(r"^refused maddpg/\S+ +\(300 steps, begun with other .*timesteps", capsys.readouterr().out, re.M)


def test_runs_recorded_before_the_floor_became_the_default_are_still_the_same_runs(tmp_path):
    # The study's runs of eq. (1) as written (method adama_adam, the default it measured) were recorded without an
    # actor_floor, when its default was 0: finished ones stay finished, where a floored run in the same folder is
    # refused as another run (tests/test_checkpoints.py: their checkpoints continue).
    done_dir = tmp_path
    (done,) = plan(done_dir, methods=("adama_adam",))
    assert done.settings()["model_kwargs"]["lr_controller_kwargs"]["actor_floor"] == 0.0  # written out, as 0
    run_experiments([done], done_dir, workers=1, progress_bar=False)
    config = json.loads((done.path / "config.json").read_text())
    (done.path / "config.json").write_text(json.dumps({**config, "settings": without_actor_floor(config["settings"])}))
    stamp = (done.path / "done.json").stat().st_mtime_ns
    run_experiments(plan(done_dir, methods=("adama_adam",)), done_dir, workers=1, progress_bar=False)
    assert (done.path / "done.json").stat().st_mtime_ns == stamp
    floored = plan(done_dir, methods=("adama_adam",), controller_overrides={"actor_floor": 0.5})
    with pytest.raises(ValueError, match=r"finished run\(s\) were trained with other settings.*model_kwargs"):
        run_experiments(floored, done_dir, workers=1, progress_bar=False)



def test_a_budget_that_ends_before_learning_starts_is_warned_about(tmp_path, capsys):
    specs = plan(tmp_path, timesteps=100, hyperparams=dict(FAST, learning_starts=200))
    run_experiments(specs, tmp_path, workers=1, progress_bar=False)
    assert "will take no gradient step" in capsys.readouterr().err
    run_experiments(plan(tmp_path / "other"), tmp_path / "other", workers=1, progress_bar=False)
    assert "no gradient step" not in capsys.readouterr().err


@pytest.mark.parametrize(
    "algo, extra",
    [
        ("maddpg", {}),
        # TD3's refinements and Gaussian exploration, as the MuJoCo Ant entry (Figure 9 reads such runs with --until).
        ("maddpg", {"policy_delay": 2, "target_policy_noise": 0.2, "target_noise_clip": 0.5, "noise_type": "normal",
                    "noise_std": 0.1, "exploration_initial_eps": 0.0, "exploration_final_eps": 0.0,
                    "policy_kwargs": {"n_critics": 2}}),
        ("dop", {}),
    ],
)  # fmt: skip
def test_a_longer_run_begins_as_the_shorter_run_with_the_same_settings(tmp_path, algo, extra):
    # What `table --until` and `plot --until` rely on: a run's evaluations up to a step are those of a run that ends
    # there, to the last digit (the budget changes nothing before it).
    from sb3_adama.experiments.tables import load_cells

    env = "sb3_adama/GoingTogether-v0"
    maddpg_config = pathlib.Path(__file__).resolve().parents[1] / "zoo_configs" / "maddpg.yml"
    returns = {}
    for budget in (400, 800):
        specs = plan_runs(
            # DOP on MADDPG's entry for the scenario (its own config holds the MuJoCo tasks only).
            algo, [env], {env: ["adama_adam"]}, [0], tmp_path / str(budget), conf_file=maddpg_config,
            timesteps=budget, eval_freq=200,
            eval_episodes=2, hyperparams={"batch_size": 32, "learning_starts": 100, "buffer_size": 2000, **extra},
            save_model=False,
        )  # fmt: skip
        run_experiments(specs, tmp_path / str(budget), workers=1, progress_bar=False)
        with open(specs[0].path / "evaluations.csv", newline="") as file:
            returns[budget] = {int(row["timesteps"]): row["mean_return"] for row in csv.DictReader(file)}
    assert sorted(returns[400]) == [0, 200, 400] and sorted(returns[800]) == [0, 200, 400, 600, 800]
    assert all(returns[800][step] == value for step, value in returns[400].items())
    assert len(set(returns[800].values())) > 1  # the policy changed over the run: the comparison is not trivial
    # The table at the shorter budget reads the longer run as that run (results.csv rebuilt from the runs if gone).
    (tmp_path / "800" / "results.csv").unlink()
    (cell,) = load_cells([tmp_path / "800"], until=400)
    assert cell.returns == (float(returns[400][400]),) and cell.timesteps == (400,)


@pytest.mark.parametrize("config", ["missing", "cut short"])
def test_a_run_whose_config_is_lost_is_judged_by_its_checkpoints_settings(tmp_path, config):
    # Without a readable config.json a mistyped budget used to throw both checkpoints away ("starting again").
    specs = plan(tmp_path, timesteps=300, checkpoint_freq=100)
    (spec,) = specs
    for name in ("checkpoint", "checkpoint.prev"):
        (spec.path / name).mkdir(parents=True)
        (spec.path / name / "state.json").write_text(json.dumps({"settings": {**spec.settings(), "timesteps": 200}}))
    if config == "cut short":
        (spec.path / "config.json").write_text('{"settings": {"al')
    with pytest.raises(ValueError, match=r"1 unfinished run\(s\) were started with other settings.*\(timesteps\)"):
        run_experiments(specs, tmp_path, workers=1, progress_bar=False)
    with pytest.raises(ValueError, match=r"begun with other settings \(timesteps\).*checkpoints are kept"):
        run_one(spec)  # as a grid's worker calls it, past the command's start-up check
    for name in ("checkpoint", "checkpoint.prev"):
        assert json.loads((spec.path / name / "state.json").read_text())["settings"]["timesteps"] == 200


def test_a_finished_run_whose_done_json_is_gone_is_not_trained_over(tmp_path, capsys):
    (spec,) = specs = plan(tmp_path)
    run_experiments(specs, tmp_path, workers=1, progress_bar=False)
    (spec.path / "done.json").unlink()
    kept = {path.name: path.stat().st_mtime_ns for path in spec.path.iterdir() if path.is_file()}
    why = "its final model.zip"
    with pytest.raises(ValueError, match=rf"done.json is gone, e.g. .*seed_0 \({why}\).*put their done.json back"):
        run_experiments(specs, tmp_path, workers=1, progress_bar=False)
    with pytest.raises(ValueError, match="done.json is gone"):
        run_one(spec)
    assert {path.name: path.stat().st_mtime_ns for path in spec.path.iterdir() if path.is_file()} == kept
    argv = ["run", "--env", "gt", "--methods", "adama", "--seeds", "1", "--timesteps", "400", "--eval-freq", "200",
            "--eval-episodes", "4", "--output", str(tmp_path), "--dry-run", "--hyperparams"]  # fmt: skip
    assert main([*argv, *(f"{key}={value}" for key, value in FAST.items())]) == 0
    assert re.search(r"^refused maddpg/\S+ +\(400 steps, finished \(.*done.json is gone", capsys.readouterr().out, re.M)
    # Saved without its model, the run is trained again, and says so: the same seed gives the same evaluations.
    (other,) = plan(tmp_path / "no_model", save_model=False)
    run_one(other)
    evaluations = (other.path / "evaluations.csv").read_text()
    (other.path / "done.json").unlink()
    run_one(other)
    assert "no checkpoint to continue from: starting again from scratch" in capsys.readouterr().err
    assert (other.path / "done.json").is_file()
    assert [row.split(",")[:4] for row in (other.path / "evaluations.csv").read_text().split()] == [
        row.split(",")[:4] for row in evaluations.split()
    ]


def test_a_run_finished_by_another_command_with_other_settings_is_not_taken_as_this_ones(tmp_path):
    # A second command on the same output checked the run's settings at its start, before the first finished it.
    (other,) = plan(tmp_path, timesteps=200)
    run_one(other)
    (spec,) = plan(tmp_path, timesteps=400)
    with pytest.raises(ValueError, match=r"finished with other settings \(timesteps\), by another command"):
        run_one(spec)
    assert json.loads((spec.path / "done.json").read_text())["timesteps"] == 200


def test_a_damaged_record_of_a_finished_run_is_named_and_the_results_files_kept(tmp_path):
    specs = plan(tmp_path, seeds=(0, 1))
    run_experiments(specs, tmp_path, workers=1, progress_bar=False)
    results = (tmp_path / "results.csv").read_text()
    evaluations = specs[1].path / "evaluations.csv"
    evaluations.write_text(evaluations.read_text()[:-30])  # cut short in its last line
    with pytest.raises(ValueError, match=rf"{re.escape(str(evaluations))} is damaged \(line \d+ .*delete the run's"):
        run_experiments(specs, tmp_path, workers=1, progress_bar=False)  # trains nothing: only rebuilds the files
    assert (tmp_path / "results.csv").read_text() == results
    (specs[0].path / "done.json").write_text('{"algo": "madd')
    with pytest.raises(ValueError, match=rf"{re.escape(str(specs[0].path / 'done.json'))} is damaged \(not JSON"):
        run_experiments(specs, tmp_path, workers=1, progress_bar=False)
    assert (tmp_path / "results.csv").read_text() == results


def test_plot_names_a_damaged_results_file(tmp_path):
    from sb3_adama.plot import load_results

    run_experiments(plan(tmp_path), tmp_path, workers=1, progress_bar=False)
    path = tmp_path / "results.csv"
    path.write_text(path.read_text()[:-25])
    with pytest.raises(ValueError, match=rf"{re.escape(str(path))} is damaged \(line \d+.*delete it and it is rebuilt"):
        load_results(tmp_path)
