"""Env names: every form a user may give (package scenario, Gymnasium id, PettingZoo registry id, module path)."""

import pathlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pettingzoo
import pytest
import yaml
from toy_envs import ToyTeamEnv, installed_simple_spread

from sb3_adama.envs import JointActionWrapper
from sb3_adama.envs.mpe import SCENARIOS
from sb3_adama.envs.mpe.going_together_v0 import GoingTogetherEnv
from sb3_adama.envs.registry import (
    UnknownEnvError,
    _import_failure,
    env_kind,
    make_env,
    make_joint_env,
    parallel_env_creator,
    resolve_env_id,
)
from sb3_adama.experiments.__main__ import main as experiments_main

HAS_REGISTRY = hasattr(pettingzoo, "parallel_registry")
NO_REGISTRY = "the installed PettingZoo has no registry (it came with 1.28)"


def spread_registry_id() -> str:
    """mpe/simple_spread-v4 (mpe2 1.2) or mpe/simple_spread-v3 (mpe2 1.1): the installed one's registry id."""
    return "mpe/simple_spread-v" + installed_simple_spread().rsplit("_v", 1)[1]


def test_each_form_resolves_to_its_canonical_name():
    assert resolve_env_id("gt") == "sb3_adama/GoingTogether-v0"
    assert resolve_env_id(" Clustering-v0 ") == "sb3_adama/Clustering-v0"
    assert resolve_env_id("Ant-4x2-v0") == "sb3_adama/Ant-4x2-v0"
    assert resolve_env_id("Pendulum-v1") == "Pendulum-v1"
    assert resolve_env_id(installed_simple_spread()) == installed_simple_spread()
    assert env_kind(installed_simple_spread()) == "module"
    assert resolve_env_id(spread_registry_id()) == spread_registry_id()
    assert env_kind(spread_registry_id()) == "pettingzoo"


@pytest.mark.skipif(not HAS_REGISTRY, reason=NO_REGISTRY)
def test_the_four_scenarios_are_in_pettingzoos_registry_and_train_as_the_batched_scenario():
    for scenario in SCENARIOS.values():
        env = pettingzoo.make("parallel", scenario.pettingzoo_id)
        assert isinstance(env, scenario.module.parallel_env().__class__)
        assert pettingzoo.make("aec", scenario.pettingzoo_id).metadata["name"] == env.metadata["name"]
        # Named by that id, the tools train the same scenario through its batched vector env.
        assert resolve_env_id(scenario.pettingzoo_id) == scenario.gym_id
    assert isinstance(pettingzoo.make("parallel", "sb3_adama/going_together-v0", horizon=7), GoingTogetherEnv)


@pytest.mark.skipif(not HAS_REGISTRY, reason=NO_REGISTRY)
def test_an_unversioned_registry_id_is_its_newest_version():
    if not any(key.startswith("mpe/") for key in pettingzoo.parallel_registry):
        import mpe2  # noqa: F401  (mpe2 1.2 registers its envs when imported)
    if "mpe/simple_spread" not in {spec.namespace + "/" + spec.name for spec in pettingzoo.parallel_registry.values()}:
        pytest.skip("the installed mpe2 does not register into PettingZoo's registry (it does from 1.2 on)")
    assert resolve_env_id("mpe/simple_spread") == spread_registry_id()


def test_a_registry_id_without_a_registry_is_found_as_its_module(monkeypatch):
    # PettingZoo before 1.28 (or mpe2 before 1.2, which does not register): ns/name-vN is <package>.name_vN.
    monkeypatch.delattr(pettingzoo, "parallel_registry", raising=False)
    assert resolve_env_id(spread_registry_id()) == spread_registry_id()
    env = make_joint_env(spread_registry_id(), N=2, continuous_actions=True)
    assert isinstance(env, JointActionWrapper) and env.agents == ["agent_0", "agent_1"]


