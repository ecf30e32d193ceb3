"""``python -m sb3_adama.experiments {run,grid,table,methods} --help``: the paper's comparisons and its grid search."""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
from typing import Any

from sb3_adama.common.utils import check_device, parse_key_values
from sb3_adama.experiments.config import ALGORITHMS, default_config, is_mpe, resolve_env_id
from sb3_adama.experiments.methods import FIGURE_3, FIGURE_9, METHODS, parse_methods
from sb3_adama.experiments.spec import DEFAULT_CHECKPOINT_FREQ, finished_without_summary, settings_differ

DESCRIPTION = """\
Rerun the comparisons of Jiang & Lu, "Adaptive Learning Rates for Multi-Agent Reinforcement Learning" (AAMAS 2023)
from the rl-zoo configs in zoo_configs/: `run` trains methods x seeds, `grid` is the Fixed-lr grid search on Optuna,
`table` prints the final returns of finished runs, `methods` lists the methods.
Figures: python -m sb3_adama.plot --help."""


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", choices=ALGORITHMS, default="maddpg", help="the algorithm (default: %(default)s)")
    parser.add_argument(
        "--conf-file",
        help="rl-zoo config whose entries give every setting (default: the repository's zoo_configs/ALGO.yml)",
    )
    parser.add_argument(
        "--timesteps", type=int, help="training budget of each run in env steps (default: the entry's n_timesteps)"
    )
    parser.add_argument(
        "--eval-freq", type=int, help="env steps between evaluations (default: a fiftieth of the budget)"
    )
    parser.add_argument(
        "--eval-episodes", type=int, default=10, help="episodes per deterministic evaluation (default: %(default)s)"
    )
    parser.add_argument("--n-envs", type=int, help="env copies stepped together (default: the entry's n_envs, else 1)")
    parser.add_argument(
        "--hyperparams",
        nargs="*",
        metavar="KEY=VALUE",
        help="constructor arguments replacing the entry's, Python literals (batch_size=256 "
        'policy_kwargs="dict(net_arch=[64, 64], activation_fn=nn.Tanh)")',
    )
    parser.add_argument(
        "--env-kwargs",
        nargs="*",
        metavar="KEY=VALUE",
        help="env arguments added to the entry's env_kwargs (replacing a key it has), Python literals, as rl-zoo's "
        "option: include_cfrc_ext_in_observation=False \"local_categories=[['qpos', 'qvel'], ['qpos']]\"",
    )
    parser.add_argument("--device", default="auto", help="torch device (default: %(default)s)")
    parser.add_argument(
        "--checkpoint-freq",
        type=int,
        default=DEFAULT_CHECKPOINT_FREQ,
        help="checkpoint each run every this many env steps, so that an interrupted run continues where it stopped "
        "(0: no checkpoints; default: %(default)s)",
    )
    parser.add_argument("--no-progress-bar", action="store_true", help="hide the progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_adama.experiments", description=DESCRIPTION)
    commands = parser.add_subparsers(dest="command", required=True, metavar="{run,grid,table,methods,portable}")

    run = commands.add_parser(
        "run",
        help="train methods x seeds in one or more envs, resumably",
        description="Train every method with every seed in every env, in parallel worker processes. Each run writes "
        "OUTPUT/ALGO/ENV/METHOD/seed_K/ (config.json, tb/, evaluations.csv, model.zip, done.json); OUTPUT/results.csv "
        "holds every evaluation of every finished run and OUTPUT/summary.csv one line per run. Rerunning the command "
        "skips finished runs and continues interrupted ones from their last checkpoint.",
    )
    run.add_argument(
        "--env",
        required=True,
        action="append",
        help="env id or MPE short name (gt, cn, pp, cl); repeat or comma-separate",
    )
    run.add_argument(
        "--methods",
        help=f"comma-separated methods (see `methods`; default: Figure 3's {','.join(FIGURE_3)} in MPE, Figure 9's "
        f"{','.join(FIGURE_9)} elsewhere)",
    )
    run.add_argument(
        "--seeds", type=int, default=5, help="number of seeds, FIRST_SEED, FIRST_SEED + 1, ... (default: %(default)s)"
    )
    run.add_argument("--first-seed", type=int, default=0, help="the first seed (default: %(default)s)")
    run.add_argument("--output", default="runs/experiments", help="output folder (default: %(default)s)")
    run.add_argument("--workers", type=int, help="runs trained at once, one process each (default: one per core)")
    run.add_argument(
        "--log-freq",
        type=int,
        default=1,
        help="log the learning rates every this many gradient steps (default: %(default)s)",
    )
    run.add_argument("--no-save-model", action="store_true", help="do not save each run's final model")
    run.add_argument(
        "--controller",
        nargs="*",
        metavar="KEY=VALUE",
        help="arguments of every method's learning-rate controller, replacing the entry's and the method's "
        "(l=0.003 for AdaMa's budget, critic_lr=0.001 actor_lr_norm=0.001 for fixed rates)",
    )
    run.add_argument(
        "--dry-run", action="store_true", help="list the runs and whether they are finished, train nothing"
    )
    _common(run)

    grid = commands.add_parser(
        "grid",
        help="the Fixed-lr grid search over l_c and ||l_a|| on Optuna's GridSampler",
        description="Grid search over the critic's rate l_c and the actors' ||l_a|| (the paper: each 0.001 to 0.01 in "
        "steps of 0.001, 100 pairs) for one env, on Optuna's GridSampler. Workers on this machine (--workers) and on "
        "others share the study through --storage; a worker killed mid-trial loses no finished trial, and its trial is "
        "trained again by another worker (heartbeat, RDB storages). Rerunning the command resumes the study. Trial "
        "runs go to OUTPUT/STUDY/, all trials to OUTPUT/STUDY/trials.csv.",
    )
    grid.add_argument("--env", required=True, help="env id or MPE short name (gt, cn, pp, cl)")
    grid.add_argument(
        "--method", default="fixed", help="the method whose l_c and ||l_a|| are searched (default: %(default)s)"
    )
    grid.add_argument(
        "--critic-lrs", default="0.001:0.01:0.001", help="l_c values, start:stop:step or a list (default: %(default)s)"
    )
    grid.add_argument(
        "--actor-lr-norms", default="0.001:0.01:0.001", help="||l_a|| values, likewise (default: %(default)s)"
    )
    grid.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="seeds per pair; the score is their mean final return (default: %(default)s)",
    )
    grid.add_argument("--output", default="runs/grid", help="output folder (default: %(default)s)")
    grid.add_argument(
        "--storage", help="Optuna storage URL or journal file *.log (default: sqlite:///OUTPUT/optuna.db)"
    )
    grid.add_argument("--study-name", help="the study's name (default: ALGO-ENV-METHOD-grid)")
    grid.add_argument("--workers", type=int, default=1, help="worker processes on this machine (default: %(default)s)")
    grid.add_argument("--n-trials", type=int, help="trials each worker runs at most (default: until the grid is done)")
    grid.add_argument(
        "--heartbeat-interval",
        type=int,
        default=30,
        help="seconds between heartbeats of a running trial (default: %(default)s)",
    )
    grid.add_argument(
        "--grace-period",
        type=int,
        help="seconds without heartbeat before a trial is stale (default: twice the interval)",
    )
    grid.add_argument(
        "--max-retry", type=int, default=3, help="times a stale trial is trained again (default: %(default)s)"
    )
    grid.add_argument(
        "--requeue-running",
        action="store_true",
        help="first fail and re-queue every running trial: for storages without heartbeat (journal files), "
        "when no other worker is alive",
    )
    grid.add_argument("--tensorboard", action="store_true", help="write tensorboard logs of the trial runs")
    grid.add_argument(
        "--write-config", metavar="YAML", help="once the grid is done, write the best pair into this config's entry"
    )
    _common(grid)

    table = commands.add_parser(
        "table",
        help="print the final returns of finished runs as a Markdown table",
        description="Print, from the summary.csv of one or more `run` outputs, the final mean return of every "
        "method in every env over its seeds, ± the standard error of that mean, the best of each env in bold; "
        "with --budget, each env's budget of one run and the wall time on this machine instead; with --until, the "
        "return of every run at that env step instead of its final one.",
    )
    table.add_argument("inputs", nargs="+", metavar="INPUT", help="`run` OUTPUT folders or their summary.csv files")
    table.add_argument("--env", action="append", help="only these envs, in this order (ids or MPE short names)")
    table.add_argument("--methods", help="only these comma-separated methods, in this order")
    table.add_argument(
        "--labels",
        help="comma-separated names, one per INPUT, which replace the method names of its runs (rows in that order; "
        "--methods then picks the runs by their own method names)",
    )
    table.add_argument("--digits", type=int, default=2, help="decimals printed (default: %(default)s)")
    table.add_argument("--budget", action="store_true", help="print the budget table instead")
    table.add_argument(
        "--until",
        type=int,
        metavar="STEPS",
        help="each run's return at this env step (its evaluation there) instead of its final one: runs of "
        "different budgets compared at a common one (a run that ended before it, or was not evaluated at it, is "
        "refused)",
    )
    table.add_argument(
        "--grid",
        action="store_true",
        help="INPUT is a `grid` search's folder (or trials.csv): print its scores, l_c by ||l_a||",
    )

    commands.add_parser("methods", help="list the methods", description="List the methods `run` knows.")
    portable = commands.add_parser(
        "portable",
        help="make the unfinished runs' checkpoints portable, to continue them on another machine",
        description="For every unfinished run under the folders given, write checkpoint.portable/ from its newest "
        "checkpoint: the model, the env's state and the replay buffer's actions only (tens of bytes a step, where "
        "the buffer is hundreds), from which `run` on another machine rebuilds the buffer by stepping the env "
        "through the actions again, and goes on. Copy the run folders without checkpoint/ and checkpoint.prev/. "
        "Runs on an env that is not replayable (the package's MPE scenarios, pickled whole) or whose buffer has "
        "wrapped are named and left as they are.",
    )
    portable.add_argument("inputs", nargs="+", metavar="FOLDER", help="`run` OUTPUT folders, or run folders")
    return parser


