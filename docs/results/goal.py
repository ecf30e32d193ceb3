"""
Issue 15's goal for a default, checked from finished runs: with zero tuning runs, the default is within one standard
error of, or above, the best of grid-tuned SGD and grid-tuned Adam in at least four of the five tasks; and its worst
case over the l sweep loses at most a third of what fixed Adam's loses.

    python docs/results/goal.py \\
        --candidate "AdaMa on Adam (eq. 2)=runs/study/mpe:adama_adam" \\
        --baseline "grid-tuned SGD=runs/study/mpe:fixed" \\
        --baseline "grid-tuned Adam=runs/study/adam_tuned:adam_fixed" \\
        --sweep runs/study/lsweep --sweep-methods adama_adam,adama_adam_rank --fixed adam_fixed

``LABEL=FOLDER:METHOD`` names the runs of one method in an ``experiments run`` output folder (its summary.csv).
"Within one standard error": the candidate's mean is at least the best baseline's mean less the standard error of
their difference, ``sqrt(se_candidate² + se_best²)`` (a single seed has no error bar: it counts as 0, and the
cell's seed count shows it). A diverged run (NaN return) makes its method fail that task; a diverged baseline is
no better than the others, so the best is taken among those that did not diverge. A task where a baseline or the
candidate has no finished run is "incomplete" and not met: the count is over every task any input holds.
The sweep part prints, per task, each method's worst-case loss over the budgets (best mean less worst mean, a
diverged run counted at the random floor) against fixed Adam's, and whether it is at most a third of it.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import pathlib
import sys

from sb3_adama.envs.registry import env_label, env_sort_key
from sb3_adama.experiments.tables import Cell, load_cells

HERE = pathlib.Path(__file__).resolve().parent


def _robustness():
    spec = importlib.util.spec_from_file_location("robustness", HERE / "robustness.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def parse_runs(text: str) -> tuple[str, pathlib.Path, str]:
    """``"LABEL=FOLDER:METHOD"`` -> (label, folder, method); the label may hold ``=`` and ``:`` (``actor_floor=0.5``),
    the folder neither."""
    rest, sep2, method = text.rpartition(":")
    label, sep, folder = rest.rpartition("=")
    if not (sep and sep2 and label and folder and method):
        raise argparse.ArgumentTypeError(f"{text!r}: write LABEL=FOLDER:METHOD, e.g. 'Adam=runs/study/mpe:adam'.")
    return label, pathlib.Path(folder), method


def cells_of(label: str, folder: pathlib.Path, method: str) -> dict[str, Cell]:
    """env -> the finished runs of ``method`` in ``folder``."""
    cells = load_cells([folder], methods=[method])
    if not cells:
        raise ValueError(f"{label}: no finished run of the method {method!r} in {folder}.")
    algos = sorted({cell.algo for cell in cells})
    if len(algos) > 1:
        raise ValueError(
            f"{label}: {folder} holds {method!r} runs of several algorithms ({algos}): give one folder each."
        )
    return {cell.env: cell for cell in cells}


def within(candidate: Cell, best: Cell) -> bool:
    """The candidate is above the best, or below it by at most the standard error of the difference."""
    if candidate.n_diverged:
        return False
    se = [0.0 if math.isnan(cell.standard_error) else cell.standard_error for cell in (candidate, best)]
    return candidate.mean >= best.mean - math.hypot(*se)


def _fmt(cell: Cell | None) -> str:
    if cell is None:
        return "–"
    if cell.n_diverged:
        return f"diverged in {cell.n_diverged} of {cell.n}"
    se = "" if math.isnan(cell.standard_error) else f" ± {cell.standard_error:.2f}"
    return f"{cell.mean:.2f}{se} ({cell.n})"


def goal_table(candidates: dict[str, dict[str, Cell]], baselines: dict[str, dict[str, Cell]]) -> list[str]:
    """Markdown: per task the baselines, the best of them, each candidate and whether it meets the goal there."""
    envs = sorted({env for cells in [*candidates.values(), *baselines.values()] for env in cells}, key=env_sort_key)
    lines = [
        "| task | " + " | ".join(baselines) + " | " + " | ".join(f"{name}: return, goal met" for name in candidates)
        + " |",
        "|---|" + "---:|" * (len(baselines) + len(candidates)),
    ]  # fmt: skip
    met = dict.fromkeys(candidates, 0)
    incomplete = dict.fromkeys(candidates, 0)
    for env in envs:
        complete = all(env in cells for cells in baselines.values())
        present = [cells[env] for cells in baselines.values() if env in cells and not cells[env].n_diverged]
        best = max(present, key=lambda cell: cell.mean, default=None)
        row = [_fmt(cells.get(env)) for cells in baselines.values()]
        for name, cells in candidates.items():
            cell = cells.get(env)
            if cell is None or not complete:
                incomplete[name] += 1
                row.append(f"{_fmt(cell)}, incomplete")
                continue
            ok = best is None or within(cell, best)  # every baseline diverged: not diverging is above them
            met[name] += ok
            row.append(f"{_fmt(cell)}, {'yes' if ok else 'no'}")
        lines.append(f"| {env_label(env)} | " + " | ".join(row) + " |")
    lines.append("")
    for name in candidates:
        lines.append(
            f"- {name}: within one standard error of, or above, the best baseline in {met[name]} of {len(envs)} "
            f"tasks ({incomplete[name]} incomplete; the goal: at least 4 of 5)."
        )
    return lines


def sweep_table(sweep_dir: pathlib.Path, methods: list[str], fixed: str) -> list[str]:
    """Markdown: per task, fixed Adam's worst-case loss over the sweep and each method's, and their ratio."""
    robustness = _robustness()
    sweep = robustness.load_sweep(sweep_dir)
    floors = robustness.random_floor()
    envs = sorted({env for env, _ in sweep}, key=env_sort_key)
    lines = [
        f"| task | budgets | {fixed}: loss | " + " | ".join(f"{m}: loss, ratio, goal met" for m in methods) + " |",
        "|---|---:|---:|" + "---:|" * len(methods),
    ]

    def loss(env: str, method: str) -> tuple[float, frozenset[float]] | None:
        """The method's worst-case loss over the sweep in task ``env``, and the budgets it is over."""
        per_l = sweep.get((env, method))
        if not per_l:
            return None
        floor = floors.get(env_label(env))
        means = {b: robustness.mean_se(robustness.scored(v, floor)[0])[0] for b, v in per_l.items()}
        return robustness.worst_case(means, floor)[2], frozenset(means)

    # A task's sweep is complete when it holds every budget the compared methods were swept at (at least two): a
    # loss over fewer says nothing about robustness. Other methods in the folder do not count.
    budgets = frozenset(b for (_, method), per_l in sweep.items() if method in {fixed, *methods} for b in per_l)
    for env in envs:
        reference = loss(env, fixed)
        row = [f"{len(reference[1])}" if reference else "–", f"{reference[0]:.2f}" if reference else "–"]
        for method in methods:
            own = loss(env, method)
            if own is None or reference is None or not own[1] == reference[1] == budgets or len(budgets) < 2:
                # Not over every budget of the sweep, for fixed Adam or this method: no ratio.
                row.append("–" if own is None else f"{own[0]:.2f} (over {len(own[1])} budgets), incomplete")
                continue
            ratio = own[0] / reference[0] if reference[0] > 0 else math.inf if own[0] > 0 else 0.0
            row.append(f"{own[0]:.2f}, {ratio:.2f}, {'yes' if ratio <= 1 / 3 else 'no'}")
        lines.append(f"| {env_label(env)} | " + " | ".join(row) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--candidate", type=parse_runs, action="append", required=True, help="LABEL=FOLDER:METHOD")
    parser.add_argument("--baseline", type=parse_runs, action="append", required=True, help="LABEL=FOLDER:METHOD")
    parser.add_argument("--sweep", type=pathlib.Path, help="the l sweep's folder (l_<value>/ run folders)")
    parser.add_argument("--sweep-methods", default="", help="comma-separated methods of the sweep to check")
    parser.add_argument("--fixed", default="adam_fixed", help="the sweep's fixed-Adam method (default: %(default)s)")
    args = parser.parse_args(argv)
    try:
        candidates = {label: cells_of(label, folder, method) for label, folder, method in args.candidate}
        baselines = {label: cells_of(label, folder, method) for label, folder, method in args.baseline}
    except ValueError as error:
        print(error, file=sys.stderr)
        return 2
    print("\n".join(goal_table(candidates, baselines)))
    if args.sweep is not None:
        print()
        print("\n".join(sweep_table(args.sweep, [m for m in args.sweep_methods.split(",") if m], args.fixed)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
