"""Checkpointed runs: a run stopped anywhere and continued equals the same run straight through."""

import csv
import json
import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch as th
from toy_envs import installed_simple_spread, without_actor_floor

from sb3_adama import MADDPG
from sb3_adama.envs.registry import resolve_env_id
from sb3_adama.experiments.checkpoints import CHECKPOINT_FORMAT, PORTABLE_FORMAT
from sb3_adama.experiments.runner import plan_runs, run_one

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONF = ROOT / "docs" / "results" / "study_maddpg.yml"
CHECKPOINT_FREQ = 400
HYPERPARAMS = {"learning_starts": 200, "batch_size": 64, "exploration_episodes": 50, "buffer_size": 20_000}


def budget(env: str) -> dict:
    # The package's batched MPE env (pickled whole in a checkpoint) and a PettingZoo env (replayed).
    return {"timesteps": 2400, "n_envs": 4} if env == "gt" else {"timesteps": 1200, "n_envs": 2}


def spec_for(env: str, output: pathlib.Path, checkpoint_freq: int, **overrides):
    env_id = resolve_env_id(env)
    options = dict(
        conf_file=CONF, eval_freq=300, eval_episodes=2, hyperparams=HYPERPARAMS, tensorboard=False,
        checkpoint_freq=checkpoint_freq, **budget(env),
    )  # fmt: skip
    options.update(overrides)
    (spec,) = plan_runs("maddpg", [env_id], {env_id: ["adama_adam"]}, [1], output, **options)
    return spec


def results(spec) -> tuple[list, dict, th.Tensor]:
    """The run's evaluations and summary without their wall times, and its final parameters."""
    with (spec.path / "evaluations.csv").open() as file:
        evaluations = [{k: v for k, v in row.items() if k != "wall_time_s"} for row in csv.DictReader(file)]
    summary = json.loads((spec.path / "done.json").read_text())
    summary.pop("wall_time_s")
    model = MADDPG.load(spec.path / "model.zip", device="cpu")
    return evaluations, summary, th.cat([p.detach().flatten() for p in model.policy.parameters()])


def assert_same(run, reference) -> None:
    evaluations, summary, params = results(run)
    ref_evaluations, ref_summary, ref_params = results(reference)
    assert evaluations == ref_evaluations and summary == ref_summary
    assert th.equal(params, ref_params)
    assert not (run.path / "checkpoint").exists() and not (run.path / "checkpoint.prev").exists()


@pytest.fixture(scope="module", params=["gt", "spread"])
def straight(request, tmp_path_factory):
    """The reference: the run straight through, without checkpoints."""
    env = "gt" if request.param == "gt" else installed_simple_spread()
    spec = spec_for(env, tmp_path_factory.mktemp("straight"), checkpoint_freq=0)
    run_one(spec)
    return env, spec


def checkpoint_steps(state_file: pathlib.Path) -> int:
    """The env steps of the run's latest checkpoint (0 while there is none, or while it is being replaced)."""
    try:
        return int(json.loads(state_file.read_text())["num_timesteps"])
    except (OSError, ValueError, KeyError):
        return 0


def command(env: str, output: pathlib.Path) -> list[str]:
    options = budget(env)
    return [
        sys.executable, "-m", "sb3_adama.experiments", "run", "--env", env, "--conf-file", str(CONF),
        "--methods", "adama_adam", "--first-seed", "1", "--seeds", "1", "--timesteps", str(options["timesteps"]),
        "--n-envs", str(options["n_envs"]), "--eval-freq", "300", "--eval-episodes", "2",
        "--checkpoint-freq", str(CHECKPOINT_FREQ), "--output", str(output),
        "--workers", "1", "--no-progress-bar", "--hyperparams",
        *[f"{key}={value}" for key, value in HYPERPARAMS.items()],
    ]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGKILL])
