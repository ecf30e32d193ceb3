"""
rl-baselines3-zoo with sb3-adama's algorithms (the optional ``zoo`` extra):

    python -m sb3_adama.zoo train --algo maddpg --env sb3_adama/GoingTogether-v0 --conf-file zoo_configs/maddpg.yml
    python -m sb3_adama.zoo enjoy --algo maddpg --env sb3_adama/GoingTogether-v0 -f logs --no-render
    python -m sb3_adama.zoo all_plots -a maddpg -e GoingTogether -f logs

:func:`register` adds ``maddpg`` and ``dop`` to rl-zoo's algorithm table (``ALGOS``) and to its hyperparameter
samplers (``HYPERPARAMS_SAMPLER``, ``HYPERPARAMS_CONVERTER``, so that ``-optimize`` works) and registers the
package's env ids; :func:`main` then runs rl-zoo's own script, so all of its options (``--conf-file``,
``--eval-freq``, ``--save-freq``, ``-tb``, ``--seed``, ``-optimize --storage ...``, ...) and outputs are rl-zoo's.
The one addition: ``train`` and ``enjoy`` show rl-zoo's progress bar (``-P``) unless ``--no-progress`` is given.

How rl-zoo reads a config entry, and what that means for ours: ``policy_kwargs`` given as a string is evaluated
(with ``th`` and ``nn`` in scope); ``lr_controller_kwargs`` is passed as it is, so it is a YAML mapping; every key
that is not one of rl-zoo's own (``n_timesteps``, ``policy``, ``n_envs``, ``env_kwargs``, ``callback``, ...) goes to
the algorithm's constructor, so an unknown key fails there with a ``TypeError``; and ``learning_rate`` becomes a
schedule: a number's (``ConstantSchedule``) MADDPG reads as the number, the budget ``l``, and a ``lin_`` one is
refused here. The package's configs give the budget as ``l`` inside ``lr_controller_kwargs``.

``-optimize`` tunes the configured controller's own parameters: ``m`` (log-uniform in [1, 1000]) for ``adama``
and ``adaptive_magnitude`` with a numeric ``m``, the budget ``l`` (log-uniform in [0.001, 0.1]) where ``m`` is
``"auto"`` (the default: the run chooses it), ``critic_lr`` and ``actor_lr_norm`` (0.001 to 0.01 in steps of
0.001, the paper's grid as a search space) for ``fixed`` and ``adaptive_direction``. It reads which controller the
entry configures from the study's user attributes, which rl-zoo writes when it creates the study (an entry without
one trains the algorithms' default, ``adama``, and that is tuned); the controller's other settings
are recorded as one-choice parameters, so that ``--trial-id`` rebuilds the whole controller.
"""

from __future__ import annotations

import ast
import importlib
import math
import os
import pathlib
import shutil
import sys
import tempfile
from typing import Any

from sb3_adama.common.lr_controllers import LR_CONTROLLER_ALIASES, settings_by_alias
from sb3_adama.common.utils import optional_import

# script -> (module, function) of rl-zoo's command-line scripts (rl_zoo3.cli's table, imported one at a time:
# the plotting scripts need seaborn and pandas, enjoy needs requests).
SCRIPTS: dict[str, tuple[str, str]] = {
    "train": ("rl_zoo3.train", "train"),
    "enjoy": ("rl_zoo3.enjoy", "enjoy"),
    "plot_train": ("rl_zoo3.plots.plot_train", "plot_train"),
    "plot_from_file": ("rl_zoo3.plots.plot_from_file", "plot_from_file"),
    "all_plots": ("rl_zoo3.plots.all_plots", "all_plots"),
}
USAGE = """\
usage: python -m sb3_adama.zoo {train,enjoy,plot_train,plot_from_file,all_plots} [rl-zoo's arguments]

rl-baselines3-zoo's scripts, with sb3-adama's algorithms (--algo maddpg, --algo dop) and envs added.
`python -m sb3_adama.zoo SCRIPT --help` shows the script's own options. train and enjoy show a progress bar
unless --no-progress is given. Configs: zoo_configs/maddpg.yml, zoo_configs/dop.yml (the paper's Tables 1 and 2),
train's default --conf-file for --algo maddpg and --algo dop.

example:
  python -m sb3_adama.zoo train --algo maddpg --env sb3_adama/GoingTogether-v0 \\
      --conf-file zoo_configs/maddpg.yml -tb runs/zoo-tb --eval-freq 10000 --seed 0
"""
M_RANGE = (1.0, 1000.0)
L_RANGE = (1e-3, 1e-1)  # the budgets of docs/RESULTS.md's l sweep
RATE_GRID = (0.001, 0.01, 0.001)


