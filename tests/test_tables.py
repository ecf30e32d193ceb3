"""`python -m sb3_adama.experiments table`: the final returns and budgets of finished runs, as Markdown."""

import csv
import math

import pytest

from sb3_adama.experiments.__main__ import main
from sb3_adama.experiments.runner import SUMMARY_FIELDS
from sb3_adama.experiments.tables import budget_table, load_cells, returns_table

GT, CN = "sb3_adama/GoingTogether-v0", "sb3_adama/CooperativeNavigation-v0"


def write_summary(path, runs):
    """runs: (env, method, seed, final return, wall time)."""
    with open(path, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=SUMMARY_FIELDS)
        writer.writeheader()
        for env, method, seed, final, wall in runs:
            writer.writerow(dict(
                algo="maddpg", env=env, method=method, seed=seed, timesteps=1000, episodes=40, n_updates=30,
                final_mean_return=final, final_std_return=1.0, best_mean_return=final, wall_time_s=wall,
            ))  # fmt: skip


@pytest.fixture
def summary(tmp_path):
    write_summary(tmp_path / "summary.csv", [
        (GT, "adama", 0, -10.0, 10.0), (GT, "adama", 1, -12.0, 30.0), (GT, "adama", 2, -14.0, 20.0),
        (GT, "fixed", 0, -11.0, 10.0), (GT, "fixed", 1, -11.0, 10.0),
        (CN, "adama", 0, -7.0, 60.0), (CN, "adaptive_magnitude", 0, -6.0, 60.0),
    ])  # fmt: skip
    return tmp_path


def rows(table):
    return {line.split(" | ")[0].removeprefix("| "): line.split(" | ")[1:] for line in table.splitlines()[2:]}


def test_mean_and_standard_error_over_seeds(summary):
    cells = {(cell.env, cell.method): cell for cell in load_cells([summary])}
    adama = cells[GT, "adama"]
    assert adama.n == 3 and adama.mean == pytest.approx(-12.0)
    assert adama.standard_error == pytest.approx(2.0 / math.sqrt(3))  # sample std 2 over sqrt(3)
    assert math.isnan(cells[CN, "adama"].standard_error)  # one seed: no error bar


def test_a_diverged_run_is_reported_as_such_and_never_best(tmp_path):
    # A run whose parameters became NaN ends with a NaN return: the table says so instead of "nan ± nan".
    write_summary(tmp_path / "summary.csv", [
        (GT, "adama", 0, "nan", 10.0), (GT, "adama", 1, -5.0, 10.0),
        (GT, "fixed", 0, -11.0, 10.0), (GT, "fixed", 1, -13.0, 10.0),
        (CN, "adama", 0, "nan", 10.0), (CN, "fixed", 0, "nan", 10.0),
    ])  # fmt: skip
    cells = {(cell.env, cell.method): cell for cell in load_cells([tmp_path])}
    assert cells[GT, "adama"].n_diverged == 1 and cells[GT, "fixed"].n_diverged == 0
    by_method = rows(returns_table(load_cells([tmp_path]), envs=[GT, CN], methods=["adama", "fixed"]))
    assert by_method["AdaMa"][0].startswith("diverged in 1 of 2 (the other: -5.00)")
    assert by_method["Fixed lr"][0].startswith("**-12.00** ± 1.00")  # best: the other method's -5 diverged once
    assert by_method["AdaMa"][1].startswith("diverged in 1 of 1") and "**" not in by_method["Fixed lr"][1]


def test_returns_table_orders_marks_the_best_and_leaves_missing_runs_blank(summary):
    table = returns_table(load_cells([summary]), envs=[GT, CN], methods=["fixed", "adama", "adaptive_magnitude"])
    lines = table.splitlines()
    assert lines[0] == "| method | GT | CN |"
    assert [line.split(" | ")[0] for line in lines[2:]] == ["| Fixed lr", "| AdaMa", r"| Adaptive l_c and \|\|l_a\|\|"]
    by_method = rows(table)
    assert by_method["Fixed lr"][0].startswith("**-11.00** ± 0.00")
    assert by_method["AdaMa"][0].startswith("-12.00 ± 1.15 (n=3)")
    assert by_method["Fixed lr"][1].strip(" |") == ""  # not run in CN
    assert by_method[r"Adaptive l_c and \|\|l_a\|\|"][1].startswith("**-6.00**")
    # Every row has one cell per column, escaped pipes aside.
    assert all(line.replace(r"\|", "").count("|") == 4 for line in lines)