def _training_process(run_dir: pathlib.Path) -> str | None:
    """
    The pid of the process training the run now, as its lock file names it, when a process holds that lock (read
    from Linux's /proc/locks, so that nothing here takes the lock, even for an instant); else None.
    """
    import os

    lock = run_dir.parent / f".{run_dir.name}.lock"
    try:
        stat = os.stat(lock)
        where = f"{os.major(stat.st_dev):02x}:{os.minor(stat.st_dev):02x}:{stat.st_ino}"  # as /proc/locks writes it
        held = any(
            fields[1] == "FLOCK" and fields[5] == where
            for fields in (line.split() for line in pathlib.Path("/proc/locks").read_text().splitlines())
            if len(fields) > 5
        )
        return (lock.read_text().strip() or "unknown") if held else None
    except OSError:
        return None


def _portable(args: argparse.Namespace) -> int:
    from sb3_adama.experiments.checkpoints import NAMES, write_portable

    made, refused = 0, 0
    for folder in args.inputs:
        if not pathlib.Path(folder).is_dir():
            raise ValueError(f"{folder} is not a folder")
        for config in sorted(pathlib.Path(folder).glob("**/config.json")):
            run_dir = config.parent
            if (run_dir / "done.json").is_file() or not any((run_dir / name).exists() for name in NAMES[:2]):
                continue
            try:
                target = write_portable(run_dir)
                print(f"{target}", file=sys.stderr)
                trainer = _training_process(run_dir)
                if trainer is not None:
                    steps = json.loads((target / "state.json").read_text())["num_timesteps"]
                    print(
                        f"  (process {trainer} is still training it: this is its checkpoint at {steps:,} steps; run "
                        "portable again after its next checkpoint, or once it stops, to carry it on from there)",
                        file=sys.stderr,
                    )
                made += 1
            except Exception as error:  # noqa: BLE001  (one unreadable checkpoint must not stop the others)
                print(f"left as it is: {error}", file=sys.stderr)
                if "pickled whole" in str(error):
                    print(
                        "  (to continue it on another machine, copy its run folder with checkpoint/ in it, "
                        "as it is: the same library versions load it there)",
                        file=sys.stderr,
                    )
                refused += 1
    print(f"portable: {made} checkpoint(s) made portable, {refused} left as they were", file=sys.stderr)
    if made + refused == 0:
        print(
            f"portable: no unfinished run with a checkpoint under {', '.join(args.inputs)} (finished runs need none; "
            "a run has one once it trained past --checkpoint-freq steps): is it the `run` command's --output?",
            file=sys.stderr,
        )
    return 0