def _require_zoo() -> None:
    optional_import("rl_zoo3", "zoo", "the rl-zoo launcher")


def algorithms() -> dict[str, type]:
    """The algorithms to add to rl-zoo: ``maddpg`` and ``dop``."""
    from sb3_adama.dop import DOP
    from sb3_adama.maddpg import MADDPG

    return {"maddpg": MADDPG, "dop": DOP}


def register() -> None:
    """Add sb3-adama's algorithms and samplers to rl-zoo's tables (in place, so every rl-zoo module sees them)."""
    _require_zoo()
    from rl_zoo3 import hyperparams_opt, utils

    import sb3_adama  # noqa: F401  (registers the env ids)

    for name, algorithm in algorithms().items():
        utils.ALGOS[name] = algorithm
        hyperparams_opt.HYPERPARAMS_SAMPLER[name] = sample_lr_controller_params
        hyperparams_opt.HYPERPARAMS_CONVERTER[name] = convert_lr_controller_params
    _save_final_models_as_zip()
    _record_run_folders()


# The run folders rl-zoo's ExperimentManager made in this process (``<log folder>/<algo>/<env>_<n>``): a failed
# ``train`` removes those it left without a model, and only those (other commands may share the log folder).
MADE_RUN_FOLDERS: list[pathlib.Path] = []


def _record_run_folders() -> None:
    from rl_zoo3.exp_manager import ExperimentManager

    original = ExperimentManager.create_log_folder
    if getattr(original, "_sb3_adama", False):
        return

    def create_log_folder(self: Any) -> None:
        new = not os.path.exists(self.save_path)
        original(self)
        if new:
            MADE_RUN_FOLDERS.append(pathlib.Path(self.save_path))

    create_log_folder._sb3_adama = True  # type: ignore[attr-defined]
    ExperimentManager.create_log_folder = create_log_folder


def _save_final_models_as_zip() -> None:
    """
    rl-zoo saves the final model as ``<run>/<env name>`` and lets SB3 add ``.zip``, which SB3 does only to a name
    without a suffix: an env named by its module (``mpe2.simple_spread_v4``, whose "suffix" is ``.simple_spread_v4``)
    got a model file without ``.zip`` beside rl-zoo's folder of the same name (SB3 then wrote ``..._2``), which
    ``enjoy`` does not find. The final model is saved as ``<env name>.zip``, the file ``enjoy`` looks for.
    """
    from rl_zoo3.exp_manager import ExperimentManager

    original = ExperimentManager.save_trained_model
    if getattr(original, "_sb3_adama", False):
        return

    def save_trained_model(self: Any, model: Any) -> None:
        model.save(f"{self.save_path}/{self.env_name}.zip")
        # The rest of rl-zoo's method (replay buffer, VecNormalize statistics), its own model.save made a no-op.
        model.save = lambda *args, **kwargs: None
        try:
            original(self, model)
        finally:
            del model.save

    save_trained_model._sb3_adama = True  # type: ignore[attr-defined]
    ExperimentManager.save_trained_model = save_trained_model


DEFAULT_CONTROLLER = "adama"  # MADDPG's and DOP's lr_controller when an entry gives none


