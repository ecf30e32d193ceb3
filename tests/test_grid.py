"""The Fixed-lr grid search on Optuna: the grid, workers sharing one storage, a killed worker, writing the best pair."""

import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import optuna
import pytest
import yaml

from sb3_adama.common.lr_controllers import make_lr_controller
from sb3_adama.experiments.__main__ import main
from sb3_adama.experiments.config import write_fixed_rates
from sb3_adama.experiments.grid import PAPER_GRID, make_storage, parse_grid, record_first_heartbeat

ROOT = pathlib.Path(__file__).resolve().parents[1]
GT = "sb3_adama/GoingTogether-v0"
STUDY = "maddpg-sb3_adama-GoingTogether-v0-fixed-grid"
CL = "sb3_adama/Clustering-v0"


def test_the_default_grid_is_the_papers(tmp_path):
    assert parse_grid("0.001:0.01:0.001") == list(PAPER_GRID) == [round(0.001 * k, 3) for k in range(1, 11)]
    assert parse_grid("0.005,0.002,0.005") == [0.002, 0.005]
    for bad in ("0.01:0.001:0.001", "a,b", "0,0.1", "0.001:0.01"):
        with pytest.raises(ValueError, match="grid"):
            parse_grid(bad)
    with pytest.raises(ValueError, match="storage URL"):
        make_storage("runs/grid.db")
    assert isinstance(make_storage(str(tmp_path / "journal" / "study.log")), optuna.storages.JournalStorage)


def grid_command(output, *extra):
    return [
        sys.executable, "-m", "sb3_adama.experiments", "grid", "--env", "gt", "--critic-lrs", "0.004,0.008",
        "--actor-lr-norms", "0.002,0.004", "--timesteps", "1500", "--eval-freq", "750", "--eval-episodes", "4",
        "--output", str(output), "--hyperparams", "batch_size=32", "learning_starts=100", "buffer_size=5000",
        "--heartbeat-interval", "1", "--grace-period", "6", "--no-progress-bar", *extra,
    ]  # fmt: skip
    # A grace of a few heartbeats: on a loaded machine (2 cores, the suite's workers, the grid's) a living worker's
    # heartbeat can come 2 s late, and the tests that count failed trials would find one more than the killed one.


def two_workers_survive_killing_one(tmp_path: pathlib.Path, storage: str) -> optuna.Study:
    """Two grid workers as separate processes on one storage, the first killed (SIGKILL) in its second trial."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    tmp_path.mkdir(parents=True, exist_ok=True)
    logs = [open(tmp_path / f"worker_{k}.log", "w") for k in range(2)]
    extra = ["--storage", storage]
    doomed, survivor = (
        subprocess.Popen(grid_command(tmp_path, *extra), stdout=log, stderr=subprocess.STDOUT, env=env) for log in logs
    )
    try:
        # Kill the first worker in the middle of its second trial: its first trial is finished by then.
        deadline = time.time() + 120
        while (tmp_path / "worker_0.log").read_text().count("started") < 2:
            assert doomed.poll() is None and time.time() < deadline, (tmp_path / "worker_0.log").read_text()
            time.sleep(0.05)
        doomed.kill()
        doomed.wait()
        # A generous limit: on a loaded machine (other trainings beside the suite) four short trials can take minutes.
        assert survivor.wait(timeout=600) == 0, (tmp_path / "worker_1.log").read_text()
    finally:
        # A failed assertion must not leave a worker training after the test.
        for process in (doomed, survivor):
            if process.poll() is None:
                process.kill()
                process.wait()
        for log in logs:
            log.close()

    killed_log = (tmp_path / "worker_0.log").read_text()
    assert killed_log.count("finished") == 1 and killed_log.count("started") == 2
    study = optuna.load_study(study_name=STUDY, storage=make_storage(storage))
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    pairs = [(t.params["critic_lr"], t.params["actor_lr_norm"]) for t in complete]
    # Every pair has exactly one finished trial.
    assert sorted(pairs) == [(0.004, 0.002), (0.004, 0.004), (0.008, 0.002), (0.008, 0.004)]
    # The killed worker's trial went stale, was failed and trained again by the survivor; nothing else failed.
    failed = [t for t in study.trials if t.state == optuna.trial.TrialState.FAIL]
    assert len(failed) == 1 and len(complete) == 4
    retried = [t for t in complete if t.system_attrs.get("failed_trial") == failed[0].number]
    assert len(retried) == 1 and retried[0].params == failed[0].params
    assert (tmp_path / STUDY / "trials.csv").is_file()
    return study


def test_a_trial_has_a_heartbeat_before_any_work_so_that_a_worker_killed_at_once_leaves_it_stale(tmp_path):
    # The storage a study hands its trials is Optuna's cache around the RDB storage (no heartbeat_interval
    # attribute there): the first heartbeat must reach the database through it all the same.
    storage = make_storage(f"sqlite:///{tmp_path / 'optuna.db'}", heartbeat_interval=1, grace_period=1)
    study = optuna.create_study(study_name="s", storage=storage)
    trial = study.ask()
    assert record_first_heartbeat(trial)
    time.sleep(2.5)
    stale = study._storage._backend._get_stale_trial_ids(study._study_id)
    assert stale == [trial._trial_id]  # without a heartbeat, Optuna would never find it stale
    # A storage without heartbeats (a journal file) records none, and says so.
    journal = optuna.create_study(storage=make_storage(str(tmp_path / "study.log")))
    assert not record_first_heartbeat(journal.ask())


def test_two_workers_on_one_sqlite_storage_survive_killing_one(tmp_path):
    two_workers_survive_killing_one(tmp_path, f"sqlite:///{tmp_path / 'optuna.db'}")


def _as_server_user(command: list[str]) -> list[str]:
    """PostgreSQL's server refuses to run as root: as root, run it as the ``postgres`` (or ``nobody``) user."""
    if os.geteuid() != 0:
        return command
    import pwd

    user = next(name for name in ("postgres", "nobody") if _has_user(pwd, name))
    return ["runuser", "-u", user, "--", *command]