def _envs(values: list[str]) -> list[str]:
    return [resolve_env_id(name.strip()) for value in values for name in value.split(",") if name.strip()]


def _hyperparams(pairs: list[str] | None) -> dict[str, Any]:
    return parse_key_values(pairs)


def _run(args: argparse.Namespace) -> int:
    from sb3_adama.experiments.runner import check_constructible, plan_runs, run_experiments

    env_ids = list(dict.fromkeys(_envs(args.env)))
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}.")
    if args.checkpoint_freq < 0:
        raise ValueError(f"--checkpoint-freq must be >= 0 (0: no checkpoints), got {args.checkpoint_freq}.")
    # Said here, before a run's folder is made (each run would otherwise fail on its own, after it began).
    for option, value, least in (("--first-seed", args.first_seed, 0), ("--log-freq", args.log_freq, 1),
                                 ("--n-envs", args.n_envs, 1), ("--workers", args.workers, 1)):  # fmt: skip
        if value is not None and value < least:
            raise ValueError(f"{option} must be >= {least}, got {value}.")
    check_device(args.device)
    if args.methods is not None and not args.methods.strip():
        raise ValueError("--methods is empty: name one or more methods (`python -m sb3_adama.experiments methods`).")
    methods = {}
    for env_id in env_ids:
        default = ",".join(FIGURE_3 if is_mpe(env_id) else FIGURE_9)
        methods[env_id] = [method.name for method in parse_methods(args.methods or default)]
    specs = plan_runs(
        args.algo,
        env_ids,
        methods,
        range(args.first_seed, args.first_seed + args.seeds),
        args.output,
        conf_file=args.conf_file,
        timesteps=args.timesteps,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        n_envs=args.n_envs,
        hyperparams=_hyperparams(args.hyperparams),
        env_kwargs=_hyperparams(args.env_kwargs),
        save_model=not args.no_save_model,
        log_freq=args.log_freq,
        checkpoint_freq=args.checkpoint_freq,
        controller_overrides=_hyperparams(args.controller),
        device=args.device,
    )
    if args.dry_run:
        check_constructible(specs)  # a setting the algorithm refuses is said by the dry run too
        for spec in specs:
            differ, orphan = settings_differ(spec), finished_without_summary(spec)
            status = "refused" if differ or orphan else "done   " if spec.is_done() else "pending"
            why = f", begun with other {', '.join(differ)}" if differ else ""
            why = why or (f", finished ({orphan}) but its done.json is gone" if orphan else "")
            print(f"{status} {spec.name}  ({spec.timesteps} steps{why})")
        return 0
    summaries = run_experiments(specs, args.output, workers=args.workers, progress_bar=not args.no_progress_bar)
    print(f"{len(summaries)} finished runs; results in {pathlib.Path(args.output) / 'results.csv'} and summary.csv")
    if len(summaries) < len(specs):
        # Failures raise: the runs missing were left to another command training them in the same folder.
        print(
            f"{len(specs) - len(summaries)} run(s) left to another command training them in {args.output}: "
            "run this command again once it has finished to have them in the results files",
            file=sys.stderr,
        )
    return 0


