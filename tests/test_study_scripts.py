"""The helpers of docs/results/ that turn runs into the numbers of docs/RESULTS.md."""

import importlib.util
import math
import pathlib

import numpy as np
import pytest

RESULTS = pathlib.Path(__file__).resolve().parents[1] / "docs" / "results"


def load(name):
    spec = importlib.util.spec_from_file_location(name, RESULTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_phase_stats_are_medians_and_clip_shares_of_each_phase():
    contributions = load("contributions")
    # 100 logged ratios: phase 0-5% all 2.0 (ceiling), 5-20% all 0.05 (floor), then 0.5 and a mix.
    ratio = np.concatenate([np.full(5, 2.0), np.full(15, 0.05), np.full(40, 0.5), np.tile([0.01, 0.5, 3.0, 3.0], 10)])
    stats = contributions.phase_stats(ratio, epsilon=0.1)
    assert [s[0] for s in stats] == [2.0, 0.05, 0.5, pytest.approx(1.75)]
    assert [s[1] for s in stats] == [0.0, 1.0, 0.0, 0.25]  # below ε: l_c at its floor
    assert [s[2] for s in stats] == [1.0, 0.0, 0.0, 0.5]  # above 1 - ε: l_c at its ceiling
    # A short log still gives every phase at least one value.
    assert len(contributions.phase_stats(np.array([0.3, 0.4]), epsilon=0.1)) == len(contributions.PHASES)


def test_fill_replaces_only_marked_blocks_whose_table_exists(tmp_path):
    fill_results = load("fill_results")
    (tmp_path / "a.md").write_text("| new |\n")
    document = (
        "x\n<!-- table: a.md -->\n| old |\n<!-- end table -->\ny\n<!-- table: b.md -->\nkept\n<!-- end table -->\n"
    )
    text, missing = fill_results.fill(document, tmp_path)
    assert (
        text
        == "x\n<!-- table: a.md -->\n| new |\n<!-- end table -->\ny\n<!-- table: b.md -->\nkept\n<!-- end table -->\n"
    )
    assert missing == ["b.md"]


def test_envs_sort_in_the_papers_order_then_by_id():
    from sb3_adama.experiments.config import env_sort_key

    envs = ["sb3_adama/Ant-4x2-v0", "sb3_adama/Clustering-v0", "mpe2.simple_spread_v3", "sb3_adama/GoingTogether-v0"]
    envs += ["sb3_adama/PredatorPrey-v0", "sb3_adama/CooperativeNavigation-v0"]
    assert sorted(envs, key=env_sort_key) == [
        "sb3_adama/GoingTogether-v0",
        "sb3_adama/CooperativeNavigation-v0",
        "sb3_adama/PredatorPrey-v0",
        "sb3_adama/Clustering-v0",
        "mpe2.simple_spread_v3",
        "sb3_adama/Ant-4x2-v0",
    ]


def test_the_budget_sweeps_worst_case_loss(tmp_path):
    robustness = load("robustness")

    header = "algo,env,method,seed,timesteps,episodes,n_updates,final_mean_return,final_std_return,best_mean_return,"
    for budget, returns in (("0.01", [-12.0, -14.0]), ("0.1", [-20.0])):
        (tmp_path / f"l_{budget}").mkdir()
        rows = [f"maddpg,sb3_adama/GoingTogether-v0,adam_fixed,{k},1,1,1,{r},0,0,1" for k, r in enumerate(returns)]
        (tmp_path / f"l_{budget}" / "summary.csv").write_text(header + "wall_time_s\n" + "\n".join(rows) + "\n")
    sweep = robustness.load_sweep(tmp_path)
    per_l = sweep[("sb3_adama/GoingTogether-v0", "adam_fixed")]
    assert per_l == {0.01: [-12.0, -14.0], 0.1: [-20.0]}
    assert robustness.mean_se(per_l[0.01]) == (-13.0, 1.0)
    floors = robustness.random_floor()
    assert floors["GT"] == -21.61 and floors["mpe2.simple_spread_v4"] == floors["mpe2.simple_spread_v3"]
    best, worst, loss, relative = robustness.worst_case({0.01: -13.0, 0.1: -20.0}, floors["GT"])
    assert (best, worst, loss) == (-13.0, -20.0, 7.0) and abs(relative - 7.0 / 8.61) < 1e-12
    # No floor, or a best at or below it: no relative loss.
    assert robustness.worst_case({0.01: -30.0}, -21.61)[3] is None and robustness.worst_case({1: 0.0}, None)[3] is None
    # A diverged run (NaN return) counts at the random floor, and is counted.
    assert robustness.scored([-12.0, math.nan], floors["GT"]) == ([-12.0, -21.61], 1)
    assert robustness.scored([math.nan, -3.0], None) == ([-math.inf, -3.0], 1)  # no floor: the worst case says so


def test_the_tuning_free_goal_counts_tasks_within_one_standard_error(tmp_path, capsys):
    goal = load("goal")
    header = "algo,env,method,seed,timesteps,episodes,n_updates,final_mean_return,final_std_return,best_mean_return,"
    gt, cn, pp = "sb3_adama/GoingTogether-v0", "sb3_adama/CooperativeNavigation-v0", "sb3_adama/PredatorPrey-v0"
    runs = [
        (gt, "default", [-13.0, -13.2]), (gt, "sgd", [-12.9, -13.1]), (gt, "adam", [-14.0, -14.0]),  # 0.1 below: yes
        (cn, "default", [-7.5, -7.5]), (cn, "sgd", [-7.0, -7.0]), (cn, "adam", [-7.2, -7.2]),  # 0.3 below: no
        (pp, "default", [3.0, 3.0]), (pp, "sgd", [1.0, 1.0]),  # grid-tuned Adam not finished there: incomplete
    ]  # fmt: skip
    rows = [f"maddpg,{env},{m},{k},1,1,1,{r},0,0,1" for env, m, returns in runs for k, r in enumerate(returns)]
    (tmp_path / "summary.csv").write_text(header + "wall_time_s\n" + "\n".join(rows) + "\n")
    argv = ["--candidate", f"default={tmp_path}:default", "--baseline", f"SGD={tmp_path}:sgd",
            "--baseline", f"Adam={tmp_path}:adam"]  # fmt: skip
    assert goal.main(argv) == 0
    out = capsys.readouterr().out
    assert "| GT | -13.00 ± 0.10 (2) | -14.00 ± 0.00 (2) | -13.10 ± 0.10 (2), yes |" in out
    assert "| CN | -7.00 ± 0.00 (2) | -7.20 ± 0.00 (2) | -7.50 ± 0.00 (2), no |" in out
    assert "| PP | 1.00 ± 0.00 (2) | – | 3.00 ± 0.00 (2), incomplete |" in out
    assert "best baseline in 1 of 3 tasks (1 incomplete" in out
    # A diverged candidate run fails its task whatever its other seeds reach.
    cells = {cell.method: cell for cell in goal.load_cells([tmp_path]) if cell.env == gt}
    diverged = goal.Cell(**{**cells["default"].__dict__, "returns": (math.nan, 0.0)})
    assert not goal.within(diverged, cells["sgd"]) and goal.within(cells["default"], cells["sgd"])
    with pytest.raises(SystemExit):  # argparse's error: the form LABEL=FOLDER:METHOD is said
        goal.main(["--candidate", "no-folder", "--baseline", f"SGD={tmp_path}:sgd"])
    assert "LABEL=FOLDER:METHOD" in capsys.readouterr().err
    # A label may name a setting (collect's "the default (actor_floor=0.5)=FOLDER:METHOD").
    assert goal.parse_runs(f"the default (actor_floor=0.5)={tmp_path}:default") == (
        "the default (actor_floor=0.5)", tmp_path, "default"
    )


def test_the_evaluations_table_has_a_row_per_run_and_the_last_evaluation_of_a_running_one(tmp_path, capsys):
    import json
    import sys

    eval_table = load("eval_table")
    header = "timesteps,episodes,mean_return,std_return,eval_episodes,wall_time_s\n"
    for method, returns, done in (("adam_fixed", [0.0, 100.0, 250.0, 400.0], True), ("adama_adam", [5.0, 50.0], False)):
        run = tmp_path / "maddpg" / "sb3_adama-HalfCheetah-2x3-v0" / method / "seed_0"
        run.mkdir(parents=True)
        config = dict(algo="maddpg", env="sb3_adama/HalfCheetah-2x3-v0", method=method, seed=0)
        (run / "config.json").write_text(json.dumps({"settings": config}))
        rows = [f"{10 * k},{k},{r},0,2,1" for k, r in enumerate(returns)]
        (run / "evaluations.csv").write_text(header + "\n".join(rows) + "\n")
        if done:
            (run / "done.json").write_text("{}")
    steps, table = eval_table.rows(tmp_path, every=20)
    assert steps == [0, 10, 20, 30]  # every 20 steps, and each run's last evaluation
    assert [labels[2:] for labels, _ in table] == [["adam_fixed", "0", "finished"], ["adama_adam", "0", "at 10"]]
    assert table[0][1] == {0: 0.0, 20: 250.0, 30: 400.0} and table[1][1] == {0: 5.0, 10: 50.0}
    # Evaluations at the first step past each multiple (several env copies) fill the columns of those multiples.
    run = tmp_path / "maddpg" / "sb3_adama-Ant-4x2-v0" / "sgd" / "seed_1"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"settings": dict(algo="maddpg", env="sb3_adama/Ant-4x2-v0",
                                                                  method="sgd", seed=1)}))  # fmt: skip
    (run / "evaluations.csv").write_text(header + "0,0,1,0,2,1\n21,1,2,0,2,1\n42,2,3,0,2,1\n")
    labels, kept = eval_table.rows(tmp_path, every=20)[1][0]
    assert labels[1] == "Ant-4x2-v0" and kept == {0: 1.0, 20: 2.0, 40: 3.0}
    sys.argv = ["eval_table.py", str(tmp_path), "--every", "20"]
    assert eval_table.main() == 0
    assert "| maddpg | HalfCheetah-2x3-v0 | adama_adam | 0 | at 10 | 5 | 50 |  |  |" in capsys.readouterr().out


