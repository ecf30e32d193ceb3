"""The figures command writes the paper's figures from a small experiment log."""

import shutil

import numpy as np
import pytest

from sb3_adama.experiments import plan_runs, run_experiments
from sb3_adama.plot import learning_curves, main

GT = "sb3_adama/GoingTogether-v0"


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    output = tmp_path_factory.mktemp("experiments")
    specs = plan_runs(
        "maddpg", [GT], {GT: ["adama", "fixed"]}, [0, 1], output, timesteps=600, eval_freq=200, eval_episodes=4,
        hyperparams={"batch_size": 32, "learning_starts": 100, "buffer_size": 2000}, save_model=False,
    )  # fmt: skip
    run_experiments(specs, output, workers=1, progress_bar=False)
    return output


def test_plot_all_writes_every_figure(small_log, tmp_path, capsys):
    assert main(["all", "--input", str(small_log), "--output", str(tmp_path), "--m", "5,20"]) == 0
    names = {path.name for path in tmp_path.iterdir()}
    stems = ["curves_maddpg"] + [
        f"{kind}_maddpg_sb3_adama-GoingTogether-v0_seed0" for kind in ("actor_rates", "rates", "critic_contribution")
    ]
    assert names == {f"{stem}.{fmt}" for stem in stems for fmt in ("png", "pdf")}
    for path in tmp_path.iterdir():
        assert path.read_bytes().startswith(b"\x89PNG\r\n\x1a\n" if path.suffix == ".png" else b"%PDF-")
        assert path.stat().st_size > 10_000
    assert sorted(capsys.readouterr().out.split()) == sorted(str(tmp_path / name) for name in names)


def test_learning_curves_are_mean_and_std_over_seeds(small_log):
    rows = [
        {"env": GT, "method": "m", "seed": seed, "timesteps": t, "episodes": t / 10, "mean_return": r}
        for seed, returns in ((0, (1.0, 3.0)), (1, (3.0, 7.0)))
        for t, r in zip((0.0, 100.0), returns)
    ]
    curve = learning_curves(rows)[(GT, "m")]
    assert curve["x"].tolist() == [0.0, 10.0] and curve["mean"].tolist() == [2.0, 5.0]
    assert curve["std"].tolist() == [1.0, 2.0] and curve["n_seeds"] == 2


def test_filters_and_bad_input(small_log, tmp_path, capsys):
    assert (
        main(
            [
                "curves",
                "--input",
                str(small_log),
                "--output",
                str(tmp_path),
                "--formats",
                "png",
                "--methods",
                "fixed",
                "--x",
                "timesteps",
            ]
        )
        == 0
    )
    assert [path.name for path in tmp_path.iterdir()] == ["curves_maddpg.png"]
    # Only AdaMa adapts the rates among these runs; asking for Fixed lr's rates finds nothing to draw.
    assert main(["rates", "--input", str(small_log), "--output", str(tmp_path / "none"), "--methods", "fixed"]) == 1
    err = capsys.readouterr().err  # what the inputs hold, and why a fixed-rate run draws no rates
    assert "methods ['adama', 'fixed']" in err and "seeds ['0', '1']" in err and "whose controller adapts" in err
    with pytest.raises(SystemExit):
        main(["curves", "--input", str(tmp_path / "missing")])
    assert "not a folder" in capsys.readouterr().err