def _grid(args: argparse.Namespace) -> int:
    from sb3_adama.experiments.config import check_fixed_rates_writable, write_fixed_rates
    from sb3_adama.experiments.grid import (
        GridSearch,
        best_pair,
        default_study_name,
        open_study,
        parse_grid,
        requeue_running,
        run_grid,
        write_trials_csv,
    )
    from sb3_adama.experiments.methods import get_method
    from sb3_adama.experiments.runner import plan_runs

    env_id = resolve_env_id(args.env)
    method = get_method(args.method)
    if method.alias not in ("fixed", "adaptive_direction") or method.rate is not None:
        raise ValueError(
            f"--method {args.method!r} does not run on fixed l_c and ||l_a||: use fixed, adam_fixed, adagrad, rmsprop, "
            "sgd or adaptive_direction."
        )
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}.")
    if args.checkpoint_freq < 0:
        raise ValueError(f"--checkpoint-freq must be >= 0 (0: no checkpoints), got {args.checkpoint_freq}.")
    check_device(args.device)
    if args.write_config:
        check_fixed_rates_writable(args.write_config, env_id)  # before any training, not after the last trial
    (template,) = plan_runs(
        args.algo,
        [env_id],
        {env_id: [method.name]},
        [0],
        args.output,
        conf_file=args.conf_file,
        timesteps=args.timesteps,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        n_envs=args.n_envs,
        hyperparams=_hyperparams(args.hyperparams),
        env_kwargs=_hyperparams(args.env_kwargs),
        tensorboard=args.tensorboard,
        save_model=False,
        checkpoint_freq=args.checkpoint_freq,
        device=args.device,
    )
    search = GridSearch(
        template=template,
        critic_lrs=parse_grid(args.critic_lrs),
        actor_lr_norms=parse_grid(args.actor_lr_norms),
        seeds=list(range(args.seeds)),
        storage=args.storage or f"sqlite:///{pathlib.Path(args.output) / 'optuna.db'}",
        study_name=args.study_name or default_study_name(args.algo, env_id, method.name),
        output=args.output,
        heartbeat_interval=args.heartbeat_interval,
        grace_period=args.grace_period,
        max_retry=args.max_retry,
        n_trials=args.n_trials,
    )
    if args.requeue_running:
        print(f"re-queued {requeue_running(search)} running trial(s)", flush=True)
    try:
        status = run_grid(search, workers=args.workers, progress_bar=not args.no_progress_bar)
    except KeyboardInterrupt:
        print(
            "Interrupted. Run the same command again to resume: finished trials are kept, and an interrupted one is "
            "trained again, its runs continuing from their last checkpoints.",
            file=sys.stderr,
        )
        raise
    study = open_study(search, heartbeat=False)
    trials_csv = pathlib.Path(search.output) / search.study_name / "trials.csv"
    write_trials_csv(study, trials_csv)
    print(f"{len(status.complete)} of {status.n_points} pairs finished; every trial in {trials_csv}")
    if not status.complete:
        return 1
    critic_lr, actor_lr_norm, score = best_pair(study)
    print(f"best pair: critic_lr={critic_lr:g} actor_lr_norm={actor_lr_norm:g} (score {score:.4g})")
    if args.write_config:
        if not status.finished:
            print(f"not writing {args.write_config}: the grid is not finished", file=sys.stderr)
            return 1
        note = f"grid search {search.study_name}: score {score:.4g} over {status.n_points} pairs"
        write_fixed_rates(args.write_config, env_id, critic_lr, actor_lr_norm, note)
        print(f"wrote the pair into {args.write_config} ({env_id})")
    return 0 if status.finished else 1