def test_the_evaluations_at_one_step_average_the_seeds_of_several_folders_running_runs_included(tmp_path, capsys):
    import json
    import sys

    eval_table = load("eval_table")
    header = "timesteps,episodes,mean_return,std_return,eval_episodes,wall_time_s\n"
    # Seeds 1 and 2 finished at step 30 in one folder; seed 0 of a longer run, still training, in another; seed 3
    # has not reached step 20 yet.
    runs = (("short", 1, [0, 10, 100, 110], True), ("short", 2, [0, 20, 200, 210], True),
            ("long", 0, [0, 30, 600, 700, 800], False), ("long", 3, [0, 5], False))  # fmt: skip
    for folder, seed, returns, done in runs:
        run = tmp_path / folder / "maddpg" / "sb3_adama-HalfCheetah-2x3-v0" / "adama_adam_floor" / f"seed_{seed}"
        run.mkdir(parents=True)
        config = dict(algo="maddpg", env="sb3_adama/HalfCheetah-2x3-v0", method="adama_adam_floor", seed=seed)
        (run / "config.json").write_text(json.dumps({"settings": config}))
        rows = [f"{10 * k},{k},{r},0,2,1\n" for k, r in enumerate(returns)]
        (run / "evaluations.csv").write_text(header + "".join(rows))
        if done:
            (run / "done.json").write_text("{}")
    sys.argv = ["eval_table.py", str(tmp_path / "short"), str(tmp_path / "long"), "--every", "10", "--at", "20"]
    assert eval_table.main() == 0
    row = "| maddpg | HalfCheetah-2x3-v0 | adama_adam_floor | 3 | 300.0 ± 152.8 | 0: 600.0, 1: 100.0, 2: 200.0 | 3 |"
    assert row in capsys.readouterr().out  # mean of 100, 200, 600; s.e. = std (ddof 1) / sqrt(3)
    # The same run given twice would count a seed twice: refused.
    sys.argv = ["eval_table.py", str(tmp_path / "short"), str(tmp_path / "short"), "--at", "20", "--every", "10"]
    with pytest.raises(SystemExit):
        eval_table.main()
    assert "seed 1 is in two of the folders" in capsys.readouterr().err
    sys.argv = ["eval_table.py", str(tmp_path / "short"), "--at", "15", "--every", "10"]
    with pytest.raises(SystemExit):
        eval_table.main()
    assert "multiple of --every" in capsys.readouterr().err


