"""The long MaMuJoCo stages of docs/results/run_study.sh plan valid runs (their settings are checked when runs are
planned), so that a broken stage fails here and not after hours of training."""

import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest
import torch as th

pytest.importorskip("gymnasium_robotics", reason="the MaMuJoCo stages need the mujoco extra")

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "docs" / "results" / "run_study.sh"


def planned(stage: str, tmp_path: pathlib.Path, **env: str) -> list[str]:
    """The runs a stage would train, as `experiments run --dry-run` lists them."""
    dry_run = (
        f'if [ "$1 $2 $3" = "-m sb3_adama.experiments run" ]; then exec {sys.executable} "$@" --dry-run; fi\n'
        f'exec {sys.executable} "$@"'
    )
    result = run_stage(stage, tmp_path, dry_run, timeout=600, **env)
    assert result.returncode == 0, result.stderr[-2000:]
    return re.findall(r"^(?:pending|done) +(\S+)", result.stdout, flags=re.M)


def echoed(stage: str, tmp_path: pathlib.Path, env: str = "") -> str:
    """The stage's commands as the shell would run them (PY=echo prints them instead)."""
    return subprocess.run(
        ["bash", "-c", f'PY="echo" STUDY_OUT={tmp_path} {env} bash {SCRIPT} {stage}'],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    ).stdout  # fmt: skip


def run_stage(
    stage: str, tmp_path: pathlib.Path, python: str, timeout: float = 60, **env: str
) -> subprocess.CompletedProcess:
    """The stage run with PY as a script of the lines ``python`` (bash) in place of the interpreter, its runs under
    ``tmp_path / "out"``; ``env`` adds to the stage's environment."""
    wrapper = tmp_path / "py"
    wrapper.write_text(f"#!/usr/bin/env bash\n{python}\n")
    wrapper.chmod(0o755)
    return subprocess.run(
        ["bash", str(SCRIPT), stage], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
        env={**os.environ, "PY": str(wrapper), "STUDY_OUT": str(tmp_path / "out"), **env},
    )  # fmt: skip


def test_every_stage_the_header_names_is_a_stage():
    text = SCRIPT.read_text()
    named = re.findall(r"^#   bash docs/results/run_study.sh (\w+)", text, flags=re.M)
    stages = re.findall(r"^(\w+)\)$", text, flags=re.M)
    assert named and set(named) == set(stages)


def test_the_mujoco_learn_stage_plans_its_runs(tmp_path):
    learn = planned("mujoco_learn", tmp_path, SEEDS="3")
    assert len(learn) == 2 * 3 * 3 and "maddpg/sb3_adama-Ant-4x2-v0/adam_fixed/seed_2" in learn


def test_the_mujoco_long_stage_plans_one_default_run_per_robot(tmp_path):
    long = planned("mujoco_long", tmp_path)
    robots = ("HalfCheetah-2x3-v0", "Ant-4x2-v0")
    assert long == [f"maddpg/sb3_adama-{robot}/adama_adam_floor/seed_0" for robot in robots]  # the default, floored


def test_the_mujoco_default_stage_trains_the_floored_default_like_mujoco_longs_first_3e5_steps(tmp_path):
    # Seed 0 of the goal's three is mujoco_long's run read at 3e5 steps: the two stages must train the same settings.
    assert planned("mujoco_default", tmp_path) == [
        f"maddpg/sb3_adama-HalfCheetah-2x3-v0/adama_adam_floor/seed_{seed}" for seed in (1, 2)
    ]
    default, long = (echoed(stage, tmp_path).splitlines()[0] for stage in ("mujoco_default", "mujoco_long"))
    assert "--timesteps 300000" in default and "--timesteps 1000000" in long
    same = lambda line: re.sub(r"--(timesteps|first-seed|output) \S+ ", "", line)  # noqa: E731
    assert same(default) == same(long)