@pytest.mark.skipif(not HAS_REGISTRY, reason=NO_REGISTRY)
def test_a_top_level_module_with_parallel_env_is_an_env_too(tmp_path, monkeypatch):
    # "the import path of a module" includes a module of the user's own at the top level (no package).
    (tmp_path / "my_team_env.py").write_text("from toy_envs import ToyTeamEnv as parallel_env\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert resolve_env_id("my_team_env") == "my_team_env" and env_kind("my_team_env") == "module"
    assert make_env("my_team_env", 1, 0, {}).observation_space.shape == (8,)
    with pytest.raises(UnknownEnvError):
        resolve_env_id("json")  # a module, but without parallel_env
    # A script that happens to be named like the env asked for is not run to find out.
    (tmp_path / "train_script.py").write_text("raise SystemExit('ran')\n")
    with pytest.raises(UnknownEnvError):
        resolve_env_id("train_script")


def test_a_name_that_is_both_ids_is_the_gymnasium_env():
    name = "sb3_adama_tests/clash-v0"
    gym.register(id=name, entry_point=lambda: JointActionWrapper(ToyTeamEnv(n_agents=3)))
    pettingzoo.register("parallel", name, lambda: ToyTeamEnv(n_agents=2))
    try:
        assert resolve_env_id(name) == name and env_kind(name) == "gymnasium"
        assert len(make_joint_env(name).unwrapped.agents) == 3
    finally:
        del gym.registry[name]
        del pettingzoo.parallel_registry[name]


def test_wrapper_arguments_go_to_the_wrapper():
    env = make_joint_env(
        installed_simple_spread(), N=2, continuous_actions=True, reward="sum", append_state=True, finished_agents="end"
    )
    assert env.reward_mode == "sum" and env.append_state and env.finished_agents == "end"
    vec_env = make_env(spread_registry_id(), 2, 0, {"N": 2, "continuous_actions": True, "max_cycles": 5})
    assert vec_env.num_envs == 2 and vec_env.reset().shape == (2, 2 * 12)


@pytest.mark.parametrize(
    ("name", "closest"),
    [("mpe2.simple_spred_v9", installed_simple_spread()), ("GoingTogther", "sb3_adama/GoingTogether-v0"), ("", None)],
)
def test_an_unknown_name_lists_the_three_forms_and_the_closest_names(name, closest):
    with pytest.raises(UnknownEnvError) as error:
        resolve_env_id(name)
    message = str(error.value)
    for form in ("Gymnasium id", "PettingZoo registry id", "module with parallel_env"):
        assert form in message
    if closest is not None:
        assert closest in message.split("Closest known names:")[1]


def test_the_experiment_runner_takes_a_registry_id(tmp_path):
    env_id = spread_registry_id()
    conf = tmp_path / "conf.yml"
    conf.write_text(yaml.safe_dump({env_id: {
        "n_timesteps": 100, "env_kwargs": {"N": 2, "continuous_actions": True, "max_cycles": 10},
        "learning_starts": 40, "batch_size": 16, "lr_controller": "fixed",
        "lr_controller_kwargs": {"critic_lr": 1e-3, "actor_lr_norm": 1e-3},
    }}))  # fmt: skip
    code = experiments_main([
        "run", "--env", env_id, "--conf-file", str(conf), "--methods", "fixed", "--seeds", "1", "--eval-episodes", "1",
        "--output", str(tmp_path / "runs"), "--no-progress-bar", "--workers", "1",
    ])  # fmt: skip
    assert code == 0
    (done,) = pathlib.Path(tmp_path / "runs").rglob("done.json")
    assert env_id.replace("/", "-") in str(done)


def test_the_entry_a_missing_config_entry_suggests_runs_as_given(tmp_path, capsys):
    # For mpe2 envs the suggested entry left out continuous_actions, and the run it led to was refused next.
    for env_id in (spread_registry_id(), "Pendulum-v1"):
        run = ["run", "--env", env_id, "--methods", "fixed", "--seeds", "1", "--dry-run", "--output", str(tmp_path)]
        with pytest.raises(SystemExit):
            experiments_main(run)
        message = capsys.readouterr().err
        entry = yaml.safe_load(message.split("a config of your own (", 1)[1].split(" for the defaults)")[0])
        assert list(entry) == [env_id]
        assert ("continuous_actions" in str(entry)) == (env_id != "Pendulum-v1")
        conf = tmp_path / "conf.yml"
        conf.write_text(yaml.safe_dump(entry))
        assert experiments_main([*run, "--conf-file", str(conf)]) == 0
        without_config = message.split("train it without a config: ")[1].strip()
        assert without_config.startswith("python -m sb3_adama.train --env " + env_id)
        assert ("--env-kwargs continuous_actions=True" in without_config) == (env_id != "Pendulum-v1")


def test_the_zoo_launcher_takes_a_registry_id(tmp_path):
    env_id = spread_registry_id()
    conf = tmp_path / "conf.yml"
    conf.write_text(yaml.safe_dump({env_id: {
        "n_timesteps": 120, "policy": "MlpPolicy", "env_kwargs": {"N": 2, "continuous_actions": True, "max_cycles": 10},
        "learning_starts": 40, "batch_size": 16, "lr_controller": "fixed",
        "lr_controller_kwargs": {"critic_lr": 1e-3, "actor_lr_norm": 1e-3},
    }}))  # fmt: skip
    result = subprocess.run(
        [sys.executable, "-m", "sb3_adama.zoo", "train", "--algo", "maddpg", "--env", env_id, "--conf-file", str(conf),
         "--no-progress", "--eval-freq", "-1", "--seed", "0", "-f", str(tmp_path / "logs")],
        capture_output=True, text=True, timeout=240, cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    assert list((tmp_path / "logs" / "maddpg").glob(f"{env_id.replace('/', '-')}_1/*.zip"))


@pytest.mark.parametrize("algo", ["MADDPG", "DOP"])
def test_the_algorithms_take_a_parallel_env_and_any_name_as_sb3_takes_a_gymnasium_env(tmp_path, algo):
    import sb3_adama

    cls = getattr(sb3_adama, algo)
    small = dict(learning_starts=20, batch_size=16, buffer_size=500, seed=0)
    # A PettingZoo parallel env as it is: wrapped as the joint-action env, like the same env behind a name.
    model = cls("MlpPolicy", ToyTeamEnv(n_agents=3, obs_sizes=[4, 5, 6]), **small)
    assert isinstance(model.env.envs[0].unwrapped, JointActionWrapper)
    assert model.policy.n_agents == 3
    model.learn(60)
    # predict takes the parallel env's observation dict and gives each agent's action, as the joint predict would.
    raw = ToyTeamEnv(n_agents=3, obs_sizes=[4, 5, 6], action_sizes=[2, 3, 2])
    acting = cls("MlpPolicy", raw, **small)
    observations, _ = raw.reset(seed=3)
    actions, _ = acting.predict(observations, deterministic=True)
    assert {agent: a.shape for agent, a in actions.items()} == {"agent_0": (2,), "agent_1": (3,), "agent_2": (2,)}
    joint = np.concatenate([observations[agent] for agent in raw.possible_agents])
    expected, _ = acting.predict(joint, deterministic=True)
    assert np.array_equal(np.concatenate([actions[agent] for agent in raw.possible_agents]), expected)
    raw.step(actions)
    # An agent that has finished (left out of the dict, as PettingZoo does) gets no action; the others the same.
    fewer, _ = acting.predict({k: observations[k] for k in ("agent_0", "agent_2")}, deterministic=True)
    assert sorted(fewer) == ["agent_0", "agent_2"] and all(np.array_equal(fewer[k], actions[k]) for k in fewer)
    with pytest.raises(ValueError, match=r"model's agents are \['agent_0', 'agent_1', 'agent_2'\]"):
        acting.predict({"agent_0": observations["agent_0"], "agent_9": observations["agent_1"]})
    with pytest.raises(ValueError, match="model's agents are"):
        acting.predict({})
    # Every name the package's tools take, not only Gymnasium ids: a module path, a short name.
    for name in ("sb3_adama.envs.mpe.going_together_v0", "gt"):
        named = cls("MlpPolicy", name, **small)
        assert named.policy.n_agents == 2 and named.env.envs[0].render_mode == "rgb_array"  # as SB3 makes a name
    # Gymnasium's "module:Env-v0" names still reach gym.make.
    assert cls("MlpPolicy", "gymnasium.envs.classic_control:Pendulum-v1", **small).policy.n_agents == 1
    # mpe2's envs by name are made with their defaults (discrete actions): refused as such, not as unknown names,
    # with how to ask for the continuous actions by name.
    for name in (installed_simple_spread(), spread_registry_id()):
        with pytest.raises(ValueError, match="discrete actions.*--env-kwargs continuous_actions=True"):
            cls("MlpPolicy", name, **small)
    # A parallel env given as an object is told by the wrapper (which names the agent and its space).
    with pytest.raises(ValueError, match="'agent_0' has a Discrete action space.*continuous_actions=True"):
        cls("MlpPolicy", parallel_env_creator(spread_registry_id())(N=2), **small)
    with pytest.raises(UnknownEnvError, match=f"Closest known names: {spread_registry_id()}"):
        cls("MlpPolicy", "mpe/simple_sprad-v4", **small)
    # load(env=...) and set_env take a parallel env too.
    model.save(tmp_path / "model")
    loaded = cls.load(tmp_path / "model", env=ToyTeamEnv(n_agents=3, obs_sizes=[4, 5, 6]))
    loaded.learn(30)
    loaded.set_env(ToyTeamEnv(n_agents=3, obs_sizes=[4, 5, 6]))
    assert isinstance(loaded.env.envs[0].unwrapped, JointActionWrapper)


@pytest.mark.parametrize("algo", ["MADDPG", "DOP"])
def test_set_env_and_load_refuse_an_env_whose_agents_are_laid_out_otherwise(tmp_path, algo):
    """
    SB3 compares the joint spaces only: agents of swapped sizes (the same joint sizes) would pass, and each actor
    would read another agent's entries. Refused with the difference named, and the model keeps its env.
    """
    import sb3_adama

    cls = getattr(sb3_adama, algo)
    small = dict(learning_starts=20, batch_size=16, buffer_size=500, seed=0)
    model = cls("MlpPolicy", ToyTeamEnv(n_agents=2, obs_sizes=[3, 5]), **small)
    model.learn(30)
    model.save(tmp_path / "model")
    own_env = model.get_env()
    swapped = ToyTeamEnv(n_agents=2, obs_sizes=[5, 3])
    with pytest.raises(ValueError, match=r"observation slices \[\[0, 3\], \[3, 8\]\] \(the model's\) against "
                                         r"\[\[0, 5\], \[5, 8\]\] \(the env's\).*same agents"):
        model.set_env(swapped)
    assert model.get_env() is own_env
    with pytest.raises(ValueError, match=r"observation slices.*the env's"):
        cls.load(tmp_path / "model", env=swapped)
    # Other sizes altogether: SB3's space check, with what it means here.
    with pytest.raises(ValueError, match="spaces do not match.*not laid out as the model's"):
        cls.load(tmp_path / "model", env=ToyTeamEnv(n_agents=3))
    # The same layout is taken, by set_env and by load, and a layout the user gave is theirs to pair with an env.
    model.set_env(ToyTeamEnv(n_agents=2, obs_sizes=[3, 5]))
    cls.load(tmp_path / "model", env=ToyTeamEnv(n_agents=2, obs_sizes=[3, 5])).learn(30)
    layout = model.policy.agent_layout
    own = dict(agent_layout=layout)
    custom = cls("MlpPolicy", ToyTeamEnv(n_agents=2, obs_sizes=[3, 5]), policy_kwargs=own, **small)
    custom.set_env(swapped)
    # One policy_kwargs dict for two models of two envs: each takes its own env's layout, and is checked.
    shared = dict(net_arch=[16])
    cls("MlpPolicy", ToyTeamEnv(n_agents=2, obs_sizes=[3, 5]), policy_kwargs=shared, **small)
    second = cls("MlpPolicy", swapped, policy_kwargs=shared, **small)
    assert shared == dict(net_arch=[16]) and second.policy.agent_layout["obs_slices"] == [[0, 5], [5, 8]]
    with pytest.raises(ValueError, match="observation slices"):
        second.set_env(ToyTeamEnv(n_agents=2, obs_sizes=[3, 5]))


def test_an_aec_env_is_refused_with_what_to_do():
    from pettingzoo.utils.conversions import parallel_to_aec

    from sb3_adama import MADDPG

    with pytest.raises(ValueError, match=r"AEC env.*parallel_env\(\.\.\.\).*aec_to_parallel"):
        MADDPG("MlpPolicy", parallel_to_aec(ToyTeamEnv()))


def test_a_turn_based_pettingzoo_env_is_refused_as_such_not_as_unknown():
    # Both forms of tic-tac-toe were "Unknown env ...: it is neither ... a PettingZoo registry id", which it is.
    names = ["pettingzoo.classic.tictactoe_v3"] + (["classic/tictactoe-v3", "classic/tictactoe"] * HAS_REGISTRY)
    for name in names:
        with pytest.raises(UnknownEnvError, match=r"is a PettingZoo AEC env \(agents take turns\) with no parallel"):
            resolve_env_id(name)


def test_an_env_whose_imports_fail_says_what_to_install(tmp_path, monkeypatch):
    package = tmp_path / "my_team_envs"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "needs_more_v0.py").write_text("import a_package_not_installed_here\n\ndef parallel_env(): ...\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    missing = "needs 'a_package_not_installed_here', which is not installed: install a_package_not_installed_here"
    with pytest.raises(UnknownEnvError, match=missing):
        resolve_env_id("my_team_envs.needs_more_v0")
    # PettingZoo's own envs name their dependencies as extras (Box2D for sisl, pymunk for butterfly).
    error = ModuleNotFoundError("No module named 'pymunk'", name="pymunk")
    assert "pip install 'pettingzoo[butterfly]'" in _import_failure("pettingzoo.butterfly.pistonball_v6", error)
    if HAS_REGISTRY:
        # A registry id whose entry point does not import was PettingZoo's FailedToImport with a traceback.
        pettingzoo.register("parallel", "my_team_envs/needs_more-v0", "my_team_envs.needs_more_v0:parallel_env")
        monkeypatch.setitem(pettingzoo.parallel_registry, "my_team_envs/needs_more-v0",
                            pettingzoo.parallel_registry.pop("my_team_envs/needs_more-v0"))
        assert resolve_env_id("my_team_envs/needs_more-v0") == "my_team_envs/needs_more-v0"
        registry_says = "is in PettingZoo's registry, but the env module 'my_team_envs.needs_more_v0' "
        with pytest.raises(UnknownEnvError, match=registry_says + missing):
            make_env("my_team_envs/needs_more-v0", 1, 0, {})


def test_a_parallel_env_that_does_not_subclass_parallelenv_is_wrapped_like_one():
    # A hand-written env with PettingZoo's parallel interface but not its base class: MADDPG(env) wraps it, as
    # JointActionWrapper(env) takes it, instead of handing it to SB3 as a Gym env it is not.
    from sb3_adama import MADDPG

    class Duck:
        def __init__(self):
            self.inner = ToyTeamEnv(n_agents=2, horizon=5)
            self.possible_agents = self.inner.possible_agents

        def observation_space(self, agent):
            return self.inner.observation_space(agent)

        def action_space(self, agent):
            return self.inner.action_space(agent)

        def reset(self, seed=None, options=None):
            out = self.inner.reset(seed=seed, options=options)
            self.agents = self.inner.agents
            return out

        def step(self, actions):
            out = self.inner.step(actions)
            self.agents = self.inner.agents
            return out

    model = MADDPG("MlpPolicy", Duck(), learning_starts=5, batch_size=4, policy_kwargs=dict(net_arch=[8]))
    model.learn(12)
    assert model.num_timesteps >= 12 and model.policy.agent_layout["agents"] == ["agent_0", "agent_1"]


def test_an_env_argument_the_env_refuses_is_named_with_the_env():
    from sb3_adama.envs.registry import make_env

    spread = installed_simple_spread()
    with pytest.raises(ValueError, match=r"could not be made with the env arguments \{'N': 'abc'"):
        make_env(spread, 1, 0, {"N": "abc", "continuous_actions": True})
    with pytest.raises(ValueError, match="could not be made with the env arguments"):
        make_env("gt", 1, 0, {"no_such_argument": 1})