def test_the_sweep_goal_is_judged_only_over_every_budget_of_the_sweep(tmp_path):
    goal = load("goal")
    header = "algo,env,method,seed,timesteps,episodes,n_updates,final_mean_return,final_std_return,best_mean_return,"
    gt, cn = "sb3_adama/GoingTogether-v0", "sb3_adama/CooperativeNavigation-v0"
    runs = {
        "0.01": [(gt, "adam_fixed", -13.0), (gt, "rank", -13.0), (cn, "adam_fixed", -7.0), (cn, "rank", -7.0)],
        "0.1": [(gt, "adam_fixed", -19.0), (gt, "rank", -14.0)],  # CN not swept at 0.1 yet
        "0.5": [(gt, "other", -30.0)],  # a method not compared: its budget does not count
    }
    for budget, rows in runs.items():
        (tmp_path / f"l_{budget}").mkdir()
        lines = [f"maddpg,{env},{method},0,1,1,1,{r},0,0,1" for env, method, r in rows]
        (tmp_path / f"l_{budget}" / "summary.csv").write_text(header + "wall_time_s\n" + "\n".join(lines) + "\n")
    table = "\n".join(goal.sweep_table(tmp_path, ["rank"], "adam_fixed"))
    assert "| GT | 2 | 6.00 | 1.00, 0.17, yes |" in table  # loses 1 where fixed Adam loses 6
    assert "| CN | 1 | 0.00 | 0.00 (over 1 budgets), incomplete |" in table  # one budget says nothing