def _configured_controller(trial: Any) -> tuple[str, dict[str, Any]]:
    """The entry's controller alias and its settings, from the user attributes rl-zoo gives the study."""
    attrs = trial.study.user_attrs
    if "lr_controller" not in attrs and "command" in attrs:
        # rl-zoo made the study (it records the command) from an entry without `lr_controller`: the algorithm's
        # default controller, AdaMa, is what that entry trains, and what is tuned.
        attrs = {**attrs, "lr_controller": DEFAULT_CONTROLLER}
    if "lr_controller" not in attrs:
        raise ValueError(
            "The study has no `lr_controller` user attribute, which rl-zoo writes when it creates a study: run the "
            "optimisation through `python -m sb3_adama.zoo train -optimize` on a new --study-name."
        )
    alias = str(attrs["lr_controller"]).lower()
    if alias not in LR_CONTROLLER_ALIASES:
        raise ValueError(f"-optimize tunes the controllers {LR_CONTROLLER_ALIASES}, the entry configures {alias!r}.")
    kwargs = ast.literal_eval(attrs.get("lr_controller_kwargs", "None")) or {}
    by_alias = settings_by_alias(kwargs)
    return alias, (by_alias.get(alias, {}) if by_alias is not None else dict(kwargs))


def sample_lr_controller_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    rl-zoo's sampler for MADDPG and DOP: the configured controller's tunable parameters (see the module's text).

    :param trial: the Optuna trial
    :param n_actions: unused (rl-zoo's signature)
    :param n_envs: unused
    :param additional_args: unused
    :return: ``lr_controller`` and ``lr_controller_kwargs``
    """
    alias, settings = _configured_controller(trial)
    trial.suggest_categorical("lr_controller", [alias])
    if alias in ("fixed", "adaptive_direction"):
        low, high, step = RATE_GRID
        tuned = {
            "critic_lr": trial.suggest_float("critic_lr", low, high, step=step),
            "actor_lr_norm": trial.suggest_float("actor_lr_norm", low, high, step=step),
        }
    elif settings.get("m", "auto") == "auto":
        # m is chosen by the run itself (MADDPG's default): the budget l, the one rate left, is what is tuned.
        tuned = {"l": trial.suggest_float("l", *L_RANGE, log=True)}
    else:
        tuned = {"m": trial.suggest_float("m", *M_RANGE, log=True)}
    for key, value in settings.items():
        if key not in tuned:
            # Recorded in the trial, so that convert_lr_controller_params rebuilds the whole controller.
            trial.suggest_categorical(key, [value])
    return convert_lr_controller_params(trial.params)


def convert_lr_controller_params(params: dict[str, Any]) -> dict[str, Any]:
    """A trial's parameters (``--trial-id``) as constructor arguments: ``lr_controller`` and its kwargs."""
    params = dict(params)
    alias = params.pop("lr_controller", "adama")
    return {"lr_controller": alias, "lr_controller_kwargs": params}


def _resolve_env_argument(args: list[str]) -> list[str]:
    """
    ``--env NAME`` of rl-zoo's train and enjoy, resolved as every tool of the package resolves env names (see
    :mod:`sb3_adama.envs.registry`): a PettingZoo registry id or module path is registered as a Gymnasium id of the
    same name (rl-zoo only knows ``gym.make``), and the name becomes the canonical one, which is the config's key.
    """
    from sb3_adama.envs.registry import register_gymnasium_id

    args = list(args)
    for index, arg in enumerate(args):
        if arg == "--env" and index + 1 < len(args):
            args[index + 1] = register_gymnasium_id(args[index + 1])
        elif arg.startswith("--env="):
            args[index] = "--env=" + register_gymnasium_id(arg.split("=", 1)[1])
    return args


def _with_config(args: list[str], scratch: pathlib.Path) -> list[str]:
    """
    ``train``'s config, checked before rl-zoo runs: without ``--conf-file``, the package's own
    ``zoo_configs/<algo>.yml`` for its algorithms (rl-zoo would look for one of its own and fail); a YAML file that
    is missing, is not YAML, or has neither an entry for ``--env`` nor a ``default`` one, is a ``ValueError`` here,
    not a traceback from rl-zoo. Python configs (a ``.py`` file or a module) are left to rl-zoo.

    Two things rl-zoo would do otherwise, put right: an entry keyed by another of the env's names (``gt:``) is
    found, as the package's other tools find it (rl-zoo looks up the canonical name only: it gets a copy of the
    config, in ``scratch``, with that key renamed); and the entry's ``env_kwargs`` also make the evaluation env,
    as ``--eval-env-kwargs`` (rl-zoo 2.x builds it from the command line's ``--env-kwargs`` only, so that an entry
    with ``env_kwargs`` trained on one env and was evaluated on another).
    """
    import argparse

    import yaml

    from sb3_adama.experiments.config import ALGORITHMS, default_config, entry_key, no_entry_error, read_entries

    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo")
    parser.add_argument("--env")
    parser.add_argument("-conf", "--conf-file", dest="conf_file")
    known, _ = parser.parse_known_args(args)
    if known.algo not in ALGORITHMS:
        return args  # rl-zoo's own algorithms keep rl-zoo's own configs
    args = list(args)
    if known.conf_file is None:
        known.conf_file = str(default_config(known.algo))
        args += ["--conf-file", known.conf_file]
    if known.env is None:
        raise ValueError(f"--env is required: the env to train, whose entry of {known.conf_file} gives the settings.")
    if not known.conf_file.endswith((".yml", ".yaml")):
        return args  # rl-zoo also takes Python configs (a .py file, a module)
    entries = read_entries(known.conf_file)
    key = entry_key(entries, known.env, known.conf_file)
    if key is None and "default" not in entries:  # rl-zoo falls back to a YAML file's "default" entry
        raise no_entry_error(known.conf_file, known.env, entries)
    if key is not None and key != known.env:
        renamed = scratch / pathlib.Path(known.conf_file).name
        renamed.write_text(yaml.safe_dump({known.env if k == key else k: v for k, v in entries.items()}))
        args = [*_without_option(args, _CONF), "--conf-file", str(renamed)]
    entry = entries[key if key is not None else "default"]
    if not isinstance(entry, dict):  # rl-zoo would fail on it inside its own code, with a TypeError
        raise ValueError(
            f"The entry {key or 'default'!r} of {known.conf_file} is {entry!r}, not a mapping of hyperparameters: "
            "give it what rl-zoo needs (for the defaults: `{n_timesteps: 100000, policy: MlpPolicy}`)."
        )
    # rl-zoo deletes n_timesteps, -n or not (a KeyError inside its code), and passes policy on (a TypeError without);
    # -params replaces the entry's values before either.
    params = {value.split(":", 1)[0]: value.split(":", 1)[-1] for value in _option_values(args, _PARAMS)}
    missing = [name for name in ("n_timesteps", "policy") if name not in entry and name not in params]
    if missing:
        raise ValueError(
            f"The entry {key or 'default'!r} of {known.conf_file} has no {' and no '.join(missing)}: rl-zoo needs "
            "both in the entry (n_timesteps is the training budget in env steps, which -n replaces), e.g. "
            "`n_timesteps: 100000` and `policy: MlpPolicy`."
        )
    _check_entry_keys(known.algo, entry, f"The entry {key or 'default'!r} of {known.conf_file}")
    _check_entry_keys(known.algo, params, "-params")
    given_rate = params.get("learning_rate")
    if given_rate is not None and isinstance(_literal(given_rate), str):
        raise ValueError(
            f"-params learning_rate:{given_rate}: {known.algo}'s learning_rate is its controller's rate budget, a "
            "number (e.g. learning_rate:0.002), not a schedule."
        )
    if "learning_rate" not in params and isinstance(entry.get("learning_rate"), str):  # rl-zoo's lin_ schedules
        raise ValueError(
            f"The entry {key or 'default'!r} of {known.conf_file} has learning_rate {entry['learning_rate']!r}: "
            f"{known.algo}'s learning_rate is its controller's rate budget, a number (e.g. `learning_rate: 0.002`, "
            "or `l` in lr_controller_kwargs), not a schedule."
        )
    env_kwargs = entry.get("env_kwargs")
    # The command line's env kwargs (--env-kwargs, or env_kwargs in -params) are rl-zoo's to apply to both envs.
    given = "env_kwargs" in params or any(_matches(arg, _ENV_KWARGS) or _matches(arg, _EVAL_ENV_KWARGS) for arg in args)
    if isinstance(env_kwargs, dict) and env_kwargs and not given:
        args += ["--eval-env-kwargs", *(f"{name}:{_python_literal(name, value)}" for name, value in env_kwargs.items())]
    return args


# The keys of a config entry that rl-zoo reads itself (every other key goes to the algorithm's constructor).
_ZOO_KEYS = (
    "n_timesteps", "policy", "n_envs", "env_kwargs", "normalize", "normalize_kwargs", "monitor_kwargs", "frame_stack",
    "env_wrapper", "vec_env_wrapper", "callback", "noise_type", "noise_std",
)  # fmt: skip


def _literal(text: str) -> Any:
    """``-params``' value as rl-zoo reads it (a Python literal), or the text itself."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def _check_entry_keys(algo: str, entry: dict[str, Any], source: str) -> None:
    """
    A ``ValueError`` for a key of a config entry or of ``-params`` (``source`` names which) that neither rl-zoo nor
    the algorithm's constructor takes (a typo): rl-zoo would fail on it with a ``TypeError`` from the constructor,
    after making the run's folder.
    """
    import difflib
    import inspect

    from sb3_adama.experiments.config import algorithm_class

    cls = algorithm_class(algo)
    known = set(_ZOO_KEYS) | set(inspect.signature(cls.__init__).parameters) - {"self", "env"}
    unknown = sorted(name for name in entry if name not in known)
    if unknown:
        hints = [
            f"{name} (did you mean {close[0]}?)" if (close := difflib.get_close_matches(name, known, 1)) else name
            for name in unknown
        ]
        raise ValueError(
            f"{source} has {', '.join(hints)}: neither one of rl-zoo's keys nor an argument of {cls.__name__}. "
            "Correct or remove it."
        )


def _check_budget(args: list[str]) -> None:
    """
    ``train``'s ``-n``, if given, must be a budget of at least one env step: rl-zoo reads ``-n 0`` or ``-n -5`` as
    "not given" and trains the entry's whole ``n_timesteps``.
    """
    for value in _option_values(args, _N_TIMESTEPS):
        try:
            budget = int(value)
        except ValueError:
            continue  # not a number: rl-zoo's parser says so
        if budget < 1:
            raise ValueError(
                f"-n {value}: the budget must be at least 1 env step (rl-zoo would read it as not given, and train "
                "the entry's whole n_timesteps). Leave -n out for that."
            )


def _remove_unfinished_runs(folders: list[pathlib.Path], optimized: bool = False) -> None:
    """
    Remove the run folders this ``train`` made that hold no model, which ``enjoy`` would otherwise take for the
    latest run, passing over a trained one: after a failed ``train``, those holding nothing but rl-zoo's settings
    files and monitor files without an episode (no checkpoint, no evaluation); after ``-optimize`` (``optimized``),
    which trains its trials elsewhere (its report is rl-zoo's ``report_...`` file), those without a model file.
    """

    def empty(file: pathlib.Path) -> bool:
        if file.suffix in (".yml", ".yaml"):
            return True
        if optimized:
            return file.suffix not in (".zip", ".npz", ".pkl")
        # A Monitor's file: a JSON line and the column names, then a line per episode.
        return file.name.endswith("monitor.csv") and len(file.read_text().splitlines()) <= 2

    for path in folders:
        if path.is_dir() and all(empty(file) for file in path.rglob("*") if file.is_file()):
            shutil.rmtree(path, ignore_errors=True)
            why = "-optimize trains no model there" if optimized else "the failed run left it without a model"
            print(
                f"python -m sb3_adama.zoo train: removed {path} ({why}; enjoy would have looked there first)",
                file=sys.stderr,
            )


def _make_sqlite_folder(args: list[str]) -> None:
    """The folder of ``--storage sqlite:///path/to.db`` (SQLite makes the file, not its folder)."""
    for value in _option_values(args, _STORAGE):
        if value.startswith("sqlite:///") and len(value) > len("sqlite:///"):
            pathlib.Path(value[len("sqlite:///") :]).parent.mkdir(parents=True, exist_ok=True)


# rl-zoo's options that the launcher reads: the short form, the long form, and the shortest abbreviation of the
# long form that argparse takes for it (rl-zoo has --env of its own, and --eval-episodes).
_CONF = ("-conf", "--conf-file", "--conf")
_PARAMS = ("-params", "--hyperparams", "--hy")
_ENV_KWARGS = ("--env-kwargs", "--env-kwargs", "--env-")
_EVAL_ENV_KWARGS = ("--eval-env-kwargs", "--eval-env-kwargs", "--eval-env")
_N_TIMESTEPS = ("-n", "--n-timesteps", "--n-ti")
_STORAGE = ("--storage", "--storage", "--sto")


def _matches(arg: str, option: tuple[str, str, str]) -> bool:
    """Whether ``arg`` (``-conf``, ``--conf-file=x``, ``--conf``) names ``option``, as argparse reads it."""
    short, long, shortest = option
    name = arg.split("=", 1)[0]
    return name == short or (name.startswith(shortest) and long.startswith(name))


def _attached_value(arg: str, option: tuple[str, str, str]) -> str | None:
    """The value written onto a one-letter option (``-n0``, ``-n-5``), as argparse reads it; else None."""
    short = option[0]
    if len(short) == 2 and short[1] != "-" and arg.startswith(short) and len(arg) > 2 and arg[2] != "=":
        return arg[2:]
    return None


def _without_option(args: list[str], option: tuple[str, str, str]) -> list[str]:
    """``args`` without ``option`` (of one value, in any of its forms)."""
    out, skip = [], False
    for arg in args:
        if skip:
            skip = False
        elif _attached_value(arg, option) is not None:
            pass
        elif _matches(arg, option):
            skip = "=" not in arg
        else:
            out.append(arg)
    return out


def _option_values(args: list[str], option: tuple[str, str, str]) -> list[str]:
    """The values given to an option of many values (``-params a:1 b:2``), up to the next option."""
    values, taking = [], False
    for arg in args:
        if arg.startswith("-") and not arg.lstrip("-")[:1].isdigit():
            attached = _attached_value(arg, option)
            taking = attached is None and _matches(arg, option)
            if attached is not None:
                values.append(attached)
            elif taking and "=" in arg:
                values.append(arg.split("=", 1)[1])
        elif taking:
            values.append(arg)
    return values


def _python_literal(name: str, value: Any) -> str:
    """``value`` as the Python text rl-zoo's ``--eval-env-kwargs`` evaluates back to it."""
    if isinstance(value, float) and not math.isfinite(value):
        return f"float({str(value)!r})"
    text = repr(value)
    try:
        same = ast.literal_eval(text) == value
    except (ValueError, SyntaxError):
        same = False
    if not same:
        raise ValueError(
            f"env_kwargs {name}={value!r} of the config entry cannot be handed to rl-zoo's evaluation env (which "
            "reads --eval-env-kwargs as Python literals): give it as a number, a string, a bool, a list or a dict."
        )
    return text


def main(argv: list[str] | None = None) -> int:
    """Run rl-zoo's script ``argv[0]`` with the remaining arguments, after :func:`register`."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0
    script, rest = argv[0], argv[1:]
    if script not in SCRIPTS:
        print(USAGE, file=sys.stderr)
        print(
            f"python -m sb3_adama.zoo: error: unknown script {script!r}; choose one of {list(SCRIPTS)}", file=sys.stderr
        )
        return 2
    if script in ("train", "enjoy"):
        wants_help = any(arg in ("-h", "--help") for arg in rest)
        if "--no-progress" in rest:
            rest = [arg for arg in rest if arg != "--no-progress"]
        elif not wants_help and not any(arg in ("-P", "--progress") for arg in rest):
            rest = ["-P", *rest]
    register()
    with tempfile.TemporaryDirectory(prefix="sb3_adama_zoo_") as scratch:
        if script in ("train", "enjoy"):
            try:
                rest = _resolve_env_argument(rest)
                if script == "train" and not wants_help:
                    _check_budget(rest)
                    rest = _with_config(rest, pathlib.Path(scratch))
            except ValueError as error:
                print(f"python -m sb3_adama.zoo {script}: error: {error}", file=sys.stderr)
                return 2
        module_name, function = SCRIPTS[script]
        run = getattr(importlib.import_module(module_name), function)
        sys.argv = [f"python -m sb3_adama.zoo {script}", *rest]
        if script == "train":
            _make_sqlite_folder(rest)
        made = len(MADE_RUN_FOLDERS)
        try:
            run()
        except BaseException:
            if script == "train":
                _remove_unfinished_runs(MADE_RUN_FOLDERS[made:])
            raise
        if script == "train":
            # -optimize trains its trials elsewhere and leaves its run folder without a model.
            _remove_unfinished_runs(MADE_RUN_FOLDERS[made:], optimized=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