def _has_user(pwd, name: str) -> bool:
    try:
        pwd.getpwnam(name)
    except KeyError:
        return False
    return True


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def postgres_url():
    """A throwaway PostgreSQL server in a temporary folder, and the URL of an empty database on it."""
    binaries = [shutil.which(name) for name in ("initdb", "pg_ctl", "postgres")]
    if not all(binaries):
        pytest.skip("no PostgreSQL server binaries (initdb, pg_ctl, postgres) on PATH")
    pytest.importorskip("psycopg", reason="the postgres extra's driver (psycopg) is not installed")
    # Not under pytest's temporary folder, which only root may enter: the server may run as another user.
    root = pathlib.Path(tempfile.mkdtemp(prefix="sb3-adama-postgres-"))
    data, sockets = root / "data", root / "sockets"
    sockets.mkdir()
    if os.geteuid() == 0:
        import pwd

        user = next(name for name in ("postgres", "nobody") if _has_user(pwd, name))
        entry = pwd.getpwnam(user)
        for path in (root, sockets):
            os.chown(path, entry.pw_uid, entry.pw_gid)
    port = _free_port()
    subprocess.run(
        _as_server_user(["initdb", "-D", str(data), "-U", "grid", "-A", "trust", "--no-sync", "-E", "UTF8"]),
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    options = f"-p {port} -k {sockets} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=50"
    subprocess.run(
        _as_server_user(["pg_ctl", "-D", str(data), "-o", options, "-l", str(root / "server.log"), "-w", "start"]),
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    try:
        import psycopg

        with psycopg.connect(f"host=127.0.0.1 port={port} user=grid dbname=postgres", autocommit=True) as connection:
            connection.execute("CREATE DATABASE grid")
        yield f"postgresql://grid@127.0.0.1:{port}/grid"
    finally:
        stop = ["pg_ctl", "-D", str(data), "-m", "immediate", "-w", "stop"]
        subprocess.run(_as_server_user(stop), capture_output=True, timeout=60)
        shutil.rmtree(root, ignore_errors=True)


def test_two_workers_on_a_postgresql_server_survive_killing_one_and_agree_with_one_worker(postgres_url, tmp_path):
    study = two_workers_survive_killing_one(tmp_path / "shared", postgres_url)
    # The same grid by one worker alone (its own SQLite file): the same best pair.
    alone = tmp_path / "alone"
    code = subprocess.run(grid_command(alone), capture_output=True, text=True, timeout=240)
    assert code.returncode == 0, code.stderr[-2000:]
    single = optuna.load_study(study_name=STUDY, storage=f"sqlite:///{alone / 'optuna.db'}")
    assert study.best_trial.params == single.best_trial.params
    assert study.best_value == single.best_value


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGKILL])
def test_stopping_the_command_stops_its_workers(tmp_path, stop):
    import psutil

    process = subprocess.Popen(
        grid_command(tmp_path, "--timesteps", "1000000", "--workers", "2"), stdout=subprocess.PIPE, text=True
    )
    lines = []
    while not any("started" in line for line in lines):  # until a worker is training
        lines.append(process.stdout.readline())
        assert lines[-1] or process.poll() is None, "".join(lines)
    workers = psutil.Process(process.pid).children()
    assert len(workers) >= 2
    process.send_signal(stop)
    returncode = process.wait(timeout=60)
    _, alive = psutil.wait_procs(workers, timeout=15)
    assert not alive, f"{len(alive)} worker(s) still running after the command was stopped"
    assert returncode == (130 if stop == signal.SIGTERM else -signal.SIGKILL)