def test_budget_table(summary):
    table = budget_table(load_cells([summary]), envs=[GT])
    assert table.splitlines()[2] == "| maddpg | GT | 5 | 1,000 | 40 | 30 | 16 s | 0.02 h |"
    in_order = budget_table(load_cells([summary]), envs=[CN, GT]).splitlines()[2:]
    assert [line.split(" | ")[1] for line in in_order] == ["CN", "GT"]


def test_cli_prints_both_tables_and_names_the_fix_for_a_wrong_input(summary, tmp_path, capsys):
    assert main(["table", str(summary), "--env", "gt", "--methods", "adama"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "| method | GT |" and "AdaMa" in out and "Fixed" not in out
    assert main(["table", str(summary / "summary.csv"), "--budget"]) == 0
    assert "wall time" in capsys.readouterr().out
    with pytest.raises(SystemExit) as error:
        main(["table", str(tmp_path / "nothing")])
    assert error.value.code == 2
    assert "OUTPUT folder of `python -m sb3_adama.experiments run`" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["table", str(summary), "--methods", "adama", "--env", "pp"])
    err = capsys.readouterr().err
    holds = "the finished runs hold the envs ['sb3_adama/CooperativeNavigation-v0', 'sb3_adama/GoingTogether-v0']"
    assert "No finished run matches" in err and holds in err and "and the methods ['adama'" in err
    # A folder whose runs have not finished: which, and how to go on (it said summary.csv does not exist).
    run = tmp_path / "started" / "maddpg" / "gt" / "adama" / "seed_0"
    run.mkdir(parents=True)
    (run / "config.json").write_text("{}")
    with pytest.raises(SystemExit):
        main(["table", str(tmp_path / "started")])
    err = capsys.readouterr().err
    assert "No run in" in err and "has finished yet (1 unfinished, e.g. 'maddpg/gt/adama/seed_0')" in err
    assert "Run the same `python -m sb3_adama.experiments run` command again" in err


def test_labels_name_the_runs_of_each_input(summary, tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    write_summary(other / "summary.csv", [(GT, "adama", 0, -20.0, 1.0), (GT, "adama", 1, -22.0, 1.0)])
    # A label names one method's runs: an input holding several (adama and fixed) would pool them as one row. Only
    # the envs asked for count (CN's adaptive_magnitude is not in the GT row).
    with pytest.raises(SystemExit):
        main(["table", str(other), str(summary), "--labels", "m = 40,m = auto", "--env", "gt"])
    assert "hold the methods ['adama', 'fixed']" in capsys.readouterr().err
    # --methods picks the runs by their own names before the labels rename them.
    assert main(["table", str(other), str(summary), "--labels", "a,b", "--env", "gt", "--methods", "adama"]) == 0
    table = rows(capsys.readouterr().out)
    assert list(table) == ["a", "b"]
    assert table["a"][0].startswith("-21.00 ± 1.00")
    assert table["b"][0].startswith("**-12.00** ± 1.15 (n=3)")
    with pytest.raises(SystemExit):
        main(["table", str(other), "--labels", "a,b"])
    assert "2 labels for 1 inputs" in capsys.readouterr().err


def test_grid_table_is_critic_rate_by_actor_rate_norm(tmp_path, capsys):
    grid = tmp_path / "grid"
    grid.mkdir()
    trials = [(0, "COMPLETE", 0.01, 0.001, -3.0), (1, "COMPLETE", 0.001, 0.001, -1.0),
              (2, "COMPLETE", 0.001, 0.01, -2.0), (3, "RUNNING", 0.01, 0.01, "")]  # fmt: skip
    with open(grid / "trials.csv", "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["number", "state", "critic_lr", "actor_lr_norm", "score", "timesteps", "episodes",
                         "wall_time_s"])  # fmt: skip
        writer.writerows([(*trial, 100, 10, 1.0) for trial in trials])
    assert main(["table", "--grid", str(grid)]) == 0
    assert capsys.readouterr().out.splitlines() == [
        "| l_c (rows), ‖l_a‖ (columns) | 0.001 | 0.01 |",
        "|---|---:|---:|",
        "| 0.001 | **-1.00** | -2.00 |",
        "| 0.01 | -3.00 |  |",  # the unfinished pair is left blank
    ]
    with pytest.raises(SystemExit):
        main(["table", "--grid", str(tmp_path)])
    assert "folder of a `python -m sb3_adama.experiments grid` search" in capsys.readouterr().err


def write_run_outputs(folder, runs):
    """runs: (env, method, seed, budget, {env step: return}): summary.csv and results.csv as `run` writes them."""
    from sb3_adama.experiments.runner import RESULT_FIELDS

    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "summary.csv", "w", newline="") as summary, open(folder / "results.csv", "w", newline="") as res:
        summaries, results = csv.DictWriter(summary, SUMMARY_FIELDS), csv.DictWriter(res, RESULT_FIELDS)
        summaries.writeheader()
        results.writeheader()
        for env, method, seed, budget, returns in runs:
            for step, value in returns.items():
                results.writerow(dict(
                    algo="maddpg", env=env, method=method, seed=seed, timesteps=step, episodes=step // 25,
                    mean_return=value, std_return=0.5, eval_episodes=4, wall_time_s=step / 100,
                ))  # fmt: skip
            summaries.writerow(dict(
                algo="maddpg", env=env, method=method, seed=seed, timesteps=budget, episodes=budget // 25,
                n_updates=budget, final_mean_return=returns[budget], final_std_return=0.5,
                best_mean_return=max(returns.values()), wall_time_s=budget / 100,
            ))  # fmt: skip