def test_a_run_stopped_at_a_random_point_and_continued_equals_the_straight_run(straight, stop, tmp_path):
    env, reference = straight
    env_vars = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    process = subprocess.Popen(command(env, tmp_path), stderr=subprocess.PIPE, text=True, env=env_vars)
    run_dir = next(iter([reference.path])).relative_to(reference.path.parents[3])
    state_file = tmp_path / run_dir / "checkpoint" / "state.json"
    deadline = time.time() + 120

    def wait_for_checkpoint(steps: int) -> float:
        while checkpoint_steps(state_file) < steps:
            assert process.poll() is None and time.time() < deadline, process.stderr.read()
            time.sleep(0.005)
        return time.time()

    # Somewhere between the second checkpoint and the third (or the end): the time between the first two says
    # how fast this machine trains, so the stop lands before the end however fast or loaded it is.
    first, second = wait_for_checkpoint(CHECKPOINT_FREQ), wait_for_checkpoint(2 * CHECKPOINT_FREQ)
    time.sleep(random.Random(stop).uniform(0.0, 0.5) * (second - first))
    process.send_signal(stop)
    process.wait(timeout=60)
    assert not (tmp_path / run_dir / "done.json").is_file(), "the run finished before it was stopped"
    resumed = subprocess.run(command(env, tmp_path), capture_output=True, text=True, env=env_vars, timeout=180)
    assert resumed.returncode == 0, resumed.stderr
    assert "continuing from" in resumed.stderr and f"of {budget(env)['timesteps']:,} steps" in resumed.stderr
    assert_same(spec_for(env, tmp_path, checkpoint_freq=CHECKPOINT_FREQ), reference)


class StopAfter:
    """A progress report that interrupts the run (as Ctrl-C would) once it has trained ``steps`` env steps."""

    def __init__(self, steps: int) -> None:
        self.steps, self.done = steps, 0

    def __call__(self, increment: int, latest: float | None = None, continued: bool = False) -> None:
        self.done += increment
        if self.done >= self.steps:
            raise KeyboardInterrupt


def interrupted(env: str, output: pathlib.Path, steps: int):
    spec = spec_for(env, output, checkpoint_freq=CHECKPOINT_FREQ)
    with pytest.raises(KeyboardInterrupt):
        run_one(spec, report=StopAfter(steps))
    return spec


def test_checkpointing_changes_no_result(straight, tmp_path):
    env, reference = straight
    spec = spec_for(env, tmp_path, checkpoint_freq=CHECKPOINT_FREQ)
    run_one(spec)
    assert_same(spec, reference)