def test_the_figure_9_stage_with_mujoco_learn_covers_five_methods_of_two_algorithms_in_two_robots(tmp_path):
    # Figure 9 reads mujoco_learn's runs at its budget (collect's --until): together they hold every method of both
    # algorithms in both robots for two seeds, and no run is planned by both stages.
    fig9 = planned("fig9", tmp_path)
    learn = planned("mujoco_learn", tmp_path, SEEDS="2")
    assert len(fig9) == len(set(fig9)) == 28 and not set(fig9) & set(learn)
    robots = ("sb3_adama-HalfCheetah-2x3-v0", "sb3_adama-Ant-4x2-v0")
    methods = ("sgd", "rmsprop", "adam_fixed", "adama", "adama_adam")
    wanted = {f"{a}/{r}/{m}/seed_{s}" for a in ("maddpg", "dop") for r in robots for m in methods for s in (0, 1)}
    assert set(fig9) | set(learn) == wanted


def test_the_ant_state_actors_stage_builds_actors_that_read_the_global_state(tmp_path):
    from sb3_adama import MADDPG
    from sb3_adama.envs.mamujoco import make_mamujoco_env
    from sb3_adama.experiments.config import evaluate_kwargs_string

    assert planned("ant_state_actors", tmp_path) == ["maddpg/sb3_adama-Ant-4x2-v0/adama_adam/seed_0"]
    # The stage's own arguments, as the shell passes them, build the model it trains.
    command = echoed("ant_state_actors", tmp_path)
    text = command.split("--hyperparams ", 1)[1].strip()
    assert text.startswith("policy_kwargs=")
    policy_kwargs = evaluate_kwargs_string(text.split("=", 1)[1], "policy_kwargs")
    env = make_mamujoco_env("Ant", "4x2")
    state = env.agent_layout["critic_obs_slice"]
    assert policy_kwargs["agent_layout"]["obs_slices"] == [state] * 4
    assert policy_kwargs["agent_layout"]["action_slices"] == env.agent_layout["action_slices"]
    model = MADDPG("MlpPolicy", env, policy_kwargs=policy_kwargs, buffer_size=1000)
    assert all(actor.mu[0].in_features == state[1] - state[0] for actor in model.actors)
    env.close()


def test_the_ant_layer_norm_stage_trains_the_ant_entry_with_a_layer_normalized_critic(tmp_path):
    from sb3_adama import MADDPG
    from sb3_adama.envs.mamujoco import learning_kwargs, make_mamujoco_env
    from sb3_adama.experiments.config import evaluate_kwargs_string

    assert planned("ant_layer_norm", tmp_path) == [
        f"maddpg/sb3_adama-Ant-4x2-v0/adama_adam_floor/seed_{seed}" for seed in (0, 1, 2)
    ]
    command = echoed("ant_layer_norm", tmp_path)
    policy_kwargs = evaluate_kwargs_string(command.split("--hyperparams policy_kwargs=", 1)[1], "policy_kwargs")
    # The Ant entry's networks, with layer normalization in the critics and nothing else changed.
    entry = learning_kwargs("maddpg", "sb3_adama/Ant-4x2-v0")["policy_kwargs"]
    assert policy_kwargs == {**entry, "layer_norm": True}
    model = MADDPG("MlpPolicy", make_mamujoco_env("Ant", "4x2"), policy_kwargs=policy_kwargs, buffer_size=1000)
    assert model.policy.layer_norm and any(isinstance(m, th.nn.LayerNorm) for m in model.critic.modules())
    model.env.close()