def test_the_episode_breakdown_adds_up_the_reward_terms_of_each_episode():
    from toy_envs import make_toy_env

    from sb3_adama import MADDPG

    breakdown = load("episode_breakdown")
    assert breakdown.reward_terms({"agent_infos": {"a": {"reward_ctrl": -0.5, "x": 1.0, "reward_name": "n"}}}) == {
        "reward_ctrl": -0.5
    }
    assert breakdown.reward_terms({"reward_forward": 2}) == {"reward_forward": 2.0}
    env = make_toy_env(n_agents=2)
    model = MADDPG("MlpPolicy", env, seed=0)
    rows = breakdown.breakdown(model, env, episodes=2, seed=0)
    assert [row["episode"] for row in rows] == [0, 1]
    for row in rows:
        assert row["length"] >= 1 and row["ended"] in ("terminated", "time limit")
        assert 0.0 <= row["share |a| > 0.95"] <= 1.0 and 0.0 <= row["mean |a|"] <= 1.0


def test_the_episode_breakdown_reads_the_runs_settings_beside_the_model(tmp_path):
    import json

    breakdown = load("episode_breakdown")
    (tmp_path / "checkpoint").mkdir()
    settings = {"env": "sb3_adama/Ant-4x2-v0", "env_kwargs": {"max_episode_steps": 50}}
    (tmp_path / "config.json").write_text(json.dumps({"settings": settings}))
    assert breakdown.run_settings(tmp_path / "checkpoint" / "model.zip") == settings
    assert breakdown.run_settings(tmp_path / "model.zip") == settings
    assert breakdown.run_settings(tmp_path / "checkpoint" / "elsewhere" / "model.zip") == {}