def test_labels_tell_apart_runs_of_one_method_from_several_folders(small_log, tmp_path, monkeypatch):
    import sb3_adama.plot as plot

    figures = {}
    monkeypatch.setattr(plot, "save", lambda figure, output, name, formats: figures.setdefault(name, figure) and [])
    plot.make_figures(
        ["curves", "rates"], [small_log, small_log], tmp_path, ("png",), methods=["adama"], labels=["m = 40", "m = 60"]
    )
    legend = [text.get_text() for text in figures["curves_maddpg"].axes[0].get_legend().get_texts()]
    assert legend == ["m = 40 (2)", "m = 60 (2)"]
    titles = [ax.get_title() for ax in figures[f"rates_maddpg_{GT.replace('/', '-')}_seed0"].axes if ax.has_data()]
    assert titles == ["m = 40, GT, seed 0", "m = 60, GT, seed 0"]
    with pytest.raises(ValueError, match="one label per --input"):
        plot.make_figures(["curves"], [small_log, small_log], tmp_path, labels=["only one"])
    # Without --methods, the folder's adama and fixed runs would be one curve under one label: refused.
    for kinds in (["curves"], ["rates"]):
        with pytest.raises(ValueError, match=r"hold the methods \['adama', 'fixed'\]"):
            plot.make_figures(kinds, [small_log], tmp_path, labels=["one"])


def test_an_input_folder_without_runs_is_refused_and_left_as_it_was(small_log, tmp_path):
    import sb3_adama.plot as plot

    too_deep = small_log / "maddpg"  # one level below the runner's output
    before = sorted(p.name for p in too_deep.iterdir())
    with pytest.raises(ValueError, match="holds no run of"):
        plot.make_figures(["curves"], [too_deep], tmp_path)
    assert sorted(p.name for p in too_deep.iterdir()) == before  # no results.csv / summary.csv written there
    # Runs that have not finished (no done.json), and no results files yet: refused, and still none written.
    unfinished = tmp_path / "unfinished"
    shutil.copytree(small_log, unfinished)
    for path in [*unfinished.glob("*.csv"), *unfinished.glob("*/*/*/seed_*/done.json")]:
        path.unlink()
    with pytest.raises(ValueError, match="holds no finished run yet"):
        plot.make_figures(["curves"], [unfinished], tmp_path / "figures")
    assert not list(unfinished.glob("*.csv"))


def test_until_draws_what_the_runs_logged_up_to_a_common_budget(small_log, tmp_path, monkeypatch):
    import sb3_adama.plot as plot

    drawn = {"curves": [], "rates": []}
    curves, binned = plot.figure_learning_curves, plot._bin
    record_rows = lambda rows, *args: drawn["curves"].extend(rows) or curves(rows, *args)  # noqa: E731
    monkeypatch.setattr(plot, "figure_learning_curves", record_rows)
    monkeypatch.setattr(plot, "_bin", lambda x, y, points: drawn["rates"].append(x) or binned(x, y, points))
    argv = ["curves", "rates", "--input", str(small_log), "--output", str(tmp_path), "--formats", "png"]
    argv += ["--x", "timesteps"]
    assert main(argv) == 0
    assert max(row["timesteps"] for row in drawn["curves"]) == 600 and max(x.max() for x in drawn["rates"]) > 200
    drawn["curves"].clear(), drawn["rates"].clear()
    assert main([*argv, "--until", "200"]) == 0
    assert sorted({row["timesteps"] for row in drawn["curves"]}) == [0, 200]
    assert drawn["rates"] and all(x.max() <= 200 for x in drawn["rates"] if len(x))
    with pytest.raises(SystemExit):
        main([*argv, "--until", "0"])