def test_rerunning_resumes_and_writes_the_best_pair_into_a_config(tmp_path, capsys):
    config = tmp_path / "maddpg.yml"
    shutil.copy(ROOT / "zoo_configs" / "maddpg.yml", config)
    command = grid_command(tmp_path, "--timesteps", "300", "--eval-freq", "300")[3:]
    assert main([*command, "--n-trials", "1"]) == 1
    assert "1 of 4 pairs finished" in capsys.readouterr().out
    assert main([*command, "--write-config", str(config)]) == 0
    assert capsys.readouterr().out.count("started") == 3  # the finished pair was not trained again
    study = optuna.load_study(study_name=STUDY, storage=f"sqlite:///{tmp_path / 'optuna.db'}")
    best = study.best_trial.params
    entries = yaml.safe_load(config.read_text())
    fixed = make_lr_controller("fixed", entries[GT]["lr_controller_kwargs"], 1.0)
    assert (fixed.critic_lr, fixed.fixed_actor_lr_norm) == (best["critic_lr"], best["actor_lr_norm"])
    # adaptive_direction merges fixed's rates; the other entries and the comments are untouched.
    assert entries[GT]["lr_controller_kwargs"]["adaptive_direction"]["critic_lr"] == best["critic_lr"]
    original = yaml.safe_load((ROOT / "zoo_configs" / "maddpg.yml").read_text())
    assert {k: v for k, v in entries.items() if k != GT} == {k: v for k, v in original.items() if k != GT}
    assert "# Table 1 (MPE), going together (GT)" in config.read_text() and f"grid search {STUDY}" in config.read_text()
    # The same command with other settings is refused: the study is another grid search.
    with pytest.raises(SystemExit):
        main(grid_command(tmp_path, "--timesteps", "500")[3:])
    assert "other settings (eval_freq, timesteps)" in capsys.readouterr().err


def test_write_fixed_rates_needs_the_one_line_mapping(tmp_path):
    config = tmp_path / "c.yml"
    config.write_text(f"{GT}:\n  n_timesteps: 10\n  lr_controller: fixed\n  lr_controller_kwargs: {{critic_lr: 0.1}}\n")
    with pytest.raises(ValueError, match="one-line `fixed:"):
        write_fixed_rates(config, GT, 0.001, 0.002, "note")
    with pytest.raises(ValueError, match="no entry"):
        write_fixed_rates(config, "sb3_adama/Clustering-v0", 0.001, 0.002, "note")


def test_the_pair_of_an_alias_entry_is_written_into_lines_of_its_own(tmp_path):
    config = tmp_path / "c.yml"
    config.write_text(
        f"{GT}: &gt\n  n_timesteps: 10\n  lr_controller: adama\n  lr_controller_kwargs:\n"
        "    adama: {l: 0.01, m: auto}\n    fixed: &gt-fixed {critic_lr: 0.01, actor_lr_norm: 0.02}\n"
        "    adaptive_direction: {<<: *gt-fixed, alpha: 0.99}\n"
        f"# the same task under another name\n'{CL}': *gt  # an alias\n"
    )
    write_fixed_rates(config, CL, 0.003, 0.001, "note")
    entries = yaml.safe_load(config.read_text())
    assert entries[CL]["lr_controller_kwargs"] == {
        "adama": {"l": 0.01, "m": "auto"},
        "fixed": {"critic_lr": 0.003, "actor_lr_norm": 0.001},
        "adaptive_direction": {"critic_lr": 0.003, "actor_lr_norm": 0.001, "alpha": 0.99},
    }
    assert entries[CL]["n_timesteps"] == 10
    assert f"'{CL}':  # an alias\n" in config.read_text()  # the key as written, and its comment, are kept
    # The aliased entry keeps its rates; writing again changes the alias's own line only.
    assert entries[GT]["lr_controller_kwargs"]["fixed"] == {"critic_lr": 0.01, "actor_lr_norm": 0.02}
    write_fixed_rates(config, CL, 0.03, 0.01, "again")
    entries = yaml.safe_load(config.read_text())
    assert entries[CL]["lr_controller_kwargs"]["adaptive_direction"]["critic_lr"] == 0.03
    assert entries[GT]["lr_controller_kwargs"]["fixed"] == {"critic_lr": 0.01, "actor_lr_norm": 0.02}