def test_the_budget_sweeps_goal_compares_worst_case_losses_over_all_budgets(tmp_path, capsys):
    robustness = load("robustness")
    # Fixed Adam loses 6 over the sweep; the candidate 1.5 (at most a third: met) where it has every budget.
    assert robustness.against_reference({0.01: -13.0, 0.1: -14.5}, {0.01: -13.0, 0.1: -19.0}, [0.01, 0.1], -21.6) == (
        "1.50 against 6.00, yes"
    )
    assert robustness.against_reference({0.01: -13.0, 0.1: -16.0}, {0.01: -13.0, 0.1: -19.0}, [0.01, 0.1], -21.6) == (
        "3.00 against 6.00, no"
    )
    assert robustness.against_reference({0.01: -13.0}, {0.01: -13.0, 0.1: -19.0}, [0.01, 0.1], None) == (
        "incomplete (1 of 2 budgets)"
    )
    # Only the goal's budgets count (an extra l = 1 where the candidate collapses is left out) ...
    assert robustness.against_reference(
        {0.01: -13.0, 0.1: -14.5, 1.0: -30.0}, {0.01: -13.0, 0.1: -19.0, 1.0: -19.0}, [0.01, 0.1], -21.6
    ) == ("1.50 against 6.00, yes")
    # ... and an infinite loss (diverged, no floor) never meets it.
    assert robustness.against_reference(
        {0.01: -13.0, 0.1: -math.inf}, {0.01: -13.0, 0.1: -math.inf}, [0.01, 0.1], None
    ) == ("inf against inf, no")
    header = "algo,env,method,seed,timesteps,episodes,n_updates,final_mean_return,final_std_return,best_mean_return,"
    for budget, fixed, adama in (("0.01", -13.0, -13.0), ("0.1", -19.0, -14.0)):
        (tmp_path / f"l_{budget}").mkdir()
        rows = [
            f"maddpg,sb3_adama/GoingTogether-v0,{m},0,1,1,1,{r},0,0,1"
            for m, r in (("adam_fixed", fixed), ("adama_adam", adama))
        ]
        (tmp_path / f"l_{budget}" / "summary.csv").write_text(header + "wall_time_s\n" + "\n".join(rows) + "\n")
    robustness.main([str(tmp_path), "--budgets", "0.01,0.1"])
    assert "| GT | adama_adam | 1.00 against 6.00, yes |" in capsys.readouterr().out
    robustness.main([str(tmp_path)])  # the five budgets: not all run
    assert "| GT | adama_adam | incomplete (2 of 5 budgets) |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        robustness.main([str(tmp_path), "--reference", "adam_fxed"])
    assert "has no runs" in capsys.readouterr().err


def test_the_td3_check_gives_sb3s_td3_and_maddpg_the_same_settings():
    pytest.importorskip("gymnasium_robotics", reason="MaMuJoCo (the mujoco extra) is not installed")
    td3_check = load("td3_check")
    env = td3_check.make_env(0)
    sb3, ours = (
        td3_check.make_model(m, env, 0, learning_rate=3e-4, learning_starts=25_000, buffer_size=1000)
        for m in ("sb3_td3", "maddpg_td3")
    )
    for name in ("batch_size", "learning_starts", "tau", "gamma", "gradient_steps", "policy_delay",
                 "target_policy_noise", "target_noise_clip"):  # fmt: skip
        assert getattr(sb3, name) == getattr(ours, name), name
    assert sb3.learning_starts == 25_000 and sb3.train_freq == ours.train_freq
    # SB3's TD3 steps its targets at every actor update (every policy_delay-th); MADDPG only every
    # target_update_interval-th update among those.
    assert ours.target_update_interval == 1
    assert sb3.policy.critic.n_critics == 2 and len(ours.policy.critic.critics) == 2
    assert ours.lr_controller.critic_lr == ours.lr_controller.actor_lr_norm == 3e-4 == sb3.learning_rate
    assert float(sb3.action_noise._sigma[0]) == float(ours.action_noise._sigma[0]) == 0.1
    # The diagnostic variant changes what its networks read and nothing else: SB3's input, the env's 210 values.
    whole = td3_check.make_model("maddpg_td3_whole_obs", env, 0, learning_rate=3e-4, buffer_size=1000)
    assert ours.policy.agent_layout["obs_slices"] == [[0, 105]] and ours.policy.agent_layout["critic_obs_slice"] == [
        105, 210
    ]  # fmt: skip
    assert whole.policy.agent_layout["obs_slices"] == [[0, 210]] and whole.policy.agent_layout["critic_obs_slice"] == [
        0, 210
    ]  # fmt: skip
    assert whole.actors[0].mu[0].in_features == sb3.actor.mu[0].in_features == 210
    for name in ("batch_size", "tau", "policy_delay", "target_update_interval", "target_policy_noise"):
        assert getattr(whole, name) == getattr(ours, name), name
    # The variant with both of SB3's ways: its input, and its critic stepping first (the whole-obs one keeps MADDPG's
    # order).
    both = td3_check.make_model("maddpg_td3_sb3_update", env, 0, learning_rate=3e-4, buffer_size=1000)
    assert both.policy.agent_layout == whole.policy.agent_layout
    assert type(whole).__name__ == "MADDPG" and type(both).__name__ == "CriticFirstMADDPG"
    env.close()