def test_the_ant_no_contact_stage_trains_the_ant_entry_on_observations_without_contact_forces(tmp_path):
    import json

    from sb3_adama.common.utils import parse_key_values
    from sb3_adama.envs.registry import make_env
    from sb3_adama.experiments.__main__ import build_parser

    assert planned("ant_no_contact", tmp_path) == [
        f"maddpg/sb3_adama-Ant-4x2-v0/adama_adam_floor/seed_{seed}" for seed in (0, 1, 2)
    ]
    # The stage's command line, word by word, as the shell hands it over.
    printer = "import json, sys; print(json.dumps(sys.argv[1:]))"
    lines = run_stage("ant_no_contact", tmp_path, f"{sys.executable} -c '{printer}' \"$@\"").stdout.splitlines()
    (words,) = [json.loads(line) for line in lines if '"sb3_adama.experiments"' in line]
    args = build_parser().parse_args(words[2:])
    assert args.hyperparams is None and args.controller == ["l=0.002"]  # the Ant entry's default, nothing else
    env_kwargs = parse_key_values(args.env_kwargs)
    envs = {name: make_env("sb3_adama/Ant-4x2-v0", 1, 0, kwargs) for name, kwargs in
            (("entry", {}), ("no contact", env_kwargs))}  # fmt: skip
    try:
        layouts = {name: env.get_attr("agent_layout")[0] for name, env in envs.items()}
        # 4 agents of 18 local values (qpos and qvel of their joints and their neighbours' qpos) instead of 42, and
        # a state of the robot's 27 positions and velocities instead of 105 (the contact forces left out).
        assert [len(envs["no contact"].observation_space.low)] == [4 * 18 + 27]
        assert [len(envs["entry"].observation_space.low)] == [4 * 42 + 105]
        start, stop = layouts["no contact"]["critic_obs_slice"]
        assert stop - start == 27
        # The same rewards for the same actions: returns compare with the entry's.
        for env in envs.values():
            env.seed(3)
            env.reset()
        rng = np.random.default_rng(0)
        for _ in range(30):
            action = rng.uniform(-1, 1, (1, 8)).astype(np.float32)
            rewards = {name: env.step(action)[1] for name, env in envs.items()}
            np.testing.assert_allclose(rewards["no contact"], rewards["entry"], rtol=1e-12)
    finally:
        for env in envs.values():
            env.close()


def test_the_mujoco_floor_stage_plans_dops_three_halfcheetah_seeds_with_a_floor(tmp_path):
    assert planned("mujoco_floor", tmp_path) == [
        f"dop/sb3_adama-HalfCheetah-2x3-v0/adama_adam/seed_{seed}" for seed in (1, 0, 2)
    ]
    command = echoed("mujoco_floor", tmp_path, "FLOOR_SEEDS=1")
    assert "--controller l=0.002 actor_floor=0.5" in command


def test_the_mpe_floor_stage_plans_the_default_with_and_without_a_floor_and_tuned_adam_beside(tmp_path):
    runs = planned("mpe_floor", tmp_path)
    scenarios = ("GoingTogether", "CooperativeNavigation", "PredatorPrey", "Clustering")
    spread = [run for run in runs if run.startswith("maddpg/mpe2.simple_spread")]
    assert len(spread) == 15 and {run.split("/")[1] for run in spread} == {spread[0].split("/")[1]}
    tasks = [f"sb3_adama-{name}-v0" for name in scenarios] + [spread[0].split("/")[1]]
    each = [[f"maddpg/{task}/adama_adam/seed_{seed}" for seed in range(5)] for task in tasks]
    tuned = [f"maddpg/{task}/adam_fixed/seed_{seed}" for task in tasks for seed in range(5)]
    assert runs == [run for five in each for run in five + five] + tuned  # without, with the floor; then tuned Adam
    # Prints each command the stage runs; the stage's `python -c` probes run as they are.
    command = run_stage(
        "mpe_floor", tmp_path, f'if [ "$1" = -c ]; then exec {sys.executable} "$@"; fi\necho "$@"'
    ).stdout.splitlines()
    lines = [line for line in command if "experiments run" in line]
    assert len(lines) == 15
    assert all("actor_floor" not in line and line.endswith("/mpe_floor_base") for line in lines[:10:2])
    assert all("--controller actor_floor=0.5" in line and line.endswith("/mpe_floor") for line in lines[1:10:2])
    assert all("study_adam.yml" in line and line.endswith("/mpe_floor_adam") for line in lines[10:])