def test_read_scalars_counts_each_step_once_across_files_and_resumes(tmp_path):
    """
    A run resumed from a checkpoint writes a second event file into the same folder that repeats the steps its
    interrupted process logged after the checkpoint: each step is read once, with the values of the run that went
    on, for every tag (also one the resumed run logs later or never); files are taken in the order they were
    written, whatever their names; several values at one step of one file are all kept (several gradient steps per
    env step); TF2's tensor scalars are read; a record cut short at the end of a file (a process killed while
    writing) is left out, not an error.
    """
    import os
    import time

    from tensorboard.compat.proto.summary_pb2 import Summary
    from tensorboard.util import tensor_util
    from torch.utils.tensorboard import SummaryWriter

    from sb3_adama.plot import read_scalars

    folder = tmp_path / "tb" / "run_1"
    first = SummaryWriter(str(folder))
    for step in range(0, 60, 10):  # the interrupted process got to 50; its checkpoint was at 30
        first.add_scalar("lr/critic", 1.0 + step, step)
    first.add_scalar("lr/sparse", 1.0, 40)
    first.add_scalar("lr/only_first", 1.0, 20)
    first.add_scalar("lr/only_first", 2.0, 45)
    first.close()
    time.sleep(1.1)  # tensorboard names files by the second they start
    second = SummaryWriter(str(folder))
    for step in range(40, 80, 10):
        second.add_scalar("lr/critic", 100.0 + step, step)
    second.add_scalar("lr/critic", 171.0, 70)  # a second gradient step at env step 70
    second.add_scalar("lr/sparse", 2.0, 60)
    tf2 = Summary(value=[Summary.Value(tag="lr/tf2", tensor=tensor_util.make_tensor_proto(np.float32(0.5)))])
    second.file_writer.add_summary(tf2, 60)
    second.close()
    older, newer = sorted(folder.glob("events.out.tfevents.*"))
    # Names that sort the other way round: the order is the files' own (their first event's time).
    older.rename(folder / "events.out.tfevents.9999999999.host.1.0")
    with newer.open("ab") as file:  # a record's header promising 64 bytes, and 3 of them
        file.write(b"\x40\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00abc")
    assert len(os.listdir(folder)) == 2
    scalars = read_scalars(tmp_path, ["lr/"])
    assert sorted(scalars) == ["lr/critic", "lr/only_first", "lr/sparse", "lr/tf2"]
    steps, values = scalars["lr/critic"]
    assert steps.tolist() == [0, 10, 20, 30, 40, 50, 60, 70, 70]
    assert values.tolist() == [1, 11, 21, 31, 140, 150, 160, 170, 171]
    assert [array.tolist() for array in scalars["lr/sparse"]] == [[60], [2.0]]
    assert [array.tolist() for array in scalars["lr/only_first"]] == [[20], [1.0]]
    assert [array.tolist() for array in scalars["lr/tf2"]] == [[60], [0.5]]


def test_a_runs_scalar_digest_stands_in_for_its_tensorboard_logs(small_log, tmp_path):
    """
    docs/results/scalar_digest.py keeps what the study reads from a run's tensorboard logs (which are not
    committed): once the logs are gone, the figures are drawn from the binned scalars.csv and the rates tables read
    the exact numbers of rates.json, the same as from the logs.
    """
    import shutil

    from test_study_scripts import load

    from sb3_adama.plot import _bin, read_scalars, write_scalar_digest

    auto_m, contributions, scalar_digest = (load(name) for name in ("auto_m", "contributions", "scalar_digest"))
    runs = tmp_path / "runs"
    shutil.copytree(small_log, runs)
    run = next(path.parent for path in runs.glob("**/adama/seed_0/config.json"))
    logged = read_scalars(run, scalar_digest.TAGS)  # what the study reads
    assert {"lr/critic", "lr/actor_norm", "adama/m", "adama/critic_contribution"} <= set(logged)
    rates, phases = auto_m.run_rates(run), contributions.run_phase_stats(run, 0.1)
    assert rates is not None and phases is not None

    assert scalar_digest.main([str(runs)]) == 0
    digested = {path.parent for path in runs.glob("**/rates.json")}
    assert digested == {path.parent for path in runs.glob("**/done.json")}  # every finished run, fixed ones too
    for path in digested:
        shutil.rmtree(path / "tb")
    assert auto_m.run_rates(run) == rates and contributions.run_phase_stats(run, 0.1) == phases
    assert contributions.run_phase_stats(run, 0.3) is None  # an ε it did not keep: no made-up numbers
    kept = read_scalars(run, ["lr/", "adama/"])
    assert sorted(kept) == sorted(logged)  # the digest's tags only
    for tag, (steps, values) in logged.items():  # fewer points than the bins: every value as logged
        np.testing.assert_array_equal(kept[tag][0], steps)
        np.testing.assert_array_equal(kept[tag][1], values)
    assert sorted(read_scalars(run, ["lr/critic"])) == ["lr/critic"]

    # More points than bins: the bins' means, as the figures draw them.
    (run / "tb").mkdir()
    shutil.copytree(small_log / run.relative_to(runs) / "tb", run / "tb", dirs_exist_ok=True)
    write_scalar_digest(run, points=7)
    shutil.rmtree(run / "tb")
    steps, values = read_scalars(run, ["lr/critic"])["lr/critic"]
    expected = _bin(*logged["lr/critic"], 7)
    np.testing.assert_allclose(steps, expected[0], rtol=1e-12)
    np.testing.assert_allclose(values, expected[1], rtol=1e-12)
    assert len(steps) == 7

    figures = tmp_path / "figures"
    assert main(["rates", "--input", str(runs), "--output", str(figures), "--formats", "png"]) == 0
    assert any(figures.glob("rates_*.png"))