def test_the_td3_check_table_thins_its_rows_and_gives_the_mean_of_the_last_evaluations(tmp_path, capsys):
    td3_check = load("td3_check")
    header = "timesteps,mean_return,std_return,wall_time_s\n"
    (tmp_path / "sb3_td3.csv").write_text(header + "".join(f"{10 * k},{k},0.5,1\n" for k in range(7)))
    (tmp_path / "maddpg_td3.partial.csv").write_text(header + "0,1,0,0\n10,2,0,1\n")
    td3_check.print_table(tmp_path, list(td3_check.METHODS), every=20, last=5)
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| steps | sb3_td3 | maddpg_td3 (unfinished) |"
    assert [line.split(" | ")[0] for line in lines[2:-1]] == ["| 0", "| 20", "| 40", "| 60"]
    # The mean of evaluations 2 to 6 (steps 20 to 60); a method with fewer than 5 evaluations has none.
    assert lines[-1] == "| mean of the last 5 | 4.0 (from 20) |  |"


def test_the_td3_checks_critic_first_variant_steps_the_critic_once_before_the_actors_gradient():
    pytest.importorskip("gymnasium_robotics", reason="MaMuJoCo (the mujoco extra) is not installed")
    import torch as th

    td3_check = load("td3_check")
    models = {}
    for method in ("maddpg_td3", "maddpg_td3_critic_first"):
        env = td3_check.make_env(0)
        model = td3_check.make_model(method, env, 0, learning_starts=200, buffer_size=1000)
        model.learn(200)  # the same random warm-up in both, no update yet
        model.train(gradient_steps=2, batch_size=32)  # the critic alone, then the critic and the actor (delay 2)
        models[method] = model
        env.close()
    plain, first = models.values()
    critic_state = first.policy.critic_optimizer.state_dict()["state"]
    assert all(int(s["step"]) == 2 for s in critic_state.values())  # one critic step per update, not two
    for a, b in zip(plain.critic.parameters(), first.critic.parameters()):
        assert th.equal(a, b)  # the critic's steps are the same: its gradient is taken before either steps
    # The actor's gradient went through the stepped critic: its step differs.
    assert not all(th.equal(a, b) for a, b in zip(plain.actors.parameters(), first.actors.parameters()))
    assert "step" not in vars(first.policy.critic_optimizer)  # the optimizer's own step again after train()