def test_a_corrupt_checkpoint_falls_back_to_the_previous_one(straight, tmp_path, capsys):
    env, reference = straight
    spec = interrupted(env, tmp_path, steps=budget(env)["timesteps"] * 3 // 4)
    assert (spec.path / "checkpoint.prev" / "state.json").is_file()
    model_file = spec.path / "checkpoint" / "model.zip"
    model_file.write_bytes(model_file.read_bytes()[:-100])  # truncated, as a full disk would leave it
    run_one(spec)
    err = capsys.readouterr().err
    assert "checkpoint/ cannot be used: its model.zip is missing or corrupt" in err
    assert "continuing from" in err and "(checkpoint.prev/)" in err
    assert_same(spec, reference)


def test_partial_and_other_format_checkpoints_are_passed_over_and_the_run_starts_again(straight, tmp_path, capsys):
    env, reference = straight
    spec = interrupted(env, tmp_path, steps=budget(env)["timesteps"] * 3 // 4)
    (spec.path / "checkpoint" / "state.json").unlink()  # stopped while writing it
    state_file = spec.path / "checkpoint.prev" / "state.json"
    state = json.loads(state_file.read_text())
    unknown = max(CHECKPOINT_FORMAT, PORTABLE_FORMAT) + 1
    state_file.write_text(json.dumps({**state, "format": unknown, "sb3_adama": "9.9"}))
    # A portable checkpoint's number on a checkpoint that is not one is passed over too.
    (spec.path / "checkpoint.portable").mkdir()
    (spec.path / "checkpoint.portable" / "state.json").write_text(json.dumps({**state, "format": PORTABLE_FORMAT}))
    run_one(spec)
    err = capsys.readouterr().err
    assert "checkpoint/ cannot be used: it is incomplete" in err
    assert f"checkpoint.prev/ cannot be used: it has checkpoint format {unknown}" in err
    assert f"checkpoint.portable/ cannot be used: its state.json does not describe a format {PORTABLE_FORMAT}" in err
    assert "starting again from scratch" in err
    assert_same(spec, reference)


def test_a_checkpoint_of_other_settings_is_not_used_and_finished_runs_are_untouched(tmp_path, capsys):
    finished = spec_for("gt", tmp_path / "a", checkpoint_freq=CHECKPOINT_FREQ)
    run_one(finished)
    done_before = (finished.path / "done.json").stat().st_mtime_ns
    spec = interrupted("gt", tmp_path / "b", steps=1800)
    smaller_batches = {**HYPERPARAMS, "batch_size": 32}
    other = spec_for("gt", tmp_path / "b", checkpoint_freq=CHECKPOINT_FREQ, hyperparams=smaller_batches)
    assert other.path == spec.path
    # Called with other settings, the run is refused and its checkpoints kept (they were thrown away).
    with pytest.raises(ValueError, match=r"begun with other settings \(model_kwargs\).*its checkpoints are kept"):
        run_one(other)
    assert json.loads((spec.path / "config.json").read_text())["settings"] == spec.settings()
    assert json.loads((spec.path / "checkpoint" / "state.json").read_text())["settings"] == spec.settings()
    # A checkpoint of other settings than its run's own config.json says is passed over, never used.
    config = json.loads((spec.path / "config.json").read_text())
    (spec.path / "config.json").write_text(json.dumps({**config, "settings": other.settings()}))
    run_one(other)
    err = capsys.readouterr().err
    assert "cannot be used: it was written with other settings (model_kwargs)" in err
    assert "starting again from scratch" in err
    assert json.loads((other.path / "config.json").read_text())["settings"] == other.settings()
    assert (finished.path / "done.json").stat().st_mtime_ns == done_before
    assert run_one(finished)["final_mean_return"] == json.loads((finished.path / "done.json").read_text())[
        "final_mean_return"
    ]


def test_a_run_continued_after_its_config_was_cut_short_gets_it_back(straight, tmp_path, capsys):
    # Without it, the finished run could no longer be told from one of other settings (nor drawn by plot).
    env, reference = straight
    spec = interrupted(env, tmp_path, steps=budget(env)["timesteps"] * 3 // 4)
    (spec.path / "config.json").write_text('{"settings": {"al')
    run_one(spec)
    assert "continuing from" in capsys.readouterr().err
    assert_same(spec, reference)
    assert json.loads((spec.path / "config.json").read_text())["settings"] == spec.settings()


def test_a_checkpoint_recorded_before_the_floor_became_the_default_continues(straight, tmp_path, capsys):
    # The study's checkpointed runs of method adama_adam were recorded without an actor_floor (its default was 0):
    # they continue, bit for bit, where reading the missing floor as the new default would start them again.
    env, reference = straight
    spec = interrupted(env, tmp_path, steps=budget(env)["timesteps"] * 3 // 4)
    for name in ("config.json", "checkpoint/state.json", "checkpoint.prev/state.json"):
        record = json.loads((spec.path / name).read_text())
        (spec.path / name).write_text(json.dumps({**record, "settings": without_actor_floor(record["settings"])}))
    run_one(spec)
    err = capsys.readouterr().err
    assert "continuing from" in err and "cannot be used" not in err
    assert_same(spec, reference)


def test_checkpoints_keep_at_most_two_and_only_the_filled_buffer(tmp_path):
    spec = interrupted("gt", tmp_path, steps=2000)
    names = sorted(path.name for path in spec.path.iterdir() if path.name.startswith("checkpoint"))
    assert names == ["checkpoint", "checkpoint.prev"]
    state = json.loads((spec.path / "checkpoint" / "state.json").read_text())
    with np.load(spec.path / "checkpoint" / "buffer.npz") as buffer:
        # Transitions stored so far (4 copies per step), not the buffer's capacity of 20,000.
        assert len(buffer["observations"]) == state["num_timesteps"] // 4 < 20_000
    progress = json.loads((spec.path / "progress.json").read_text())
    assert progress["budget"] == 2400 and progress["steps_per_second"] > 0 and progress["eta_seconds"] is not None


def test_a_continued_run_says_where_it_starts_until_it_has_a_rate(tmp_path):
    spec = interrupted("gt", tmp_path, steps=1800)
    def progress():
        return json.loads((spec.path / "progress.json").read_text())
    resumed_at = checkpoint_steps(spec.path / "checkpoint" / "state.json")
    assert progress()["timesteps"] == 1800 > resumed_at  # its evaluation after the checkpoint it continues from
    seen, reports = [], []
    def report(increment, latest, continued=False):
        seen.append(progress())
        reports.append((increment, latest, continued))
    run_one(spec, report=report)
    assert seen[0]["timesteps"] == resumed_at  # not the steps the interrupted process made after its checkpoint
    assert seen[0]["steps_per_second"] is None and seen[0]["eta_seconds"] is None
    assert seen[0]["latest_eval_return"] is not None
    # The progress bar is handed the steps trained before the checkpoint first, as done but not part of its rate.
    assert reports[0] == (resumed_at, seen[0]["latest_eval_return"], True)
    assert not any(continued for _, _, continued in reports[1:])
    assert sum(increment for increment, _, _ in reports) == 2400
    assert progress()["timesteps"] == 2400 and progress()["steps_per_second"] > 0 and progress()["eta_seconds"] == 0


def test_a_run_another_process_is_training_is_left_to_it(tmp_path, capsys):
    from sb3_adama.experiments.runner import RunBusyError, _training_lock, run_experiments

    spec = spec_for("gt", tmp_path, checkpoint_freq=0, timesteps=600)
    with _training_lock(spec) as holder:  # as another command on the same folder would hold it
        assert holder is None
        with pytest.raises(RunBusyError, match=rf"being trained by another process \(pid {os.getpid()}\)"):
            run_one(spec)
        assert not spec.path.exists()  # nothing of the other process's run was touched
        assert run_experiments([spec], tmp_path, workers=1, progress_bar=False) == []  # not a failure
        assert "left to it" in capsys.readouterr().err
    summary = run_one(spec)  # once the lock is free, the run trains
    assert spec.is_done() and summary["timesteps"] == 600
    assert (spec.path.parent / f".{spec.path.name}.lock").is_file()  # beside the run's folder, not in it


def test_a_command_beside_another_training_says_to_cap_its_threads(tmp_path, capsys, monkeypatch):
    """Two one-worker commands on one output and two cores: the one that meets the other's run says to cap threads."""
    from sb3_adama.experiments import runner

    spec = spec_for("gt", tmp_path, checkpoint_freq=0, timesteps=600)
    monkeypatch.setattr(runner, "available_cores", lambda: 2)
    for omp, warned in ((None, True), ("1", False), ("", True)):
        if omp is None:
            monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
        else:
            monkeypatch.setenv("OMP_NUM_THREADS", omp)
        with runner._training_lock(spec):  # the other command's run
            assert runner.run_experiments([spec], tmp_path, workers=1, progress_bar=False) == []
        err = capsys.readouterr().err
        assert "left to it" in err
        assert ("Start each with OMP_NUM_THREADS" in err) == warned, (omp, err)
    assert not spec.path.exists()


def test_a_run_waited_for_is_taken_from_the_process_that_trained_it(tmp_path, capsys):
    """What a grid's re-queued trial does (``wait=True``) while the trial's first worker still trains the run."""
    import threading

    from sb3_adama.experiments.runner import _train, _training_lock

    spec = spec_for("gt", tmp_path, checkpoint_freq=0, timesteps=600)
    result: dict = {}
    with _training_lock(spec) as holder:  # the first worker
        assert holder is None
        waiter = threading.Thread(target=lambda: result.update(summary=run_one(spec, wait=True)))
        waiter.start()
        waiter.join(timeout=1.0)
        assert waiter.is_alive() and not spec.path.exists()  # it waits, touching nothing
        trained = _train(spec, None)
    waiter.join(timeout=60)
    assert not waiter.is_alive() and result["summary"] == trained  # the first worker's run, not trained again
    assert f"waiting for process {os.getpid()}, which is training it" in capsys.readouterr().err


@pytest.fixture(scope="module")
def straight_spread(tmp_path_factory):
    env = installed_simple_spread()
    spec = spec_for(env, tmp_path_factory.mktemp("straight_spread"), checkpoint_freq=0)
    run_one(spec)
    return env, spec


def test_a_portable_checkpoint_continues_the_run_bit_for_bit_without_its_buffer(straight_spread, tmp_path, capsys):
    """
    `experiments portable` keeps the model, the env's state and the buffer's actions: the run folder without
    checkpoint/ and checkpoint.prev/ (as a repository keeps it) continues from it, its buffer rebuilt by replaying
    the actions, to the same evaluations and final parameters as the run straight through.
    """
    import shutil

    from sb3_adama.experiments.__main__ import main

    env, reference = straight_spread
    spec = interrupted(env, tmp_path / "runs", steps=900)  # checkpoints at 400 and 800 env steps
    assert main(["portable", str(tmp_path / "runs")]) == 0
    assert "still training" not in capsys.readouterr().err
    # A run that a process trains meanwhile (it holds the run's lock): its last checkpoint is made portable, and
    # `portable` says that the run goes on past it.
    import fcntl

    with open(spec.path.parent / f".{spec.path.name}.lock", "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        lock.truncate(0)
        lock.write("4242")
        lock.flush()
        assert main(["portable", str(tmp_path / "runs")]) == 0
        fcntl.flock(lock, fcntl.LOCK_UN)
    assert "process 4242 is still training it: this is its checkpoint at 800 steps" in capsys.readouterr().err
    portable = spec.path / "checkpoint.portable"
    assert sorted(path.name for path in portable.iterdir()) == ["actions.npz", "env.pkl", "model.zip", "state.json"]
    assert json.loads((portable / "state.json").read_text())["num_timesteps"] == 800
    # The actions are a small part of the buffer (here 5 of the 2 x 18 + 5 + 2 values a transition holds).
    assert (portable / "actions.npz").stat().st_size * 4 < (spec.path / "checkpoint" / "buffer.npz").stat().st_size
    for name in ("checkpoint", "checkpoint.prev"):
        shutil.rmtree(spec.path / name)
    capsys.readouterr()
    run_one(spec)
    err = capsys.readouterr().err
    assert "continuing from 800" in err and "differ" not in err
    assert_same(spec, reference)
    assert not portable.exists()


def test_a_replay_that_differs_from_the_recording_is_reported_and_the_run_goes_on(straight_spread, tmp_path, capsys):
    from sb3_adama.experiments.checkpoints import write_portable

    env, _ = straight_spread
    spec = interrupted(env, tmp_path, steps=500)
    write_portable(spec.path)
    for name in ("checkpoint", "checkpoint.prev"):
        if (spec.path / name).exists():
            import shutil

            shutil.rmtree(spec.path / name)
    state_file = spec.path / "checkpoint.portable" / "state.json"
    state = json.loads(state_file.read_text())
    state["buffer"]["arrays"]["rewards"] = "0" * 64  # as another machine's rounding would leave the rewards
    state_file.write_text(json.dumps(state))
    capsys.readouterr()
    summary = run_one(spec)
    err = capsys.readouterr().err
    assert "the replayed transitions differ from the recorded ones (rewards)" in err
    assert summary["timesteps"] == budget(env)["timesteps"]


def test_checkpoints_that_cannot_be_made_portable_are_named_and_left_alone(tmp_path, capsys):
    from sb3_adama.experiments.__main__ import main

    spec = interrupted("gt", tmp_path, steps=900)  # the package's MPE env: pickled whole, not replayable
    assert main(["portable", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "left as it is" in err and "not replayable" in err and "0 checkpoint(s) made portable, 1 left" in err
    assert "copy its run folder with checkpoint/ in it" in err  # what to do instead
    assert not (spec.path / "checkpoint.portable").exists() and (spec.path / "checkpoint").exists()
    with pytest.raises(SystemExit):
        main(["portable", str(tmp_path / "no such folder")])
    # A folder one off (no run with a checkpoint under it) is said, not only counted as nothing done.
    (tmp_path / "elsewhere").mkdir()
    assert main(["portable", str(tmp_path / "elsewhere")]) == 0
    assert "no unfinished run with a checkpoint under" in capsys.readouterr().err


def test_a_checkpoint_replaced_while_it_is_made_portable_is_refused(tmp_path, monkeypatch):
    # A training process may write its next checkpoint while `portable` reads the last one: the copy must be of one
    # checkpoint, so files that are not the ones its state.json describes are refused (and no stale copy is left).
    from sb3_adama.experiments import checkpoints

    spec = interrupted(installed_simple_spread(), tmp_path, steps=900)  # checkpoint/ at 800, checkpoint.prev/ at 400
    previous = checkpoints.check_checkpoint(spec.path / "checkpoint.prev", check_settings=False)
    checkpoints.write_portable(spec.path)
    monkeypatch.setattr(
        checkpoints, "check_checkpoint", lambda path, **kwargs: checkpoints.Checkpoint(path, previous.state)
    )
    with pytest.raises(ValueError, match="changed while it was read"):
        checkpoints.write_portable(spec.path)
    assert not (spec.path / "checkpoint.portable").exists() and not (spec.path / "checkpoint.portable.tmp").exists()
