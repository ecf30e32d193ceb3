"""
Experiment tooling: the paper's method comparisons over seeds (:mod:`~sb3_adama.experiments.runner`), its Fixed-lr
grid search on Optuna (:mod:`~sb3_adama.experiments.grid`), both read from the rl-zoo configs in ``zoo_configs/``
(:mod:`~sb3_adama.experiments.config`). Command line: ``python -m sb3_adama.experiments --help``.
"""

from sb3_adama.experiments.config import default_config, load_entry, resolve_env_id, split_entry
from sb3_adama.experiments.methods import FIGURE_3, FIGURE_7, FIGURE_9, METHODS, Method, get_method
from sb3_adama.experiments.runner import RunSpec, collect_results, plan_runs, run_experiments, run_one

__all__ = [
    "FIGURE_3",
    "FIGURE_7",
    "FIGURE_9",
    "METHODS",
    "Method",
    "RunSpec",
    "collect_results",
    "default_config",
    "get_method",
    "load_entry",
    "plan_runs",
    "resolve_env_id",
    "run_experiments",
    "run_one",
    "split_entry",
]