def _sb3_and_package_from_the_same_weights(td3_check, method):
    """SB3's TD3 and the check's ``method`` on Pendulum, the second with the first's weights, both fed one batch."""
    import gymnasium as gym
    from stable_baselines3.common.logger import configure

    sb3 = td3_check.make_model("sb3_td3", gym.make("Pendulum-v1"), 0, learning_starts=100, buffer_size=500)
    ours = td3_check.make_model(method, gym.make("Pendulum-v1"), 0, learning_starts=100, buffer_size=500)
    ours.set_logger(configure(None, []))
    sb3.learn(150)
    batch = sb3.replay_buffer.sample(64)
    pairs = [(sb3.actor.mu, ours.actors[0].mu), (sb3.actor_target.mu, ours.policy.actors_target[0].mu)]
    for k in range(2):
        pairs.append((getattr(sb3.critic, f"qf{k}"), ours.critic.critics[k].q_net))
        pairs.append((getattr(sb3.critic_target, f"qf{k}"), ours.policy.critic_target.critics[k].q_net))
    for source, target in pairs:
        target.load_state_dict(source.state_dict())
    for model in (sb3, ours):
        model.replay_buffer.sample = lambda *args, **kwargs: batch
        model._n_updates = 0
    for optimizer in (sb3.critic.optimizer, sb3.actor.optimizer):
        optimizer.state.clear()
    return sb3, ours, pairs


def test_the_td3_checks_learners_take_sb3s_td3_step_but_for_the_order_of_the_critics_and_the_actors():
    # What the check compares: with one agent reading what SB3's TD3 reads, the package's MADDPG with TD3's options
    # is SB3's TD3 update but for one thing, the actor's gradient taken before the critic's step of the same update.
    import torch as th

    td3_check = load("td3_check")

    def same(pairs):
        return all(th.equal(a, b) for s, t in pairs for a, b in zip(s.parameters(), t.parameters()))

    def update(*models):  # one gradient step each, drawing the same target-smoothing noise
        for model in models:
            th.manual_seed(model._n_updates)
            model.train(1, 64)

    # The variant that reads SB3's input and steps the critic first, as SB3 does.
    sb3, first, pairs = _sb3_and_package_from_the_same_weights(td3_check, "maddpg_td3_sb3_update")
    for _ in range(4):  # two actor updates (policy delay 2), targets after each
        update(sb3, first)
        assert same(pairs)  # to the bit: the critics, the actor and both targets
    sb3, plain, pairs = _sb3_and_package_from_the_same_weights(td3_check, "maddpg_td3_whole_obs")
    update(sb3, plain)
    assert same(pairs)  # a critic-only update is SB3's
    update(sb3, plain)
    assert same(pairs[2:3] + pairs[4:5]) and not same(pairs[:1])  # the critics' steps are, the actor's is not


def test_the_rates_table_keeps_maddpg_and_dops_runs_of_one_method_apart(tmp_path, capsys):
    import json
    import sys

    auto_m = load("auto_m")
    for algo, seed, rates in (("maddpg", 0, [40.0, 1e-3, 5e-4]), ("maddpg", 1, [60.0, 3e-3, 7e-4]),
                              ("dop", 0, [10.0, 2e-3, 1e-4])):  # fmt: skip
        run = tmp_path / algo / "sb3_adama-HalfCheetah-2x3-v0" / "adama_adam" / f"seed_{seed}"
        run.mkdir(parents=True)
        settings = dict(algo=algo, env="sb3_adama/HalfCheetah-2x3-v0", method="adama_adam", seed=seed)
        (run / "config.json").write_text(json.dumps({"settings": settings}))
        (run / "rates.json").write_text(json.dumps({"rates": rates}))
        (run / "done.json").write_text("{}")
    sys.argv = ["auto_m.py", str(tmp_path), "--methods", "adama_adam"]
    auto_m.main()
    out = capsys.readouterr().out
    assert "| HalfCheetah-2x3-v0 | DOP adama_adam | 1 | 10; 10–10 | – | 0.0020 | 0.0001 |" in out
    assert "| HalfCheetah-2x3-v0 | MADDPG adama_adam | 2 | 50; 40–60 | – | 0.0020 | 0.0006 |" in out