def _table(args: argparse.Namespace) -> int:
    from sb3_adama.experiments.tables import budget_table, grid_table, load_cells, no_match_error, returns_table

    if args.grid:
        if args.until is not None:
            raise ValueError("--grid prints the trials' scores over whole runs: leave out --until.")
        for index, trials in enumerate(args.inputs):
            print(("\n" if index else "") + grid_table(trials, args.digits))
        return 0
    envs = _envs(args.env) if args.env else None
    methods = [method.name for method in parse_methods(args.methods)] if args.methods else None
    labels = [label.strip() for label in args.labels.split(",")] if args.labels else None
    # --methods picks runs by their own method names; with --labels the rows are the labels, in their order.
    if args.until is not None and args.budget:
        raise ValueError("--budget describes whole runs: leave out --until.")
    cells = load_cells(args.inputs, labels, methods, until=args.until, envs=envs)
    if not cells:  # say what there is to ask for
        raise no_match_error(load_cells(args.inputs))  # (--methods and --env name the runs' own names)
    methods = labels or methods
    print(budget_table(cells, envs, methods) if args.budget else returns_table(cells, envs, methods, args.digits))
    return 0


def _methods() -> int:
    for method in METHODS.values():
        print(f"{method.name:30s} {method.label}: {method.description}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "methods":
            return _methods()
        if args.command == "table":
            return _table(args)
        if args.command == "portable":
            return _portable(args)
        if args.algo and args.conf_file is None:
            args.conf_file = str(default_config(args.algo))
        return _run(args) if args.command == "run" else _grid(args)
    except ValueError as error:
        parser.exit(2, f"{parser.prog} {args.command}: error: {error}\n")
    except RuntimeError as error:  # some runs failed (each said why above); the others are kept
        parser.exit(1, f"{parser.prog} {args.command}: {error}\n")
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