def test_a_config_the_pair_cannot_be_written_into_is_refused_before_any_training(tmp_path, capsys):
    config = tmp_path / "c.yml"
    config.write_text(f"{GT}:\n  n_timesteps: 10\n  lr_controller: fixed\n  lr_controller_kwargs: {{critic_lr: 0.1}}\n")
    with pytest.raises(SystemExit) as exit_info:
        main([*grid_command(tmp_path, "--timesteps", "300")[3:], "--write-config", str(config)])
    captured = capsys.readouterr()
    assert exit_info.value.code == 2 and "one-line `fixed:" in captured.err
    assert not (tmp_path / "optuna.db").exists() and "started" not in captured.out


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--storage", "foo://bar"], "--storage 'foo://bar' is not a storage Optuna can open"),
        (["--write-config", "missing.yml"], "--write-config 'missing.yml' is not a file: give the rl-zoo config"),
        (["--device", "cuda9"], "--device 'cuda9' is not a torch device"),
    ],
)
def test_a_bad_grid_option_is_one_line(extra, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as refused:
        main([*grid_command(tmp_path, "--timesteps", "300")[3:], *extra])
    err = capsys.readouterr().err
    assert refused.value.code == 2 and message in err and "Traceback" not in err


def test_ctrl_c_stops_the_grid_in_one_line_without_a_traceback(tmp_path):
    command = grid_command(tmp_path, "--timesteps", "20000", "--eval-freq", "5000")
    # Ctrl-C in a terminal: SIGINT at its default, whatever the suite inherited (a shell's background job, e.g.
    # `nohup bash .ci/run &`, ignores SIGINT, and Python keeps an ignored SIGINT ignored: the grid then runs on).
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        # Inside the training loop: once the run has written its first evaluation. (Not a fixed sleep after "started":
        # a SIGINT that lands in torch's lazy import of torch._dynamo, as the first optimizer is built, is caught as
        # everywhere else, but CPython then ends the process by SIGINT, returncode -2, which a shell shows as 130.)
        deadline = time.monotonic() + 120
        while not any(tmp_path.rglob("progress.json")):
            assert process.poll() is None and time.monotonic() < deadline, (
                process.stderr.read() if process.poll() is not None else "no evaluation within 120 s"
            )
            time.sleep(0.1)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=120)
    finally:
        process.kill()
        process.wait()
    assert process.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err and "failed with value" not in err, err
    assert "Interrupted. Run the same command again to resume" in err