def test_until_compares_runs_of_different_budgets_at_a_common_one(tmp_path, capsys):
    # A 3000-step stage and a 1000-step one: at --until 1000, the long runs count with their evaluation there.
    long, short = tmp_path / "long", tmp_path / "short"
    write_run_outputs(long, [
        (GT, "adam", 0, 3000, {0: -20.0, 1000: -15.0, 2000: -12.0, 3000: -10.0}),
        (GT, "adam", 1, 3000, {0: -20.0, 1000: -17.0, 2000: -13.0, 3000: -11.0}),
        (CN, "adam", 0, 3000, {0: -9.0, 1500: -8.0, 3000: -7.0}),
    ])  # fmt: skip
    write_run_outputs(short, [(GT, "sgd", 0, 1000, {0: -20.0, 500: -19.0, 1000: -18.0})])
    cells = {(c.env, c.method): c for c in load_cells([long, short], until=1000, envs=[GT])}
    assert cells[GT, "adam"].returns == (-15.0, -17.0) and cells[GT, "adam"].timesteps == (1000, 1000)
    assert cells[GT, "sgd"].returns == (-18.0,) and set(cells) == {(GT, "adam"), (GT, "sgd")}
    assert [c.returns for c in load_cells([long])] == [(-10.0, -11.0), (-7.0,)]  # without it: the final returns
    # A run not evaluated at the step (CN's at 0, 1500, 3000) is refused, with the steps it has near it: its return
    # there is not known (an earlier evaluation would pass off an older policy as this budget's).
    with pytest.raises(ValueError, match="no evaluation at env step 1,000 \\(the nearest: 0, 1,500\\)"):
        load_cells([long], until=1000)
    assert main(["table", str(long), str(short), "--until", "1000", "--env", "gt"]) == 0
    assert rows(capsys.readouterr().out)["Adam (0.01)"][0].startswith("**-16.00** ± 1.00")
    # A run that ended before the step has no return there: refused, unless left out.
    with pytest.raises(SystemExit):
        main(["table", str(long), str(short), "--until", "2000", "--env", "gt"])
    assert "ended at 1,000 env steps, before --until 2,000" in capsys.readouterr().err
    assert main(["table", str(long), str(short), "--until", "2000", "--methods", "adam", "--env", "gt"]) == 0
    assert rows(capsys.readouterr().out)["Adam (0.01)"][0].startswith("**-12.50** ± 0.50")
    for extra in (["--budget"], ["--grid"]):
        with pytest.raises(SystemExit):
            main(["table", str(long), "--until", "1000", *extra])
        assert "leave out --until" in capsys.readouterr().err
    # Without results.csv: rebuilt from the run folders when there are finished runs, else refused.
    (short / "results.csv").unlink()
    with pytest.raises(SystemExit):
        main(["table", str(short), "--until", "1000"])
    assert "holds no finished run to rebuild it from" in capsys.readouterr().err


def test_another_csv_of_the_study_passed_to_table_is_named_with_what_to_pass(tmp_path, capsys):
    # results.csv for summary.csv, a summary.csv for --grid's trials.csv: one line each, not a KeyError.
    from sb3_adama.experiments.__main__ import main

    (tmp_path / "results.csv").write_text("algo,env,method,seed,timesteps,mean_return\n")
    (tmp_path / "summary.csv").write_text("algo,env,method,seed,final_mean_return\n")
    for argv, message in (
        (["table", str(tmp_path / "results.csv")], "is not a summary.csv (it has no final_mean_return column)"),
        (["table", "--grid", str(tmp_path / "summary.csv")], "is not a trials.csv (it has no state, critic_lr"),
    ):
        with pytest.raises(SystemExit) as refused:
            main(argv)
        err = capsys.readouterr().err
        assert refused.value.code == 2 and message in err and "Traceback" not in err