def test_the_directions_table_gives_each_agents_share_and_how_often_it_was_starved_in_each_run(tmp_path, capsys):
    import json
    import sys

    directions = load("directions")
    # Seed 0: agent_1's share falls to 0 after the first fifth of the logged updates, then 0.2; seed 1: both learn.
    starved = np.r_[np.full(20, 0.7), np.full(60, 0.0), np.full(20, 0.2)]
    split = {0: (np.r_[np.full(20, 0.7), np.full(80, 1.0)], starved), 1: (np.full(100, 0.6), np.full(100, 0.8))}
    for seed, (first, second) in split.items():
        run = tmp_path / "dop" / "sb3_adama-HalfCheetah-2x3-v0" / "adama_adam" / f"seed_{seed}"
        run.mkdir(parents=True)
        settings = dict(algo="dop", env="sb3_adama/HalfCheetah-2x3-v0", method="adama_adam", seed=seed)
        (run / "config.json").write_text(json.dumps({"settings": settings}))
        (run / "done.json").write_text(json.dumps({"final_mean_return": 1000.0 * (seed + 1)}))
        rows = ["tag,step,value"] + [
            f"lr/actor_direction/agent_{k},{step},{value}"
            for k, values in enumerate((first, second))
            for step, value in enumerate(values)
        ]
        (run / "scalars.csv").write_text("\n".join(rows) + "\n")
    sys.argv = ["directions.py", str(tmp_path), "--methods", "adama_adam"]
    directions.main()
    out = capsys.readouterr().out
    assert "| DOP | HalfCheetah-2x3-v0 | adama_adam | 0 | 1,000.0 | agent_0 1.000 (0), agent_1 0.050 (75) |" in out
    assert "| DOP | HalfCheetah-2x3-v0 | adama_adam | 1 | 2,000.0 | agent_0 0.600 (0), agent_1 0.800 (0) |" in out
    (tmp_path / "dop" / "sb3_adama-HalfCheetah-2x3-v0" / "adama_adam" / "seed_1" / "done.json").unlink()  # training
    directions.main()
    assert "| 1 |" not in capsys.readouterr().out
    sys.argv.append("--running")
    directions.main()
    out = capsys.readouterr().out
    assert "| DOP | HalfCheetah-2x3-v0 | adama_adam | 1 | – | agent_0 0.600 (0), agent_1 0.800 (0) |" in out


def test_the_contributions_table_gives_the_median_over_seeds_or_one_row_per_seed(tmp_path, capsys):
    import json
    import sys

    contributions = load("contributions")
    # Seed 0's critic contribution sits at 2 m (l_c at its ceiling) throughout, seed 1's at 0.5 m.
    for seed, ratio in ((0, 2.0), (1, 0.5)):
        run = tmp_path / "maddpg" / "sb3_adama-HalfCheetah-2x3-v0" / "adama_adam" / f"seed_{seed}"
        run.mkdir(parents=True)
        settings = dict(algo="maddpg", env="sb3_adama/HalfCheetah-2x3-v0", method="adama_adam", seed=seed)
        (run / "config.json").write_text(json.dumps({"settings": settings}))
        (run / "done.json").write_text("{}")
        rows = ["tag,step,value"]
        rows += [f"adama/critic_contribution,{step},{ratio * 40.0}" for step in range(100)]
        rows += [f"adama/m,{step},40.0" for step in range(100)]
        (run / "scalars.csv").write_text("\n".join(rows) + "\n")
    sys.argv = ["contributions.py", str(tmp_path), "--methods", "adama_adam"]
    contributions.main()
    out = capsys.readouterr().out
    assert "| HalfCheetah-2x3-v0 | adama_adam | 2 |" + " 1.25 (0 / 50) |" * 4 in out
    sys.argv.append("--per-seed")
    contributions.main()
    out = capsys.readouterr().out
    assert "| HalfCheetah-2x3-v0 | adama_adam | 0 |" + " 2 (0 / 100) |" * 4 in out
    assert "| HalfCheetah-2x3-v0 | adama_adam | 1 |" + " 0.5 (0 / 0) |" * 4 in out
    (tmp_path / "maddpg" / "sb3_adama-HalfCheetah-2x3-v0" / "adama_adam" / "seed_1" / "done.json").unlink()  # training
    contributions.main()
    assert "| 1 |" not in capsys.readouterr().out
    sys.argv.append("--running")
    contributions.main()
    assert "| HalfCheetah-2x3-v0 | adama_adam | 1 |" + " 0.5 (0 / 0) |" * 4 in capsys.readouterr().out