def test_scalars_carried_with_a_portable_checkpoint_are_read_as_the_runs_first_event_file(small_log, tmp_path):
    """
    An unfinished run continued on another machine starts its tensorboard logs again: what it logged before is
    carried (scalars_carried.npz, every value) and read first; the new logs replace it from their first step on.
    """
    import shutil

    from torch.utils.tensorboard import SummaryWriter

    from sb3_adama.plot import read_scalars, write_carried_scalars

    source = next(path.parent for path in small_log.glob("**/adama/seed_0/config.json"))
    run = tmp_path / "run"
    shutil.copytree(source, run)
    logged = read_scalars(run, ["lr/"])
    assert write_carried_scalars(run, ["lr/critic", "lr/actor_norm"]) == run / "scalars_carried.npz"
    assert write_carried_scalars(run, ["no/such/tag"]) is None
    shutil.rmtree(run / "tb")
    carried = read_scalars(run, ["lr/"])
    assert sorted(carried) == ["lr/actor_norm", "lr/critic"]  # only the tags carried
    for tag in carried:
        np.testing.assert_array_equal(carried[tag][0], logged[tag][0])
        np.testing.assert_array_equal(carried[tag][1], logged[tag][1])  # tensorboard's float32 values, all kept
    # The run goes on elsewhere from a checkpoint at the middle step: its new log replaces what came after it.
    steps = logged["lr/critic"][0]
    middle = int(steps[len(steps) // 2])
    writer = SummaryWriter(str(run / "tb" / "adama_1"))
    for step in (middle, middle + 10, int(steps[-1]) + 50):
        writer.add_scalar("lr/critic", 0.5, step)
    writer.close()
    critic_steps, critic_values = read_scalars(run, ["lr/critic"])["lr/critic"]
    before = steps < middle
    assert critic_steps.tolist() == [*steps[before].tolist(), middle, middle + 10, int(steps[-1]) + 50]
    np.testing.assert_array_equal(critic_values[: before.sum()], logged["lr/critic"][1][before])
    assert critic_values[before.sum() :].tolist() == [0.5, 0.5, 0.5]


def test_rates_of_runs_whose_logs_are_gone_are_refused_not_drawn_empty(small_log, tmp_path, capsys):
    logs = tmp_path / "logs"
    shutil.copytree(small_log, logs)
    runs = sorted(logs.glob("maddpg/*/adama/seed_0"))
    shutil.rmtree(runs[0] / "tb")  # the only adaptive run of seed 0: nothing to draw
    with pytest.raises(SystemExit) as refused:
        main(["rates", "--input", str(logs), "--output", str(tmp_path / "figures")])
    err = capsys.readouterr().err
    assert refused.value.code == 2 and "1 of 1 run(s) have no lr/critic or lr/actor_norm scalars" in err
    assert "tb/ folder is gone" in err and not (tmp_path / "figures").exists()
    # Asked beside a figure that can be drawn, it is left out with a warning, and the other is written.
    assert main(["curves", "rates", "--input", str(logs), "--output", str(tmp_path / "figures")]) == 0
    assert "That figure is left out" in capsys.readouterr().err
    assert sorted(path.name for path in (tmp_path / "figures").iterdir()) == ["curves_maddpg.pdf", "curves_maddpg.png"]
    (tmp_path / "file").write_text("mine")
    with pytest.raises(SystemExit) as refused:
        main(["curves", "--input", str(small_log), "--output", str(tmp_path / "file")])
    assert refused.value.code == 2 and "--output" in capsys.readouterr().err
    assert (tmp_path / "file").read_text() == "mine"


@pytest.fixture
def drawn_lines(monkeypatch):
    """Every line the figures draw, as (its axes, its label, the colour it was given)."""
    import matplotlib.axes

    drawn = []
    plot_line = matplotlib.axes.Axes.plot

    def record(ax, *args, **kwargs):
        drawn.append((ax, kwargs.get("label"), kwargs.get("color")))
        return plot_line(ax, *args, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "plot", record)
    return drawn


def test_each_rate_keeps_its_colour_in_every_panel_whatever_order_its_run_logged_it(small_log, tmp_path, drawn_lines):
    """Panels side by side are read by colour: l_c is one colour in all of them, and so is each agent's share."""
    import csv

    from sb3_adama.plot import write_scalar_digest

    runs = {}
    for name, reverse in (("logged", False), ("reversed", True)):
        runs[name] = tmp_path / name
        shutil.copytree(small_log, runs[name])
        run = next(path.parent for path in runs[name].glob("**/adama/seed_0/config.json"))
        write_scalar_digest(run)
        shutil.rmtree(run / "tb")
        with (run / "scalars.csv").open(newline="") as file:
            reader = csv.DictReader(file)
            fields, rows = reader.fieldnames, list(reader)
        rows.sort(key=lambda row: row["tag"], reverse=reverse)  # the other run lists its tags the other way round
        with (run / "scalars.csv").open("w", newline="") as file:
            writer = csv.DictWriter(file, fields)
            writer.writeheader()
            writer.writerows(rows)
    drawn = drawn_lines
    for kind in ("rates", "actor-rates"):
        drawn.clear()
        argv = [kind, "--input", str(runs["logged"]), "--input", str(runs["reversed"]), "--labels", "a,b"]
        assert main([*argv, "--output", str(tmp_path / kind), "--formats", "png", "--methods", "adama"]) == 0
        panels = {ax for ax, _, _ in drawn}
        colours = {(label, colour) for _, label, colour in drawn}
        labels = {label for _, label, _ in drawn}
        assert len(panels) == 2 and len(labels) >= 2 and len(colours) == len(labels)  # one colour per quantity
        if kind == "rates":
            assert colours == {("$l_c$", "C0"), (r"$\|l_a\|$", "C1")}
        else:
            assert sorted(colours) == [(f"agent_{i}", f"C{i}") for i in range(len(labels))]


def test_each_method_keeps_its_colour_in_every_panel_and_every_algorithms_figure(tmp_path, drawn_lines):
    """A method that one env (or one algorithm) lacks does not shift the others' colours."""
    import csv

    fields = ["algo", "env", "method", "seed", "timesteps", "episodes", "mean_return", "std_return"]
    runs = [("dop", "a", "late"), ("maddpg", "a", "sgd"), ("maddpg", "a", "adam"), ("maddpg", "b", "adam")]
    (tmp_path / "runs").mkdir()
    with (tmp_path / "runs" / "results.csv").open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(fields)
        for algo, env, method in runs:
            for seed in (0, 1):
                writer.writerows([algo, env, method, seed, t, t / 10, seed + t / 100, 0.0] for t in (0, 100))
    drawn = drawn_lines
    argv = ["curves", "--input", str(tmp_path / "runs"), "--output", str(tmp_path / "figures"), "--formats", "png"]
    assert main(argv) == 0
    colours = {label: {colour for _, line, colour in drawn if line == label} for _, label, _ in drawn}
    assert len(drawn) == 4 and all(len(used) == 1 for used in colours.values())  # adam: one colour in a and b
    assert len({colour for (colour,) in colours.values()}) == 3  # and sgd's and late's are others