def test_a_worker_of_the_command_killed_mid_trial_is_replaced_and_the_grid_finishes(tmp_path):
    import psutil

    process = subprocess.Popen(
        grid_command(tmp_path, "--workers", "2"), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        lines = []
        while sum("started" in line for line in lines) < 2:  # both workers are training a trial
            lines.append(process.stdout.readline())
            assert lines[-1] or process.poll() is None, "".join(lines) + process.stderr.read()
        workers = [c for c in psutil.Process(process.pid).children() if "spawn_main" in " ".join(c.cmdline())]
        workers[0].kill()  # as the kernel's out-of-memory killer would
        out, err = process.communicate(timeout=600)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, err
    assert "a grid worker died" in err and "starting 2 new workers" in err
    study = optuna.load_study(study_name=STUDY, storage=make_storage(f"sqlite:///{tmp_path / 'optuna.db'}"))
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    # Every pair finished. Two new workers racing for the last re-queued pair may both report it (the second waits
    # for the first's run and reads it, as `run_one(wait=True)` does): a pair may have two finished trials.
    assert {(t.params["critic_lr"], t.params["actor_lr_norm"]) for t in complete} == {
        (0.004, 0.002), (0.004, 0.004), (0.008, 0.002), (0.008, 0.004)
    }  # fmt: skip


def test_two_workers_never_take_the_same_queued_trial_from_a_sqlite_storage(tmp_path):
    # Python's sqlite3 begins a transaction at its first write, not its first read: a worker that read a re-queued
    # trial as WAITING, and then marked it RUNNING, let a second worker read it as WAITING in between, and both
    # trained the same pair (the second to finish: "Cannot tell a COMPLETE trial."). Here the second worker asks
    # just before the first writes, as the two did in a loaded run.
    import threading

    from sqlalchemy import event

    url = f"sqlite:///{tmp_path / 'optuna.db'}"
    storage = make_storage(url)
    first = optuna.create_study(study_name=STUDY, storage=storage)
    for x in (0.0, 1.0):
        first.enqueue_trial({"x": x})
    second = optuna.load_study(study_name=STUDY, storage=make_storage(url))
    taken = {}
    asking = threading.Thread(target=lambda: taken.update(second=second.ask().number))

    def second_asks_now(_connection, _cursor, statement, *_):
        if statement.startswith("UPDATE trials SET state") and not asking.is_alive() and "second" not in taken:
            asking.start()
            asking.join(timeout=3)  # with the lock taken at the read, it waits for this worker's transaction

    event.listen(storage.engine, "before_cursor_execute", second_asks_now)
    taken["first"] = first.ask().number
    asking.join(timeout=120)
    assert sorted(taken.values()) == [0, 1]
    assert [t.state for t in first.get_trials()] == [optuna.trial.TrialState.RUNNING] * 2


def test_a_worker_whose_trial_another_completed_while_it_trained_goes_on_and_the_grid_finishes(
    tmp_path, monkeypatch, capsys
):
    # Seen once in a loaded test run after a worker was killed: a worker's tell found its trial COMPLETE ("Cannot
    # tell a COMPLETE trial."), and the worker failed the whole grid. Its runs are saved: it goes on.
    import sb3_adama.experiments.grid as grid

    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    calls = []

    def run_one(spec, wait=False):
        summary = real_run_one(spec, wait=wait)
        calls.append(spec.directory)
        if len(calls) == 2:
            other = optuna.load_study(study_name=STUDY, storage=storage)
            (running,) = other.get_trials(states=(optuna.trial.TrialState.RUNNING,))
            other.tell(running.number, summary["final_mean_return"])
        return summary

    real_run_one = grid.run_one
    monkeypatch.setattr(grid, "run_one", run_one)
    assert main(grid_command(tmp_path, "--timesteps", "300", "--eval-freq", "300")[3:]) == 0
    assert "was finished by another worker while this one trained it" in capsys.readouterr().err
    study = optuna.load_study(study_name=STUDY, storage=storage)
    assert [t.state for t in study.trials].count(optuna.trial.TrialState.COMPLETE) == 4 and len(calls) == 4


def test_a_worker_whose_trial_was_failed_as_stale_while_it_trained_goes_on_and_the_grid_finishes(
    tmp_path, monkeypatch, capsys
):
    # On a stalled machine a worker's heartbeats come late: another worker fails its trial as stale and re-queues the
    # pair while this one still trains it. Reporting that trial must not crash the worker: the re-queued trial takes
    # the saved runs, and the grid finishes with every pair trained once.
    import sb3_adama.experiments.grid as grid

    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    trained = []

    def run_one(spec, wait=False):
        done_before = spec.is_done()
        summary = real_run_one(spec, wait=wait)
        trained.append((spec.directory, done_before))
        if len(trained) == 2:  # the second trial, failed under its worker as RetryHeartbeatStaleTrialCallback does
            other = optuna.load_study(study_name=STUDY, storage=storage)
            (running,) = other.get_trials(states=(optuna.trial.TrialState.RUNNING,))
            other.tell(running.number, state=optuna.trial.TrialState.FAIL)
            other.enqueue_trial(running.params)
        return summary

    real_run_one = grid.run_one
    monkeypatch.setattr(grid, "run_one", run_one)
    assert main(grid_command(tmp_path, "--timesteps", "300", "--eval-freq", "300")[3:]) == 0
    assert "failed as stale while this worker trained it" in capsys.readouterr().err
    study = optuna.load_study(study_name=STUDY, storage=storage)
    states = [t.state for t in study.trials]
    assert states.count(optuna.trial.TrialState.FAIL) == 1 and states.count(optuna.trial.TrialState.COMPLETE) == 4
    # Five calls for four runs: the re-queued trial found the second run saved and did not train it again.
    assert len(trained) == 5 and len({directory for directory, _ in trained}) == 4
    assert [done for _, done in trained].count(True) == 1 and trained[2] == (trained[1][0], True)
